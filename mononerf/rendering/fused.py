"""The fused CPU warp + composite (mononerf/native/warp_composite.cpp), built on first use.

``render_target``'s separable path as one C++ loop over blocks of target pixels: neither the warped
stack nor the weights are materialised as tensors of the PyTorch path's form. For training the
forward pass keeps 4 values per sample (the colour and the transmittance behind it, as many as the
planes hold), which the backward pass reads instead of sampling the planes again; where the pose is
trained through the rendering, the backward samples them again (it needs the taps' differences).
PyTorch has no such operator (``grid_sample`` followed by compositing writes and reads the whole
warped stack, and its backward scatters through a second stack), so it is written here, with its
own backward, and checked against the PyTorch path in tests/geometry/test_fused_render.py.

``mononerf.native`` compiles it for this CPU on first use. Without autograd it also renders planes
stored pixel-major, (B, D, H, W, 4) RGBσ per pixel (``forward_pixel_major``). ``available()`` is
False (and the renderer uses the PyTorch path, with one warning) when it cannot be built or when
``MONONERF_FUSED_RENDER=0``.
"""

import os
from functools import cache

import torch
from torch.autograd.function import once_differentiable

from mononerf import native


@cache
def available() -> bool:
    """Whether the fused kernel is enabled and built (builds it on the first call)."""
    return os.environ.get("MONONERF_FUSED_RENDER", "1") != "0" and native.load()


def pixel_major_is_vectorised() -> bool:
    """Whether the kernel renders pixel-major planes (``MPI.to_pixel_major``) with SIMD: built for
    AVX2 without AVX-512, where a view renders faster than from planar planes (3–11 % with the AVX2
    build on a Zen 4; docs/benchmarks.md). Elsewhere that layout is rendered by a lane loop, slower
    than the planar path."""
    return available() and bool(torch.ops.mononerf_render.pixel_major_vectorised())


def usable(planes: torch.Tensor) -> bool:
    """Whether the fused kernel can render these (B, D, C, H, W) planes: CPU, float32/float64, H, W ≥ 2, built."""
    return (
        planes.device.type == "cpu"
        and planes.dtype in (torch.float32, torch.float64)
        and min(planes.shape[-2:]) >= 2
        and available()
    )


def warp_composite(rgb, sigma, u, v, disparity, gaps, scale, numer, denom, constants) -> tuple[torch.Tensor, ...]:
    """(image (B,3,HW), depth, opacity and the count of planes sampled inside the source image
    (B,HW)) of the separable render of planes rgb (B,D,3,H,W) and sigma (B,D,1,H,W); see
    warp_composite.cpp.

    Where only the planes need gradients (the pose is fixed, as in default training), the forward
    pass keeps its samples for the backward (4 values per sample, as many as the planes), which then
    reads them instead of sampling the planes again. Grad mode is off inside an autograd Function's
    forward, so that is decided here."""
    geometry = (u, v, disparity, gaps, scale, numer, denom)  # as WarpComposite.backward's needs_input_grad[2:]
    keep = torch.is_grad_enabled() and (rgb.requires_grad or sigma.requires_grad) and not any(t.requires_grad for t in geometry)
    return WarpComposite.apply(rgb, sigma, u, v, disparity, gaps, scale, numer, denom, constants, keep)


class WarpComposite(torch.autograd.Function):
    """``warp_composite``'s autograd: the kernel's forward, and its backward with the kept samples."""

    @staticmethod
    def forward(ctx, rgb, sigma, u, v, disparity, gaps, scale, numer, denom, constants, keep):
        inputs = [t.contiguous() for t in (rgb, sigma, u, v, disparity, gaps, scale, numer, denom)]
        image, depth, opacity, valid, kept = torch.ops.mononerf_render.forward(*inputs, *constants, keep)
        ctx.save_for_backward(*inputs, kept)
        ctx.constants = constants
        ctx.mark_non_differentiable(valid)
        return image, depth, opacity, valid

    @staticmethod
    @once_differentiable  # the kernel's backward is not itself differentiable: a double backward raises
    def backward(ctx, g_image, g_depth, g_opacity, _):
        grads = [g.contiguous() for g in (g_image, g_depth, g_opacity)]  # unused outputs come as zeros
        # The rays' and planes' geometry (u, v, gaps, scale, numer, denom) is fixed where the pose is
        # not trained through the rendering (the default): the kernel then skips its gradients.
        geometry = any(ctx.needs_input_grad[2:])
        *inputs, kept = ctx.saved_tensors
        g_rgb, g_sigma, *g_geometry = torch.ops.mononerf_render.backward(*inputs, *grads, kept, *ctx.constants, geometry)
        g_u, g_v, g_gaps, g_scale, g_numer, g_denom = g_geometry if geometry else (None,) * 6
        return g_rgb, g_sigma, g_u, g_v, None, g_gaps, g_scale, g_numer, g_denom, None, None

