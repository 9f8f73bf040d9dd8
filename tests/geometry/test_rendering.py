"""Volume rendering of planes against independently computed
reference values, and warping and compositing against a slow reference."""

import pytest
import torch
import torch.nn.functional as F

from mononerf.geometry.intrinsics import invert_intrinsics
from mononerf.rendering.mpi import LAST_DELTA, MPI, blend_source, render_source, render_target

K = torch.tensor([[192.0, 0, 192], [0, 192, 128], [0, 0, 1]], dtype=torch.float64)


def _reference_mpi(height=256, width=384) -> MPI:
    depths = torch.tensor([1.0, 2.0, 4.0, 8.0], dtype=torch.float64)
    sigma = torch.tensor([0.1, 0.5, 2.0, 1.0], dtype=torch.float64)
    colour = torch.tensor([0.2, 0.4, 0.6, 0.8], dtype=torch.float64)
    rgb = colour[None, :, None, None, None].expand(1, 4, 3, height, width).contiguous()
    sig = sigma[None, :, None, None, None].expand(1, 4, 1, height, width).contiguous()
    return MPI(rgb=rgb, sigma=sig, disparity=(1.0 / depths)[None])


def test_reference_principal_point_and_corner():
    out = render_source(_reference_mpi(), K[None])
    assert torch.allclose(out["rgb"][0, :, 128, 192], torch.full((3,), 0.447565, dtype=torch.float64), atol=1e-5)
    assert torch.allclose(out["depth"][0, 0, 128, 192], torch.tensor(2.571004, dtype=torch.float64), atol=1e-5)
    w = out["weights"][0, :, 0, 128, 192]
    assert torch.allclose(w, torch.tensor([0.095163, 0.571967, 0.332761, 0.000112], dtype=torch.float64), atol=2e-6)
    assert torch.allclose(out["rgb"][0, 0, 0, 0], torch.tensor(0.406873, dtype=torch.float64), atol=1e-5)
    assert torch.allclose(out["depth"][0, 0, 0, 0], torch.tensor(2.213443, dtype=torch.float64), atol=1e-5)


def test_render_target_at_identity_equals_render_source():
    mpi = _reference_mpi(32, 48)
    Ks = K.clone()
    Ks[:2] /= 8
    T = torch.eye(4, dtype=torch.float64)[None]
    a, b = render_source(mpi, Ks[None]), render_target(mpi, Ks[None], Ks[None], T)
    for key in ("rgb", "depth", "opacity"):
        assert torch.allclose(a[key], b[key], atol=1e-9)
    assert b["mask"].min() == 1


def _reference_render_target(mpi: MPI, K_src, K_tgt, T_s2t, min_valid_planes: int = 1) -> dict:
    """Slow reference: per plane, per pixel explicit ray–plane intersection and projection.

    ``mask`` is -1 where a sample lies within 1e-9 pixels of the image border (either answer is right).
    """
    B, D = mpi.disparity.shape
    H, W = mpi.size
    ys, xs = torch.meshgrid(torch.arange(H, dtype=K_src.dtype), torch.arange(W, dtype=K_src.dtype), indexing="ij")
    rays_t = (invert_intrinsics(K_tgt[0]) @ torch.stack([xs, ys, torch.ones_like(xs)]).view(3, -1))  # (3,HW)
    T_t2s = torch.linalg.inv(T_s2t[0])
    rgb_out, sig_out, z_out = [], [], []
    valid, border = torch.zeros(H * W), torch.zeros(H * W, dtype=torch.bool)
    for i in range(D):
        depth = 1.0 / mpi.disparity[0, i]
        o = T_t2s[:3, 3:]  # target camera centre in source frame
        dirs = T_t2s[:3, :3] @ rays_t
        lam = (depth - o[2]) / dirs[2]
        X_s = o + lam * dirs
        p = K_src[0] @ X_s
        uv = p[:2] / p[2]
        grid = torch.stack([(2 * uv[0] + 1) / W - 1, (2 * uv[1] + 1) / H - 1], -1).view(1, H, W, 2)
        plane = torch.cat([mpi.rgb[:, i], mpi.sigma[:, i]], 1)
        s = F.grid_sample(plane, grid, padding_mode="border", align_corners=False)
        rgb_out.append(s[:, :3])
        sig_out.append(s[:, 3:] * (lam > 0).view(1, 1, H, W))
        z_out.append(lam.clamp_min(1e-6).view(1, 1, H, W))
        inside = (uv[0] > -1) & (uv[0] < W) & (uv[1] > -1) & (uv[1] < H)
        valid += (inside & (lam > 0)).double()
        edges = torch.stack([uv[0] + 1, uv[0] - W, uv[1] + 1, uv[1] - H])
        border |= (edges.abs() < 1e-9).any(0) & (lam > 0)
    ray_norm = rays_t.norm(dim=0).view(1, 1, 1, H, W)
    out = _reference_composite(rgb_out, sig_out, z_out, ray_norm)
    out["mask"] = torch.where(border, -1.0, (valid >= min_valid_planes).double()).view(1, 1, H, W)
    return out


def _reference_composite(rgb: list, sigma: list, z: list, ray_norm: torch.Tensor) -> dict:
    """Front-to-back alpha compositing of per-plane samples (near → far), one plane at a time:
    α_i = 1 − exp(−σ_i δ_i) with δ_i the ray length to the next sample (``LAST_DELTA`` after the
    last), w_i = T_i α_i, T_{i+1} = T_i (1 − α_i); depth = Σ w_i z_i / Σ w_i (0 on rays that meet
    no plane, Σ w_i = 0)."""
    T = torch.ones_like(sigma[0])
    image, weighted_z, opacity = torch.zeros_like(rgb[0]), torch.zeros_like(z[0]), torch.zeros_like(z[0])
    for i in range(len(rgb)):
        delta = (z[i + 1] - z[i]).abs() * ray_norm[:, 0] if i + 1 < len(rgb) else LAST_DELTA
        alpha = 1.0 - torch.exp(-sigma[i] * delta)
        w = T * alpha
        image, weighted_z, opacity = image + w * rgb[i], weighted_z + w * z[i], opacity + w
        T = T * (1.0 - alpha)
    return {"rgb": image, "depth": weighted_z / opacity.clamp_min(1e-6), "opacity": opacity}


def _rotation_generator(a: torch.Tensor) -> torch.Tensor:
    """Skew-symmetric matrix [a]× of a 3-vector."""
    zero = torch.zeros((), dtype=a.dtype)
    return torch.stack([
        torch.stack([zero, -a[2], a[1]]), torch.stack([a[2], zero, -a[0]]), torch.stack([-a[1], a[0], zero])
    ])


def _rotation(axis_angle: list[float]) -> torch.Tensor:
    return torch.linalg.matrix_exp(_rotation_generator(torch.tensor(axis_angle, dtype=torch.float64)))


@pytest.mark.parametrize(
    "axis_angle, translation, overlap",
    [
        ([0.0, 0.05, 0.0], [0.1, -0.03, 0.15], True),  # a video step: every plane in front of the target camera
        ([0.1, -0.2, 0.05], [-0.4, 0.2, -0.3], True),  # forwards, large rotation
        ([0.02, 0.1, 0.0], [0.1, 0.05, -0.75], True),  # the target camera has passed the three nearest planes
        ([0.0, 1.3, 0.0], [0.5, 0.0, 0.2], False),  # 75° turn: no overlap, some target rays never meet a plane
    ],
)
@pytest.mark.parametrize("min_valid_planes", [1, 3])
@pytest.mark.parametrize("see_through", [False, True])
def test_render_target_matches_reference(axis_angle, translation, overlap, min_valid_planes, see_through):
    """``see_through``: faint planes, the last one too, so that the opacity is well below 1 and the
    depth's division by it counts."""
    torch.manual_seed(0)
    H, W, D = 24, 32, 6
    sigma = torch.rand(1, D, 1, H, W, dtype=torch.float64) * 3
    if see_through:
        sigma = sigma * 0.02
        sigma[:, -1] = 1e-4
    mpi = MPI(
        rgb=torch.rand(1, D, 3, H, W, dtype=torch.float64),
        sigma=sigma,
        disparity=torch.linspace(2.0, 0.1, D, dtype=torch.float64)[None],
    )
    Kp = torch.tensor([[30.0, 0, 16], [0, 30, 12], [0, 0, 1]], dtype=torch.float64)[None]
    T = torch.eye(4, dtype=torch.float64)
    T[:3, :3] = _rotation(axis_angle)
    T[:3, 3] = torch.tensor(translation, dtype=torch.float64)
    ours = render_target(mpi, Kp, Kp, T[None], min_valid_planes)
    ref = _reference_render_target(mpi, Kp, Kp, T[None], min_valid_planes)
    for key in ("rgb", "depth", "opacity"):
        assert torch.allclose(ours[key], ref[key], atol=1e-8), key
    if see_through and overlap:
        assert ref["opacity"].mean() < 0.8
    decided = ref["mask"] >= 0
    assert decided.float().mean() > 0.9
    assert torch.equal(ours["mask"][decided], ref["mask"][decided])
    assert (ref["mask"][decided].mean() > 0) == overlap


def test_render_target_gradients_match_reference():
    torch.manual_seed(1)
    H, W, D = 12, 16, 4
    Kp = torch.tensor([[15.0, 0, 8], [0, 15, 6], [0, 0, 1]], dtype=torch.float64)[None]
    T = torch.eye(4, dtype=torch.float64)
    T[:3, :3] = _rotation([0.05, -0.1, 0.02])
    T[:3, 3] = torch.tensor([0.1, 0.05, -0.1], dtype=torch.float64)
    rgb = torch.rand(1, D, 3, H, W, dtype=torch.float64, requires_grad=True)
    sigma = (torch.rand(1, D, 1, H, W, dtype=torch.float64) * 3).requires_grad_()
    twist = torch.zeros(6, dtype=torch.float64, requires_grad=True)  # pose perturbation exp(ξ^) T
    disparity = torch.linspace(2.0, 0.1, D, dtype=torch.float64)[None]
    grads = []
    for render in (render_target, _reference_render_target):
        hat = torch.zeros(4, 4, dtype=torch.float64)
        hat[:3, :3] = _rotation_generator(twist[:3])
        hat[:3, 3] = twist[3:]
        pose = (torch.linalg.matrix_exp(hat) @ T)[None]
        out = render(MPI(rgb=rgb, sigma=sigma, disparity=disparity), Kp, Kp, pose)
        loss = (out["rgb"] * torch.linspace(0, 1, W, dtype=torch.float64)).sum() + out["depth"].sum()
        grads.append(torch.autograd.grad(loss, (rgb, sigma, twist)))
    for ours, ref in zip(*grads):
        assert ref.abs().max() > 1e-3
        assert torch.allclose(ours, ref, atol=1e-7)


def test_planes_behind_target_camera_contribute_nothing():
    H, W, D = 8, 8, 2
    mpi = MPI(
        rgb=torch.ones(1, D, 3, H, W, dtype=torch.float64),
        sigma=torch.full((1, D, 1, H, W), 5.0, dtype=torch.float64),
        disparity=torch.tensor([[2.0, 1.0]], dtype=torch.float64),
    )
    Kp = torch.tensor([[8.0, 0, 4], [0, 8, 4], [0, 0, 1]], dtype=torch.float64)[None]
    T = torch.eye(4, dtype=torch.float64)[None].clone()
    T[0, 2, 3] = -5.0  # target camera 5 units in front of the source: both planes lie behind it
    out = render_target(mpi, Kp, Kp, T)
    assert out["opacity"].abs().max() == 0
    assert out["mask"].max() == 0


def test_mpi_from_ground_truth_depth_renders_the_target_with_the_data_pose(synthetic_root):
    """Pins the renderer to the data layer's convention: an MPI holding the source frame on the plane
    nearest its GT depth, rendered with T_s2t = inv(c2w_t) @ c2w_s, matches the real target frame
    better than with the inverse pose or no motion."""
    from datamodules.datamodule import VideoDataModule
    from mononerf.geometry.planes import plane_disparities

    dm = VideoDataModule(kind="re10k", root=str(synthetic_root), image_size=(64, 64), num_workers=0)
    dm.setup("fit")
    errors = []
    for index in range(0, len(dm.datasets["train"]), 4):
        sample = dm.datasets["train"][index]
        images, K, c2w, depth = sample["images"], sample["K"], sample["c2w"], sample["depth"]
        disparity = plane_disparities(1, 32, 0.2, 20.0, False, "cpu")
        nearest = ((1.0 / depth[1].clamp_min(0.2))[None] - disparity[0, :, None, None, None]).abs().argmin(0)
        sigma = torch.zeros(1, 32, 1, 64, 64).scatter_(1, nearest[None, None], 1e3)
        mpi = MPI(rgb=images[1][None, None].expand(1, 32, 3, 64, 64), sigma=sigma, disparity=disparity)
        T_s2t = torch.linalg.inv(c2w[2]) @ c2w[1]
        per_pose = []
        for T in (T_s2t, torch.linalg.inv(T_s2t), torch.eye(4)):
            out = render_target(mpi, K[1][None], K[2][None], T[None])
            per_pose.append(((out["rgb"][0] - images[2]).abs() * out["mask"][0]).sum() / (3 * out["mask"][0].sum()))
        errors.append(torch.stack(per_pose))
    data_pose, inverse, identity = torch.stack(errors).mean(0)
    assert data_pose < 0.6 * inverse and data_pose < 0.6 * identity, (data_pose, inverse, identity)


def test_opaque_planes_render_their_colour_in_float32():
    """Behind opaque content the log-transmittance is far below float32's exp range (floored at e^-80)."""
    H, W, D = 8, 8, 4
    rgb = torch.linspace(0.2, 0.8, D).view(1, D, 1, 1, 1).expand(1, D, 3, H, W).contiguous()
    sigma = torch.full((1, D, 1, H, W), 1e4)
    mpi = MPI(rgb=rgb, sigma=sigma, disparity=torch.tensor([[2.0, 1.0, 0.5, 0.25]]))
    Kp = torch.tensor([[8.0, 0, 4], [0, 8, 4], [0, 0, 1]])[None]
    T = torch.eye(4)[None].clone()
    T[0, :3, 3] = torch.tensor([0.01, 0.0, 0.02])
    for out in (render_source(mpi, Kp), render_target(mpi, Kp, Kp, T)):
        assert torch.isfinite(out["rgb"]).all() and torch.isfinite(out["depth"]).all()
        assert torch.allclose(out["rgb"], torch.full_like(out["rgb"], 0.2), atol=1e-6)
        assert torch.allclose(out["opacity"], torch.ones_like(out["opacity"]))
    assert torch.allclose(render_source(mpi, Kp)["depth"], torch.full((1, 1, H, W), 0.5))


def test_source_blending_shows_the_image_where_the_source_sees_the_plane():
    """``A_i·I + (1 − A_i)·c_i`` with ``A_i = exp(−Σ_{j<i} σ_j δ_j)``, δ the depth gaps (1 and 2)."""
    H, W = 4, 5
    sigma = torch.tensor([0.7, 0.3, 2.0], dtype=torch.float64)
    mpi = MPI(
        rgb=torch.tensor([0.1, 0.5, 0.9], dtype=torch.float64).view(1, 3, 1, 1, 1).expand(1, 3, 3, H, W),
        sigma=sigma.view(1, 3, 1, 1, 1).expand(1, 3, 1, H, W),
        disparity=torch.tensor([[1.0, 0.5, 0.25]], dtype=torch.float64),  # depths 1, 2, 4
    )
    image = torch.rand(1, 3, H, W, dtype=torch.float64)
    blended = blend_source(mpi, image).rgb
    A = torch.tensor([1.0, torch.exp(torch.tensor(-0.7 * 1)), torch.exp(torch.tensor(-0.7 * 1 - 0.3 * 2))], dtype=torch.float64)
    for i in range(3):
        torch.testing.assert_close(blended[:, i], A[i] * image + (1 - A[i]) * mpi.rgb[:, i])
    torch.testing.assert_close(blended[:, 0], image)  # nothing in front of the nearest plane
