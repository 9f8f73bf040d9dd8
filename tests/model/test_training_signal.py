"""The objective gives the right signal: gradients reach every network, terms have the expected sign,
the calibration switch removes exactly its two terms, and one clip can be overfit."""

import pytest
import torch

from mononerf.geometry.poses import relative_pose
from mononerf.losses.calibration import reprojection
from mononerf.lit.module import MonoNeRFModule
from mononerf.losses.objective import LossWeights, scale_only_gradient

ADAM = {"_target_": "torch.optim.Adam", "_partial_": True, "lr": 1e-3}


def small_module(calibration: bool = True, planes: int = 8) -> MonoNeRFModule:
    torch.manual_seed(0)
    return MonoNeRFModule(
        net={"num_planes": planes, "num_scales": 2, "depth_encoder": {"width": 0.5}},
        loss={},
        optimizer=ADAM,
        calibration=calibration,
    )


def test_gradients_reach_all_three_networks(clip_batch):
    module = small_module()
    terms = module.objective(clip_batch, module.model(clip_batch))
    assert all(torch.isfinite(v) for v in terms.values())
    terms["total"].backward()
    for net in (module.model.depth_encoder, module.model.pose_encoder, module.model.mpi_decoder):
        grads = [p.grad.abs().sum() for p in net.parameters() if p.grad is not None]
        assert grads and sum(grads) > 0


def pose_gradient(module, batch, terms_to_use) -> float:
    module.zero_grad()
    terms = module.objective(batch, module.model(batch))
    sum(terms[k] for k in terms_to_use).backward()
    return sum(float(p.grad.abs().sum()) for p in module.model.pose_encoder.parameters() if p.grad is not None)


def test_pose_is_learnt_from_reprojection_and_from_rendering_only_without_calibration(clip_batch):
    on = small_module(True)
    assert pose_gradient(on, clip_batch, ["l1", "ssim"]) == 0.0
    assert pose_gradient(on, clip_batch, ["reproj"]) > 0.0
    off = small_module(False)
    assert pose_gradient(off, clip_batch, ["l1", "ssim"]) > 0.0


def test_translation_spread_flags_one_motion_for_every_pair(clip_batch):
    module = small_module()
    with torch.no_grad():
        out = module.model(clip_batch)
    assert module._collapse_statistics(out)["stats/translation_spread"] > 0  # an untrained net still varies
    T = torch.eye(4).repeat(2, 2, 1, 1)  # (B, M): per target slot the clips move by 1 and 3 along z
    T[:, 0, 2, 3], T[:, 1, 2, 3] = torch.tensor([1.0, 3.0]), torch.tensor([-1.0, -3.0])
    out["T_s2t"] = T
    assert module._collapse_statistics(out)["stats/translation_spread"].item() == pytest.approx(0.5)  # 1 from the mean 2
    out["T_s2t"] = torch.eye(4).repeat(2, 2, 1, 1)
    out["T_s2t"][:, :, :3, 3] = torch.tensor([0.1, -0.2, 0.3])  # the same motion for every pair
    assert module._collapse_statistics(out)["stats/translation_spread"].item() == pytest.approx(0.0, abs=1e-6)
    out["T_s2t"] = out["T_s2t"][:1]  # one clip: no spread to measure, so none is logged
    assert "stats/translation_spread" not in module._collapse_statistics(out)


def test_consistency_calibrates_only_the_scale_of_the_monocular_depth():
    disp = (torch.rand(2, 1, 5, 6) + 0.2).requires_grad_()
    depth = 1.0 / disp
    calibrated = scale_only_gradient(depth)
    assert torch.allclose(calibrated, depth)
    weights = torch.rand(2, 1, 5, 6)
    (weights / calibrated).sum().backward()
    grad = disp.grad.flatten(1)
    assert (grad.abs() > 0).all()
    assert torch.allclose(grad, grad[:, :1].expand_as(grad))  # one value per image: its scale
    full = disp.detach().clone().requires_grad_()
    (weights / (1.0 / full)).sum().backward()
    assert not torch.allclose(full.grad.flatten(1), full.grad.flatten(1)[:, :1].expand_as(grad))


def test_calibration_off_removes_exactly_consist_and_reproj(clip_batch):
    on, off = small_module(True), small_module(False)
    torch.manual_seed(1)
    t_on = on.objective(clip_batch, on.model(clip_batch))
    torch.manual_seed(1)
    t_off = off.objective(clip_batch, off.model(clip_batch))
    assert t_on["consist"] > 0 and t_on["reproj"] > 0
    assert t_off["consist"] == 0 and t_off["reproj"] == 0
    for key in ("l1", "ssim", "smooth", "smooth_mono", "distortion"):
        assert torch.allclose(t_on[key], t_off[key]), key


def test_distortion_weight_adds_exactly_its_term(clip_batch):
    module = small_module()
    out = module.model(clip_batch)
    module.objective.w.distortion = 0.0
    torch.manual_seed(1)  # the auto-masking's tie-breaking noise
    plain = module.objective(clip_batch, out)
    assert plain["distortion"] == 0  # not computed at weight 0
    module.objective.w.distortion = 0.5
    torch.manual_seed(1)
    weighted = module.objective(clip_batch, out)
    assert weighted["distortion"] > 0
    assert torch.allclose(weighted["total"] - plain["total"], 0.5 * weighted["distortion"])
    weighted["distortion"].backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in module.model.mpi_decoder.parameters())


def test_unknown_consistency_gradient_is_refused():
    with pytest.raises(ValueError, match="loss.consist_grad"):
        LossWeights(consist_grad="mono")


def test_ground_truth_depth_and_pose_give_near_zero_reprojection(clip_batch):
    b = clip_batch
    s = int(b["source_index"][0])
    targets = [j for j in range(b["images"].shape[1]) if j != s]
    T = torch.stack([relative_pose(b["c2w"][:, s], b["c2w"][:, j]) for j in targets], dim=1)
    depth = b["depth"][:, s].clamp_min(0.1)
    gt, _ = reprojection(b["images"][:, s], b["images"][:, targets], depth, T, b["K"][:, s])
    zero, _ = reprojection(b["images"][:, s], b["images"][:, targets], depth, torch.eye(4).expand_as(T), b["K"][:, s])
    wrong, _ = reprojection(b["images"][:, s], b["images"][:, targets], depth, torch.linalg.inv(T), b["K"][:, s])
    assert gt < 0.5 * zero and gt < 0.5 * wrong
    motion = torch.linalg.inv(T)  # each target camera in the source camera's frame
    assert (motion[..., 0, 3].abs() > 0.02).all()  # every pair moves sideways too
    motion[..., 0, 3] *= -1  # the same steps, sideways the other way
    sideways, _ = reprojection(b["images"][:, s], b["images"][:, targets], depth, torch.linalg.inv(motion), b["K"][:, s])
    assert gt < 0.8 * sideways  # the loss tells the sign of the sideways motion (its x axis is the data's)


@pytest.mark.slow
def test_one_clip_can_be_overfit(clip_batch):
    """1000 CPU steps on one clip, the learning rate annealed to 0 (cosine) so that the last step's
    loss is a settled value, not a point of Adam's oscillation at a constant rate (there its L1 swung
    between 40 % and 28 % of the first from step 350 to 800): the photometric loss falls to under a
    third and the rendered targets beat copying the source frame."""
    module = small_module(planes=8)
    batch = {k: v[:1] if torch.is_tensor(v) else v for k, v in clip_batch.items()}
    optimizer = torch.optim.Adam(module.parameters(), lr=1e-3)
    steps = 1000
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, steps)
    first = None
    for _ in range(steps):
        out = module.model(batch)
        terms = module.objective(batch, out)
        optimizer.zero_grad()
        terms["total"].backward()
        optimizer.step()
        schedule.step()
        first = first if first is not None else float(terms["l1"])
    module.eval()
    with torch.no_grad():
        out = module.model(batch)
    s, targets = out["source_index"], out["target_index"]
    truth = batch["images"][:, targets].flatten(0, 1)
    copy = batch["images"][:, s].expand_as(truth)
    psnr = lambda a: float(-10 * torch.log10(((a - truth) ** 2).mean()))
    assert float(terms["l1"]) < first / 3
    assert psnr(out["target"][0]["rgb"]) > psnr(copy) + 1.0


def test_the_encoders_see_network_images_and_the_losses_the_images(clip_batch):
    """With ``network_images`` (colour-jittered frames), the depth and pose encoders run on them,
    while the source blending and the losses keep the batch's ``images``."""
    module = small_module()
    module.model.eval()
    other = clip_batch["images"].flip(-1)
    with torch.no_grad():
        seen = module.model({**clip_batch, "network_images": other})
        plain = module.model({**clip_batch, "images": other})
        own = module.model(clip_batch)
    torch.testing.assert_close(seen["mono_disp"][0], plain["mono_disp"][0])
    torch.testing.assert_close(seen["T_s2t"], plain["T_s2t"])
    assert not torch.allclose(seen["mono_disp"][0], own["mono_disp"][0])
    blended = [out["source"][0]["rgb"] for out in (seen, plain, own)]
    assert not torch.allclose(blended[0], blended[1], atol=1e-3)  # the source colours are the images'
