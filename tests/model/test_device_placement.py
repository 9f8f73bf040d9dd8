"""Every tensor the model, its objective and the inference helpers make follows its inputs' device.

Without a GPU this is checked with the default device set to ``meta``: a tensor made without
``device=`` then lands on ``meta``, and the first operation that meets the CPU inputs fails
("Tensor on device meta is not on the expected device cpu"), as it would meet CUDA inputs on a
GPU, or (indexing a CPU tensor with a ``meta`` index) reads garbage; so each test also compares
its numbers with the same computation outside the probe. The renderer runs its PyTorch path, the
one a GPU uses (the fused kernel is CPU-only). The probe is stricter than CUDA, which accepts 0-d
CPU tensors as operands; torchmetrics' own computations make such tensors, so its metrics are not
run inside it.
"""

import pytest
import torch

from mononerf.evaluation.depth import DepthEvaluation, gt_depths
from mononerf.evaluation.nvs import NVSEvaluation, split_pairs
from mononerf.evaluation.pose import constant_velocity_trajectory, predict_trajectories
from mononerf.lit.module import MonoNeRFModule
from mononerf.metrics.depth import depth_errors, resize_to
from mononerf.metrics.trajectory import TrajectoryMetrics
from mononerf.predict import inference
from mononerf.rendering import fused

ADAM = {"_target_": "torch.optim.Adam", "_partial_": True, "lr": 1e-3}


@pytest.fixture
def pytorch_renderer(monkeypatch):
    monkeypatch.setattr(fused, "usable", lambda planes: False)


def small_module(calibration: bool = True) -> MonoNeRFModule:
    torch.manual_seed(0)
    return MonoNeRFModule(
        net={"num_planes": 4, "num_scales": 2, "depth_encoder": {"width": 0.5}},
        loss={"automask": True},
        optimizer=ADAM,
        calibration=calibration,
    )


def on_default_device(device: str, compute):
    """``compute()`` with the default device set to ``device``, from the same random state."""
    torch.manual_seed(1)
    with torch.device(device):
        return compute()


def test_the_probe_catches_a_tensor_made_on_the_default_device():
    with torch.device("meta"), pytest.raises(RuntimeError, match="meta"):
        torch.ones(3, device="cpu") * torch.tensor(2.0)


@pytest.mark.parametrize("calibration", [True, False])
def test_training_step_makes_no_tensor_on_the_default_device(pytorch_renderer, clip_batch, calibration):
    module = small_module(calibration)

    def step() -> dict:
        module.zero_grad()
        out = module.model(clip_batch)
        terms = module.objective(clip_batch, out)
        terms["total"].backward()
        grads = torch.cat([p.grad.flatten() for p in module.parameters() if p.grad is not None])
        return {**terms, **module._collapse_statistics(out), "grads": grads}

    expected, probed = (on_default_device(device, step) for device in ("cpu", "meta"))
    assert torch.isfinite(expected["total"]) and expected.keys() == probed.keys()
    for name, value in expected.items():
        torch.testing.assert_close(probed[name], value, msg=name)


def test_inference_makes_no_tensor_on_the_default_device(pytorch_renderer, clip_batch):
    model = small_module().model.eval()
    frames, K = clip_batch["images"][0], clip_batch["K"][0, 0]
    T = torch.eye(4).repeat(2, 1, 1)
    T[:, :3, 3] = torch.tensor([[0.05, 0.0, 0.0], [0.0, 0.0, 0.1]])

    def run() -> dict:
        return {
            "rendered_depth": inference.depth_maps(model, frames, K, batch_size=2, source="rendered"),
            "monocular_depth": inference.depth_maps(model, frames, K, batch_size=2, source="monocular"),
            "trajectory": inference.trajectory(model, frames, batch_size=2),
            "views": inference.render_views(model, inference.mpi_of(model, frames[1]), K, T, batch_size=2),
            "error": torch.tensor(inference.photometric_error(model, frames, K, [(0, 1, 2)], batch_size=1), device="cpu"),
        }

    expected, probed = (on_default_device(device, run) for device in ("cpu", "meta"))
    assert expected["views"].shape == (2, *frames.shape[1:]) and expected["trajectory"].shape == (3, 4, 4)
    for name, value in expected.items():
        assert torch.isfinite(value).all(), name
        torch.testing.assert_close(probed[name], value, msg=name)


def test_evaluation_makes_no_tensor_on_the_default_device(pytorch_renderer, clip_batch):
    """The evaluations' model side (depth, trajectories, rendered pairs at every pose scale) and our
    own metrics' per-item computations (Eigen errors, Sim(3)-aligned ATE and relative errors)."""
    model = small_module().model.eval()
    pairs = {**clip_batch, "images": clip_batch["images"][:, :2], "K": clip_batch["K"][:, :2], "c2w": clip_batch["c2w"][:, :2]}
    pairs["source_index"] = torch.zeros(len(pairs["images"]), dtype=torch.int64)
    pairs["depth"] = clip_batch["depth"][:, :2]

    @torch.no_grad()
    def run() -> dict:
        pred = DepthEvaluation(model, depth_source="rendered").predict(clip_batch)
        gt = gt_depths(clip_batch)[0]
        errors = depth_errors(resize_to(pred[:1], gt.shape[-2:])[0], gt[0], 0.1, 10.0, True, None)
        est = predict_trajectories(model, clip_batch["images"])
        trajectory = TrajectoryMetrics().clip_metrics(est[0], clip_batch["c2w"][0].double())
        renders = {
            f"render_{mode}": NVSEvaluation(model, pose_scale=mode, lpips_net=None).render(split_pairs(pairs))
            for mode in ("predicted", "depth", "none")
        }
        constant = constant_velocity_trajectory(clip_batch["c2w"][0].double())
        return {"depth": pred, **errors, "trajectory": est, **trajectory, **renders, "constant_velocity": constant}

    expected, probed = (on_default_device(device, run) for device in ("cpu", "meta"))
    for name, value in expected.items():
        assert torch.isfinite(value).all(), name
        torch.testing.assert_close(probed[name], value, msg=name)
