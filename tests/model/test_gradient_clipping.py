"""Gradient clipping under each precision (``MonoNeRFModule.configure_gradient_clipping``) with the
fused Adam of ``conf/optim/adam.yaml``: Lightning's mixed-precision plugin refuses to clip for it,
a check meant for fp16's gradient scaler, which bf16 does not use."""

import pytest
import torch
from lightning.pytorch.plugins.precision import MixedPrecision, Precision

from mononerf.lit.module import MonoNeRFModule

CLIP = 1.0


class Trainer:
    """What the clipping hooks read of a ``Trainer``."""

    gradient_clip_val, gradient_clip_algorithm = CLIP, "norm"

    def __init__(self, precision_plugin):
        self.precision_plugin = precision_plugin


def module_and_fused_adam(plugin) -> tuple[MonoNeRFModule, torch.optim.Optimizer]:
    torch.manual_seed(0)
    module = MonoNeRFModule(
        net={"num_planes": 4, "num_scales": 2, "depth_encoder": {"width": 0.5}},
        loss={},
        optimizer={"_target_": "torch.optim.Adam", "_partial_": True, "lr": 1e-3, "fused": True},
    )
    module.trainer = Trainer(plugin)
    for p in module.parameters():
        p.grad = torch.randn_like(p)
    return module, module.configure_optimizers()  # no scheduler: the optimizer itself


def total_norm(module) -> float:
    """In float64: a float32 norm of the 16.8 million gradients is off by 6e-4 relative on the CPU."""
    return torch.linalg.vector_norm(torch.cat([p.grad.flatten() for p in module.parameters()]).double()).item()


def test_lightning_alone_refuses_to_clip_for_the_fused_optimizer_under_bf16():
    module, optimizer = module_and_fused_adam(MixedPrecision("bf16-mixed", "cpu"))
    with pytest.raises(RuntimeError, match="does not allow for gradient clipping"):
        module.trainer.precision_plugin.clip_gradients(optimizer, CLIP, "norm")


@pytest.mark.parametrize("plugin", [Precision(), MixedPrecision("bf16-mixed", "cpu")], ids=["32-true", "bf16-mixed"])
def test_gradients_are_clipped_to_the_norm(plugin):
    module, optimizer = module_and_fused_adam(plugin)
    before = total_norm(module)
    assert before > 10 * CLIP
    module.configure_gradient_clipping(optimizer, CLIP, "norm")
    assert total_norm(module) == pytest.approx(CLIP, rel=1e-4)


def test_no_clipping_without_a_value():
    module, optimizer = module_and_fused_adam(MixedPrecision("bf16-mixed", "cpu"))
    before = [p.grad.clone() for p in module.parameters()]
    module.trainer.gradient_clip_val = None
    module.configure_gradient_clipping(optimizer, None, None)
    assert all(torch.equal(a, p.grad) for a, p in zip(before, module.parameters()))
