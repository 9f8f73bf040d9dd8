"""Trajectory metrics: Umeyama Sim(3), ATE reference values, evo agreement, pose chaining."""

import math

import pytest
import torch
from kornia.geometry.conversions import axis_angle_to_rotation_matrix
from kornia.geometry.linalg import inverse_transformation

from mononerf.geometry.poses import relative_pose
from mononerf.metrics.trajectory import (
    STEP_NAMES,
    StepCorrelation,
    TrajectoryMetrics,
    ate,
    chain_relative_poses,
    positions_from_c2w,
    relative_errors,
    umeyama_sim3,
)

F64 = torch.float64
GT = torch.tensor(
    [(0, 0, 0), (0.1, 0, 0.05), (0.25, 0.02, 0.1), (0.4, 0.05, 0.2), (0.5, 0.1, 0.35), (0.55, 0.2, 0.5)], dtype=F64
)
PERTURBATION = torch.tensor(
    [(0, 0, 0), (0.01, 0, 0), (0, -0.01, 0), (0, 0, 0.02), (-0.01, 0.01, 0), (0, 0, 0)], dtype=F64
)
RZ = torch.tensor([[math.cos(0.3), -math.sin(0.3), 0], [math.sin(0.3), math.cos(0.3), 0], [0, 0, 1]], dtype=F64)
SHIFT = torch.tensor([1.0, 2.0, 3.0], dtype=F64)


def similar(points, scale=0.37, rot=RZ, shift=SHIFT):
    return scale * points @ rot.T + shift


def random_c2w(n, seed, step=0.1):
    g = torch.Generator().manual_seed(seed)
    rot = axis_angle_to_rotation_matrix(torch.randn(n, 3, generator=g, dtype=F64) * 0.3)
    c2w = torch.eye(4, dtype=F64).repeat(n, 1, 1)
    c2w[:, :3, :3] = rot
    c2w[:, :3, 3] = torch.cumsum(torch.randn(n, 3, generator=g, dtype=F64) * step, 0)
    return c2w


def test_exact_similarity_gives_zero_ate():
    out = ate(similar(GT), GT)
    assert out["ate_rmse"].item() < 1e-10 and out["ate_max"].item() < 1e-10
    assert out["scale"].item() == pytest.approx(1 / 0.37, rel=1e-9)  # 2.702703


def test_perturbed_reference_values():
    out = ate(similar(GT) + PERTURBATION, GT)
    expected = dict(ate_rmse=0.026446, ate_mean=0.024967, ate_max=0.036979, scale=2.706805)
    for name, value in expected.items():
        assert out[name].item() == pytest.approx(value, rel=1e-5, abs=5e-7), name  # 6-decimal reference


def test_umeyama_recovers_transform_and_fixes_reflections():
    rot, trans, scale = umeyama_sim3(GT, similar(GT, 2.5))
    assert torch.allclose(rot, RZ, atol=1e-10) and torch.allclose(trans, SHIFT, atol=1e-10)
    assert scale.item() == pytest.approx(2.5)
    mirrored = GT * torch.tensor([1.0, 1.0, -1.0], dtype=F64)
    rot, _, _ = umeyama_sim3(GT, mirrored)
    assert torch.linalg.det(rot).item() == pytest.approx(1.0)
    _, _, unit = umeyama_sim3(GT, similar(GT, 2.5), with_scale=False)
    assert unit.item() == 1.0


def test_alignment_modes_and_degenerate_estimate():
    assert ate(GT * 3, GT, align="se3")["scale"].item() == 1.0
    assert ate(GT * 3, GT, align="sim3")["ate_rmse"].item() < 1e-12
    assert ate(GT, GT + 1, align="none")["ate_mean"].item() == pytest.approx(math.sqrt(3))
    # zero motion: every estimated position equal -> error = spread of GT about its centroid
    out = ate(torch.zeros_like(GT), GT)
    spread = (GT - GT.mean(0)).norm(dim=-1)
    assert out["ate_rmse"].item() == pytest.approx((spread**2).mean().sqrt().item())
    with pytest.raises(ValueError):
        ate(GT, GT, align="sim2")


def test_matches_evo_ape_on_random_trajectories():
    main_ape = pytest.importorskip("evo.main_ape")
    from evo.core.metrics import PoseRelation
    from evo.core.trajectory import PosePath3D

    for seed in range(5):
        gt = random_c2w(30, seed)
        est = random_c2w(30, seed + 100, step=0.3)
        result = main_ape.ape(
            PosePath3D(poses_se3=list(gt.numpy())),
            PosePath3D(poses_se3=list(est.numpy())),
            PoseRelation.translation_part,
            align=True,
            correct_scale=True,
        )
        ours = ate(positions_from_c2w(est), positions_from_c2w(gt))
        for name, key in (("ate_rmse", "rmse"), ("ate_mean", "mean"), ("ate_max", "max")):
            assert ours[name].item() == pytest.approx(float(result.stats[key]), rel=1e-9), (seed, name)


def test_chain_relative_poses_round_trip():
    c2w = random_c2w(7, 1)
    T_rel = relative_pose(c2w[:-1], c2w[1:])  # frame i -> frame i+1
    chained = chain_relative_poses(T_rel)
    assert torch.equal(chained[0], torch.eye(4, dtype=F64))
    assert torch.allclose(chained, inverse_transformation(c2w[0]) @ c2w, atol=1e-12)


def test_positions_conventions():
    c2w = random_c2w(4, 2)
    assert torch.equal(positions_from_c2w(c2w), c2w[:, :3, 3])
    w2c = torch.linalg.inv(c2w)
    assert torch.allclose(positions_from_c2w(c2w, "w2c_translation"), w2c[:, :3, 3], atol=1e-12)


def test_relative_errors():
    gt = random_c2w(10, 3)
    est = gt.clone()
    est[:, :3, 3] *= 0.5  # same motion at half scale
    out = relative_errors(est, gt, torch.tensor(2.0, dtype=F64))
    assert all(v.item() < 1e-6 for v in out.values())
    spin = torch.eye(4, dtype=F64)
    spin[:3, :3] = axis_angle_to_rotation_matrix(torch.tensor([[0.0, 0.0, math.radians(9.0)]], dtype=F64))[0]
    turned = gt.clone()
    turned[5:] = gt[4] @ spin @ inverse_transformation(gt[4]) @ gt[5:]  # only step 4 -> 5 turns by 9 deg more
    out = relative_errors(turned, gt, torch.tensor(1.0, dtype=F64))
    assert out["rpe_rot_deg"].item() == pytest.approx(9.0 / 9, rel=1e-6)  # one of 9 steps is off by 9 deg
    still = gt.clone()
    still[:, :3, 3] = 0
    assert relative_errors(still, gt, torch.tensor(1.0, dtype=F64))["rpe_trans_dir_deg"].isnan()


def test_metric_averages_clips_and_two_updates_equal_one():
    gt = torch.stack([random_c2w(8, s) for s in range(3)])
    est = torch.stack([random_c2w(8, s + 10) for s in range(3)])
    split, joint = TrajectoryMetrics(), TrajectoryMetrics()
    split.update(est[0], gt[0])
    split.update(est[1:], gt[1:])
    joint.update(est, gt)
    a, b = split.compute(), joint.compute()
    for name in b:
        assert torch.allclose(a[name], b[name], rtol=1e-12), name
    per_clip = [ate(positions_from_c2w(e), positions_from_c2w(g))["ate_rmse"] for e, g in zip(est, gt)]
    assert b["ate_rmse"].item() == pytest.approx(torch.stack(per_clip).mean().item(), rel=1e-12)
    assert b["n_clips"].item() == 3


def test_step_correlations():
    """1 for the GT's motion at another scale, −1 for a component of the wrong sign, undefined for
    one motion at every step; pooled over the steps of all clips."""
    gt = torch.stack([random_c2w(12, s) for s in range(2)])
    half = gt.clone()
    half[..., :3, 3] *= 0.5
    metric = StepCorrelation()
    metric.update(half, gt)
    out = metric.compute()
    assert all(out[name].item() == pytest.approx(1.0, abs=1e-9) for name in STEP_NAMES)
    mirror = torch.diag(torch.tensor([-1.0, 1.0, 1.0, 1.0], dtype=F64))
    mirrored = StepCorrelation()
    mirrored.update(mirror @ gt @ mirror, gt)  # x translation, y and z rotation change sign
    out = mirrored.compute()
    signs = {"tx": -1, "ty": 1, "tz": 1, "rx": 1, "ry": -1, "rz": -1}
    for axis, sign in signs.items():
        assert out[f"step_corr_{axis}"].item() == pytest.approx(sign, abs=1e-9), axis
    straight = StepCorrelation()
    one_motion = chain_relative_poses(relative_pose(gt[0, 1:2], gt[0, 0:1]).expand(11, 4, 4))
    straight.update(torch.stack([one_motion, one_motion]), gt)
    assert all(straight.compute()[name].isnan() for name in STEP_NAMES)
    noisy = StepCorrelation()
    noisy.update(torch.stack([random_c2w(12, s + 20) for s in range(2)]), gt)  # unrelated motion
    assert all(abs(noisy.compute()[name].item()) < 0.5 for name in STEP_NAMES)
