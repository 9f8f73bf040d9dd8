"""Pose protocol: chaining, zero-motion baseline, TUM export / predictions round trip, plots."""

import math

import pytest
import torch
from eval_fakes import StubModel, make_batch
from kornia.geometry.conversions import axis_angle_to_rotation_matrix

from mononerf.evaluation import io
from mononerf.evaluation.pose import PoseEvaluation, predict_trajectories
from mononerf.metrics.trajectory import ATE_NAMES


def batches():
    # two clips of seqA (frames 0-7 and 8-15) and one of seqB
    return [make_batch(["seqA", "seqB"], 8, seed=0), make_batch(["seqA"], 8, seed=3, first=8)]


def run(evaluation):
    for batch in batches():
        evaluation.update(batch)
    return evaluation.finish()


def similarity(c2w: torch.Tensor, scale: float = 3.0) -> torch.Tensor:
    """The same trajectory in another world frame: rotated, scaled and shifted."""
    rot = axis_angle_to_rotation_matrix(torch.tensor([[0.3, -0.2, 1.0]], dtype=c2w.dtype))[0]
    out = c2w.clone()
    out[:, :3, :3] = rot @ c2w[:, :3, :3]
    out[:, :3, 3] = scale * c2w[:, :3, 3] @ rot.T + torch.tensor([1.0, -2.0, 0.5], dtype=c2w.dtype)
    return out


def test_predicted_trajectory_chains_consecutive_poses():
    images = torch.rand(2, 5, 3, 8, 8)
    est = predict_trajectories(StubModel(translation=(0.0, 0.0, -0.1)), images)  # camera moves +z each frame
    assert est.shape == (2, 5, 4, 4)
    assert torch.allclose(est[:, :, 2, 3], torch.arange(5.0) * 0.1)


def test_identity_model_scores_like_the_zero_motion_baseline(tmp_path):
    metrics, baseline = run(PoseEvaluation(StubModel(), plots_dir=str(tmp_path), max_plots=2))
    for name in (*ATE_NAMES, "rpe_rot_deg"):
        assert metrics[name].item() == pytest.approx(baseline[name].item(), rel=1e-9)
        assert baseline[name].item() > 0.01
    assert metrics["n_clips"].item() == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["seqA_000000.png", "seqB_000000.png"]


def test_a_model_moving_straight_ahead_scores_like_the_constant_velocity_baseline():
    metrics, baseline = run(PoseEvaluation(StubModel(translation=[0.0, 0.0, -0.5])))  # X_t = X_s - 0.5 z: forward
    for name in (*ATE_NAMES, "rpe_trans_dir_deg"):
        assert metrics[name].item() == pytest.approx(baseline[f"constant_velocity_{name}"].item(), rel=1e-6), name
    assert 0 < baseline["constant_velocity_rpe_trans_dir_deg"].item() < 180


def test_exported_similar_gt_scores_perfectly(tmp_path):
    for seq, clips in (("seqA", [batches()[0]["c2w"][0], batches()[1]["c2w"][0]]), ("seqB", [batches()[0]["c2w"][1]])):
        c2w = torch.cat([similarity(c.double()) for c in clips])
        io.write_tum(tmp_path / f"{seq}.txt", 100.0 + torch.arange(len(c2w), dtype=torch.float64) / 30, c2w)
    metrics, baseline = run(PoseEvaluation(predictions=str(tmp_path)))
    for name in ("ate_rmse", "ate_max", "rpe_rot_deg", "rpe_trans"):
        assert metrics[name].item() < 1e-5, name
    assert metrics["scale"].item() == pytest.approx(1 / 3, rel=1e-5)
    assert baseline["ate_rmse"].item() > 0.01


def test_export_round_trip_reproduces_model_metrics(tmp_path):
    model = StubModel(translation=(0.05, 0.0, -0.2))
    model_metrics, _ = run(PoseEvaluation(model, export=str(tmp_path)))
    stamps, c2w = io.read_tum(tmp_path / "seqA.txt")
    assert len(stamps) == 16 and torch.all(stamps[1:] > stamps[:-1])
    assert torch.allclose(c2w[8], torch.eye(4, dtype=torch.float64))  # each clip chained from its first frame
    file_metrics, _ = run(PoseEvaluation(predictions=str(tmp_path)))
    for name in model_metrics:
        assert file_metrics[name].item() == pytest.approx(model_metrics[name].item(), rel=1e-6, abs=1e-9, nan_ok=True), name


def test_tum_round_trip_and_timestamp_matching(tmp_path):
    c2w = similarity(make_batch(["s"], 6)["c2w"][0].double())
    stamps = torch.tensor([0.0, 0.033367, 0.066733, 0.1, 1e4, 1e4 + 1e-3], dtype=torch.float64)
    io.write_tum(tmp_path / "s.txt", stamps, c2w)
    read_stamps, read_c2w = io.read_tum(tmp_path / "s.txt")
    assert torch.equal(read_stamps, stamps)
    assert torch.allclose(read_c2w, c2w, atol=1e-12)
    first = (tmp_path / "s.txt").read_text().split("\n")[0].split()
    assert len(first) == 8 and float(first[7]) == pytest.approx(math.sqrt(1 + c2w[0, :3, :3].trace().item()) / 2)
    assert io.match_timestamps(stamps[[3, 0]], read_stamps).tolist() == [3, 0]
    with pytest.raises(io.PredictionError, match=r"s.txt: no pose within 0.0001 s of timestamps \[0.5\]"):
        io.match_timestamps(torch.tensor([0.5], dtype=torch.float64), read_stamps, source=str(tmp_path / "s.txt"))
