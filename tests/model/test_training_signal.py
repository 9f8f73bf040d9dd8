"""The objective gives the right signal: gradients reach every network, terms have the expected sign,
the calibration switch removes exactly its two terms, every configured weight reaches its term, the
targets are rendered with the intrinsics and validity threshold of each scale, and one clip can be
overfit."""

import pytest
import torch
import torch.nn.functional as F
from omegaconf import OmegaConf

from mononerf.geometry.poses import relative_pose
from mononerf.losses.calibration import reprojection
from mononerf.lit.module import MonoNeRFModule
from mononerf.losses.objective import LossWeights, MonoNeRFObjective, scale_only_gradient
from mononerf.losses.photometric import dssim_map
from mononerf.losses.smoothness import edge_aware_smoothness
from mononerf.models.mononerf import MonoNeRF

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


WEIGHTS = {"l1": 0.7, "ssim": 1.3, "smooth": 0.05, "smooth_mono": 0.002, "distortion": 0.4, "consist": 0.6, "reproj": 0.9}
OVERRIDES = {**WEIGHTS, "ssim_window": 3, "scale_decay": 0.5, "automask": True, "consist_grad": "both", "consist_normalise": False}


def fake_clip_and_outputs(scales: int = 3, size: int = 16, planes: int = 4) -> tuple[dict, dict]:
    """A clip of 3 random frames (source 1) and random model outputs at ``scales`` scales."""
    torch.manual_seed(0)
    B, N, M = 2, 3, 2
    K = torch.tensor([[12.0, 0, (size - 1) / 2], [0, 12.0, (size - 1) / 2], [0, 0, 1]]).expand(B, N, 3, 3)
    batch = {"images": torch.rand(B, N, 3, size, size), "K": K.clone()}
    T = torch.eye(4).repeat(B, M, 1, 1)
    T[..., :3, 3] = 0.05 * torch.randn(B, M, 3)
    out = {"source_index": 1, "target_index": torch.tensor([0, 2]), "T_s2t": T}
    out["source"], out["target"], out["mono_disp"] = [], [], []
    for scale in range(scales):
        h = size // 2**scale
        out["source"].append({"depth": 3 * torch.rand(B, 1, h, h) + 0.5, "weights": torch.rand(B, planes, 1, h, h).softmax(1)})
        out["target"].append({"rgb": torch.rand(B * M, 3, h, h), "mask": (torch.rand(B * M, 1, h, h) > 0.3).float()})
        out["mono_disp"].append(torch.rand(B, 1, h, h) + 0.2)
    out["mono_depth"] = [1.0 / d for d in out["mono_disp"]]
    return batch, out


def test_objective_total_is_the_sum_of_the_terms_each_with_its_own_weight():
    batch, out = fake_clip_and_outputs()
    terms = MonoNeRFObjective(LossWeights(**OVERRIDES))(batch, out)
    assert all(terms[k] > 0 for k in WEIGHTS)
    torch.testing.assert_close(terms["total"], sum(w * terms[k] for k, w in WEIGHTS.items()))


def test_objective_terms_use_the_configured_ssim_window_disparity_and_scale_decay():
    """Reference: per scale s (weight 0.5^s, normalised by their sum) the masked DSSIM over a 3×3
    window and L1 against the area-downsampled targets, and the edge-aware smoothness of the
    rendered disparity 1/D̂ and of the monocular disparity, divided by 2^s."""
    batch, out = fake_clip_and_outputs()
    terms = MonoNeRFObjective(LossWeights(**OVERRIDES))(batch, out)
    images = batch["images"]
    targets, source = images[:, [0, 2]].flatten(0, 1), images[:, 1]
    reference = {k: torch.zeros(()) for k in ("l1", "ssim", "smooth", "smooth_mono")}
    scale_weights = [0.5**s for s in range(3)]
    for s, sw in enumerate(scale_weights):
        tgt, src = F.avg_pool2d(targets, 2**s), F.avg_pool2d(source, 2**s)
        rgb, mask = out["target"][s]["rgb"], out["target"][s]["mask"]
        reference["l1"] += sw * ((rgb - tgt).abs().mean(1, keepdim=True) * mask).sum() / mask.sum()
        reference["ssim"] += sw * (dssim_map(rgb, tgt, 3) * mask).sum() / mask.sum()
        disparity = 1.0 / out["source"][s]["depth"].clamp_min(1e-3)
        reference["smooth"] += sw * edge_aware_smoothness(disparity, src) / 2**s
        reference["smooth_mono"] += sw * edge_aware_smoothness(out["mono_disp"][s], src) / 2**s
    for key, value in reference.items():
        torch.testing.assert_close(terms[key], value / sum(scale_weights), msg=lambda m: f"{key}: {m}")


def test_module_passes_every_loss_override_to_the_objective():
    net = {"num_planes": 4, "num_scales": 1, "depth_encoder": {"width": 0.5}}
    for loss in (OVERRIDES, OmegaConf.create(OVERRIDES)):
        module = MonoNeRFModule(net=net, loss=loss, optimizer=ADAM)
        assert module.objective.w == LossWeights(**OVERRIDES)
        assert module.objective.w.smooth == 0.05 and module.objective.w.ssim_window == 3


def tiny_model(**kwargs) -> MonoNeRF:
    torch.manual_seed(0)
    net = {"num_planes": 4, "num_scales": 3, "depth_encoder": {"width": 0.5}, "mpi_decoder": {"channels": (8, 8, 8, 8, 8)}}
    return MonoNeRF(**{**net, **kwargs}).eval()


def still_clip(size: int = 64) -> dict:
    """One clip of three identical random frames."""
    torch.manual_seed(1)
    K = torch.tensor([[0.9 * size, 0, (size - 1) / 2], [0, 1.1 * size, (size - 1) / 2], [0, 0, 1]])
    return {"images": torch.rand(1, 1, 3, size, size).expand(1, 3, 3, size, size), "K": K.expand(1, 3, 3, 3), "source_index": 1}


def test_with_the_identity_pose_every_scale_renders_the_targets_as_the_source(monkeypatch):
    """A still camera: each target, rendered with the target intrinsics scaled as the MPI, is the
    source view at every scale."""
    model = tiny_model()
    monkeypatch.setattr(model.pose_encoder, "forward", lambda source, target, first: torch.eye(4).expand(len(source), 4, 4))
    with torch.no_grad():
        out = model(still_clip())
    assert len(out["target"]) == 3
    for scale, (rs, rt) in enumerate(zip(out["source"], out["target"])):
        assert rt["rgb"].shape[-1] == 64 // 2**scale
        torch.testing.assert_close(rt["rgb"], rs["rgb"].expand_as(rt["rgb"]), atol=1e-5, rtol=1e-5, msg=lambda m: f"scale {scale}: {m}")


def test_forward_renders_the_targets_with_the_configured_min_valid_planes():
    batch = still_clip()
    with torch.no_grad():
        default = tiny_model()(batch)
        strict = tiny_model(min_valid_planes=5)(batch)  # more than the 4 planes: no pixel is valid
    for scale in range(3):
        assert default["target"][scale]["mask"].sum() > 0
        assert strict["target"][scale]["mask"].sum() == 0
