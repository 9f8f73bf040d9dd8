"""The fused CPU warp + composite kernel against the PyTorch path of ``render_target``.

The PyTorch path is itself checked against the per-plane reference in test_rendering.py (which,
on the CPU, now runs through the fused kernel as well).
"""

import os
import subprocess
import sys

import pytest
import torch
from kornia.geometry.conversions import axis_angle_to_rotation_matrix

from mononerf.rendering import fused
from mononerf.rendering.mpi import MPI, render_target

if not fused.available():
    if os.environ.get("CI") == "true":
        raise RuntimeError("the fused CPU renderer did not build (see the warning above)")
    pytest.skip("the fused CPU renderer could not be built here (no C++ compiler or ninja)", allow_module_level=True)


def _scene(dtype, B=2, D=5, H=13, W=15):
    """Random planes, and a pose per item that moves some samples past the source border.

    13×15: H·W = 195 is not a multiple of the kernel's 4, 8 or 16 lanes, and every row is narrower
    than its 16- or 32-pixel window (AVX2 or AVX-512: all taps gathered). 24×70: most vectors read
    their taps through the window, on two or three rows; vectors across a row end or past the
    border are gathered.
    """
    torch.manual_seed(0)
    rgb = torch.rand(B, D, 3, H, W, dtype=dtype, requires_grad=True)
    sigma = (torch.rand(B, D, 1, H, W, dtype=dtype) * 4).requires_grad_()
    disparity = torch.linspace(2.0, 0.1, D, dtype=dtype)[None].repeat(B, 1)
    f = 14.0 * W / 15  # the same field of view at both sizes
    K = torch.tensor([[f, 0, W / 2], [0, f, H / 2], [0, 0, 1]], dtype=dtype)[None].repeat(B, 1, 1)
    return rgb, sigma, disparity, K


def _poses(twist: torch.Tensor, sideways: bool = False) -> torch.Tensor:
    """(2, 4, 4): a video step and a large sideways move, each perturbed by ``twist`` (6,); with
    ``sideways``, two translations along x alone, where neighbouring target pixels sample
    consecutive source pixels (the kernel's plain loads instead of its window or gathers)."""
    if sideways:
        base = [([0.0, 0.0, 0.0], [0.05, 0.0, 0.0]), ([0.0, 0.0, 0.0], [-3.0, 0.0, 0.0])]  # the second: near the border, off every plane
    else:
        base = [([0.03, -0.06, 0.02], [0.08, -0.04, 0.1]), ([0.1, 0.25, -0.05], [-0.6, 0.3, -0.2])]
    poses = []
    for axis_angle, translation in base:
        T = torch.eye(4, dtype=twist.dtype)
        T[:3, :3] = axis_angle_to_rotation_matrix((torch.tensor(axis_angle, dtype=twist.dtype) + twist[:3])[None])[0]
        T[:3, 3] = torch.tensor(translation, dtype=twist.dtype) + twist[3:]
        poses.append(T)
    return torch.stack(poses)


@pytest.mark.parametrize("size", [(13, 15), (24, 70)])
@pytest.mark.parametrize("dtype, atol", [(torch.float64, 1e-10), (torch.float32, 2e-5)])
@pytest.mark.parametrize("pose_grad", [True, False])
@pytest.mark.parametrize("sideways", [False, True])
def test_fused_render_and_gradients_match_the_pytorch_path(dtype, atol, size, pose_grad, sideways):
    """With a trained pose, and with a fixed one (the kernel then computes the planes' gradients only)."""
    rgb, sigma, disparity, K = _scene(dtype, H=size[0], W=size[1])
    twist = torch.zeros(6, dtype=dtype, requires_grad=pose_grad)
    inputs = (rgb, sigma, twist) if pose_grad else (rgb, sigma)
    outputs, grads = [], []
    for use_fused in (True, False):
        out = render_target(MPI(rgb=rgb, sigma=sigma, disparity=disparity), K, K, _poses(twist, sideways), fused=use_fused)
        weights = torch.linspace(-1, 1, out["rgb"].numel(), dtype=dtype).view_as(out["rgb"])
        loss = (out["rgb"] * weights).sum() + out["depth"].sum() + 0.5 * out["opacity"].sum()
        outputs.append(out)
        grads.append(torch.autograd.grad(loss, inputs))
    fused_out, torch_out = outputs
    assert "weights" not in fused_out and "weights" in torch_out  # the fused kernel ran
    for key in ("rgb", "depth", "opacity", "mask"):
        assert torch.allclose(fused_out[key], torch_out[key], atol=atol, rtol=0), key
    assert ((torch_out["mask"] == 0).any(), (torch_out["mask"] == 1).any()) == (True, True)  # samples leave the image
    for name, ours, ref in zip(("rgb", "sigma", "pose"), *grads):
        assert ref.abs().max() > 1e-2, name
        assert torch.allclose(ours, ref, atol=atol * ref.abs().max(), rtol=0), name


@pytest.mark.parametrize("pose_grad", [True, False])
def test_fused_gradients_behind_opaque_content_match_the_pytorch_path(pose_grad):
    """Where the log-transmittance reaches its floor (e^-80) its gradient is 0: the backward must
    know which samples were clamped, whether it reads the forward's samples (fixed pose) or samples
    the planes again (trained pose)."""
    rgb, sigma, disparity, K = _scene(torch.float64, H=24, W=70)
    with torch.no_grad():
        sigma[:, 1, :, :, 20:] = 1e3  # opaque on the right of the second plane
    twist = torch.zeros(6, dtype=torch.float64, requires_grad=pose_grad)
    inputs = (rgb, sigma, twist) if pose_grad else (rgb, sigma)
    grads = []
    for use_fused in (True, False):
        out = render_target(MPI(rgb=rgb, sigma=sigma, disparity=disparity), K, K, _poses(twist), fused=use_fused)
        grads.append(torch.autograd.grad(out["rgb"].sum() + out["depth"].sum(), inputs))
    for name, ours, ref in zip(("rgb", "sigma", "pose"), *grads):
        assert torch.allclose(ours, ref, atol=1e-10 * ref.abs().max(), rtol=0), name
    g_sigma, g_sigma_ref = grads[0][1], grads[1][1]
    assert (g_sigma_ref[:, 2:] == 0).float().mean() > 0.5  # most of the planes behind get no gradient,
    assert (g_sigma[g_sigma_ref == 0] == 0).all()  # exactly (a clamped e^-80 taken as live leaves ~1e-29)


@pytest.mark.parametrize("pose_grad", [True, False])
def test_fused_render_of_see_through_planes_matches_the_pytorch_path(pose_grad):
    """Faint planes, the last one too: the opacity stays well below 1, so the depth's division by
    it, and that division's gradient, count."""
    rgb, sigma, disparity, K = _scene(torch.float64, H=24, W=70)
    with torch.no_grad():
        sigma.mul_(0.02)[:, -1] = 1e-4
    twist = torch.zeros(6, dtype=torch.float64, requires_grad=pose_grad)
    inputs = (rgb, sigma, twist) if pose_grad else (rgb, sigma)
    outputs, grads = [], []
    for use_fused in (True, False):
        out = render_target(MPI(rgb=rgb, sigma=sigma, disparity=disparity), K, K, _poses(twist), fused=use_fused)
        outputs.append(out)
        grads.append(torch.autograd.grad(out["rgb"].sum() + out["depth"].sum(), inputs))
    assert outputs[1]["opacity"].mean() < 0.8
    for key in ("rgb", "depth", "opacity"):
        assert torch.allclose(outputs[0][key], outputs[1][key], atol=1e-10, rtol=0), key
    for name, ours, ref in zip(("rgb", "sigma", "pose"), *grads):
        assert torch.allclose(ours, ref, atol=1e-10 * ref.abs().max(), rtol=0), name


def test_non_finite_source_intrinsics_render_without_crashing():
    """NaN or inf grid coordinates (here from the source's K) clamp to the border like any other:
    the kernel reads inside the planes, whatever it renders there."""
    rgb, sigma, disparity, K = _scene(torch.float32, H=24, W=70)
    for bad in (float("nan"), float("inf")):
        K_src = K.clone()
        K_src[:, 0, 0] = bad
        out = render_target(MPI(rgb=rgb, sigma=sigma, disparity=disparity), K_src, K, _poses(torch.zeros(6)))
        out["rgb"].sum().backward()
        assert out["rgb"].shape == (2, 3, 24, 70) and rgb.grad.shape == rgb.shape


def test_a_double_backward_through_the_kernel_raises():
    rgb, sigma, disparity, K = _scene(torch.float64)
    out = render_target(MPI(rgb=rgb, sigma=sigma, disparity=disparity), K, K, _poses(torch.zeros(6, dtype=torch.float64)))
    (g_sigma,) = torch.autograd.grad(out["rgb"].square().sum(), sigma, create_graph=True)
    with pytest.raises(RuntimeError, match="marked with @once_differentiable"):
        g_sigma.sum().backward()


@pytest.mark.parametrize("size", [(13, 15), (24, 70)])
@pytest.mark.parametrize("dtype, atol", [(torch.float64, 1e-10), (torch.float32, 2e-5)])
@pytest.mark.parametrize("pixel_major", [False, True])
def test_fused_render_without_autograd_matches(pixel_major, dtype, atol, size):
    rgb, sigma, disparity, K = _scene(dtype, H=size[0], W=size[1])
    mpi = MPI(rgb=rgb.detach(), sigma=sigma.detach(), disparity=disparity)
    T = _poses(torch.zeros(6, dtype=dtype))
    with torch.inference_mode():
        for min_valid in (1, 3, 5):  # the kernel's count of planes sampled inside the image, at each threshold
            ours = render_target(mpi.to_pixel_major() if pixel_major else mpi, K, K, T, min_valid)
            ref = render_target(mpi, K, K, T, min_valid, fused=False)
            assert "weights" not in ours
            for key in ("rgb", "depth", "opacity", "mask"):
                assert torch.allclose(ours[key], ref[key], atol=atol, rtol=0), key
            assert 0 < ref["mask"].mean() < 1, min_valid


def test_pixel_major_mpi_holds_the_same_planes_and_keeps_its_gradients():
    rgb, sigma, disparity, K = _scene(torch.float32)
    planar = MPI(rgb=rgb, sigma=sigma, disparity=disparity)
    pixel_major = planar.to_pixel_major()
    assert pixel_major.pixel_major.shape == (2, 5, 13, 15, 4) and pixel_major.pixel_major.is_contiguous()
    assert torch.equal(pixel_major.rgb, rgb) and torch.equal(pixel_major.sigma, sigma)
    repeated = pixel_major.repeat_interleave(2)
    assert repeated.pixel_major.shape[0] == 4 and torch.equal(repeated.rgb[1], rgb[0])
    T = _poses(torch.zeros(6))
    grads = [torch.autograd.grad(render_target(mpi, K, K, T)["rgb"].square().sum(), (rgb, sigma)) for mpi in (planar, pixel_major)]
    for ours, ref in zip(*grads):  # with autograd, the planar kernel renders the views of the copy
        assert torch.allclose(ours, ref, atol=1e-6, rtol=0)


def test_mpi_for_viewing_is_pixel_major_where_that_is_vectorised():
    rgb, sigma, disparity, _ = _scene(torch.float32)
    mpi = MPI(rgb=rgb.detach(), sigma=sigma.detach(), disparity=disparity)
    assert mpi.for_viewing() is mpi  # autograd is on
    with torch.no_grad():
        assert (mpi.for_viewing().pixel_major is not None) == fused.pixel_major_is_vectorised()


def test_fused_kernel_rejects_bad_shapes_with_a_clear_error():
    rgb, sigma = torch.rand(1, 3, 3, 8, 8), torch.rand(1, 3, 1, 8, 8)
    u = v = torch.zeros(1, 64, 2)
    per_plane, per_pixel = torch.ones(1, 3), torch.ones(1, 64)
    fused.available()
    with pytest.raises(RuntimeError, match=r"per-pixel inputs must be \(B, HW\)"):
        torch.ops.mononerf_render.forward(rgb, sigma, u, v, per_plane, per_plane, torch.ones(1, 63), per_plane, per_pixel, 1e3, -80.0, 1e-6, False)
    with pytest.raises(RuntimeError, match="contiguous CPU tensor of the planes' dtype"):
        torch.ops.mononerf_render.forward(rgb, sigma, u.double(), v, per_plane, per_plane, per_pixel, per_plane, per_pixel, 1e3, -80.0, 1e-6, False)
    with pytest.raises(RuntimeError, match=r"sigma must be \(B, D, 1, H, W\) like rgb"):
        torch.ops.mononerf_render.forward(rgb, sigma[:, :2], u, v, per_plane, per_plane, per_pixel, per_plane, per_pixel, 1e3, -80.0, 1e-6, False)
    with pytest.raises(RuntimeError, match=r"pixel-major planes must be \(B, D, H, W, 4\)"):
        torch.ops.mononerf_render.forward_pixel_major(rgb, u, v, per_plane, per_plane, per_pixel, per_plane, per_pixel, 1e3, -80.0, 1e-6)
    inputs = (rgb, sigma, u, v, per_plane, per_plane, per_pixel, per_plane, per_pixel)
    *_, kept = torch.ops.mononerf_render.forward(*inputs, 1e3, -80.0, 1e-6, True)
    grads = (torch.ones(1, 3, 64), torch.ones(1, 64), torch.ones(1, 64))
    with pytest.raises(RuntimeError, match="the kept samples must be the forward's"):
        torch.ops.mononerf_render.backward(*inputs, *grads, kept[:, :, :2], 1e3, -80.0, 1e-6, False)
    with pytest.raises(RuntimeError, match=r"reads the samples of forward\(..., keep=true\)"):
        torch.ops.mononerf_render.backward(*inputs, *grads, None, 1e3, -80.0, 1e-6, False)


def test_fused_renderer_can_be_switched_off():
    code = "from mononerf.rendering import fused; print(fused.available())"
    env = {**os.environ, "MONONERF_FUSED_RENDER": "0"}
    result = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "False"
