"""Rendering a multiplane image (MPI) into a target view.

An MPI is a stack of ``D`` fronto-parallel planes in the source camera, near → far, each with
RGB (sigmoid) and density σ ≥ 0 per pixel. A target view is rendered NeRF-style: every plane is
warped to the target with its plane-induced homography (one batched ``grid_sample`` for all
planes), each target ray meets the planes at analytically known distances, and the samples are
composited with ``w_i = exp(−Σ_{j<i} σ_j δ_j) (1 − exp(−σ_i δ_i))``, computed in log space.
Rendering always runs in float32 (or float64), also under autocast.
"""

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from mononerf.geometry.homography import plane_depth_along_target_rays, plane_homography_t2s
from mononerf.geometry.intrinsics import invert_intrinsics, pixel_grid, pixels_to_grid_sample
from mononerf.precision import full_precision

LAST_DELTA = 1e3  # distance assigned to the farthest plane, so its sample is opaque
EPS = 1e-6


@dataclass
class MPI:
    """A multiplane image in the source camera.

    rgb: (B, D, 3, H, W) in [0, 1]; sigma: (B, D, 1, H, W) ≥ 0; disparity: (B, D) descending.
    """

    rgb: torch.Tensor
    sigma: torch.Tensor
    disparity: torch.Tensor

    @property
    def size(self) -> tuple[int, int]:
        return self.rgb.shape[-2], self.rgb.shape[-1]


def transmittance(optical: torch.Tensor) -> torch.Tensor:
    """``T_i = exp(−Σ_{j<i} o_j)`` for i = 0 … D along dim 1 of (B, D, …) optical depths: (B, D+1, …).

    The sums run plane by plane: ``torch.cumsum`` along a dimension that is not the innermost one
    is an unvectorised strided loop on CPU, an order of magnitude slower.
    """
    running = torch.zeros_like(optical[:, 0])
    sums = [running]
    for plane in optical.unbind(1):
        running = running - plane
        sums.append(running)
    return torch.exp(torch.stack(sums, 1))


@full_precision
def composite(rgb: torch.Tensor, sigma: torch.Tensor, z: torch.Tensor, ray_norm: torch.Tensor) -> dict:
    """Volume-render samples ordered near → far along each ray.

    Args:
        rgb: (B, D, 3, H, W); sigma: (B, D, 1, H, W); z: (B, D, 1, H, W) camera z of each sample.
        ray_norm: (B, 1, 1, H, W) or broadcastable, converts z differences into ray distances.
    Returns:
        dict with ``rgb`` (B,3,H,W), ``depth`` (B,1,H,W) (weight-normalised z), ``opacity``
        (B,1,H,W) (Σ w), ``weights`` (B,D,1,H,W).
    """
    delta = (z[:, 1:] - z[:, :-1]).abs() * ray_norm
    delta = torch.cat([delta, torch.full_like(delta[:, :1], LAST_DELTA)], dim=1)
    T = transmittance(sigma * delta)
    weights = T[:, :-1] - T[:, 1:]  # T_i (1 − exp(−σ_i δ_i))
    opacity = 1.0 - T[:, -1]  # Σ w_i
    out_rgb = (weights * rgb).sum(1)
    depth = (weights * z).sum(1) / opacity.clamp_min(EPS)
    return {"rgb": out_rgb, "depth": depth, "opacity": opacity, "weights": weights}


def source_transmittance(mpi: MPI) -> torch.Tensor:
    """Transmittance ``A_i = exp(−Σ_{j<i} σ_j δ_j)`` in front of each plane along the source optical axis.

    δ is the depth gap between planes (the ray-length factor ‖K⁻¹x‖ ≤ 1.2 at the corners of a 70°
    view is ignored: the result only weights a colour blend). Returns (B, D, 1, H, W).
    """
    depth = 1.0 / mpi.disparity
    delta = torch.cat([depth[:, 1:] - depth[:, :-1], torch.full_like(depth[:, :1], LAST_DELTA)], dim=1)
    return transmittance(mpi.sigma * delta[:, :, None, None, None])[:, :-1]


@full_precision
def blend_source(mpi: MPI, image: torch.Tensor) -> MPI:
    """Plane colours ``A_i·I + (1 − A_i)·c_i`` for the source image (B,3,H,W) at the MPI resolution."""
    A = source_transmittance(mpi)
    return MPI(rgb=A * image[:, None] + (1.0 - A) * mpi.rgb, sigma=mpi.sigma, disparity=mpi.disparity)


@full_precision
def render_source(mpi: MPI, K: torch.Tensor) -> dict:
    """Render the MPI from its own (source) camera: no warping, planes at z = 1/d."""
    height, width = mpi.size
    z = (1.0 / mpi.disparity)[:, :, None, None, None].expand(-1, -1, 1, height, width)
    rays = invert_intrinsics(K) @ pixel_grid(height, width, device=K.device, dtype=K.dtype)
    ray_norm = rays.square().sum(1).sqrt().view(-1, 1, 1, height, width)  # Tensor.norm(dim=1) is slow on CPU
    out = composite(mpi.rgb, mpi.sigma, z, ray_norm)
    out["mask"] = torch.ones_like(out["opacity"])
    return out


@full_precision
def render_target(
    mpi: MPI, K_src: torch.Tensor, K_tgt: torch.Tensor, T_s2t: torch.Tensor, min_valid_planes: int = 1
) -> dict:
    """Render the MPI into a target camera.

    Args:
        mpi: source-camera MPI, planes (B, D, ·, H, W).
        K_src, K_tgt: (B, 3, 3) pixel intrinsics at the MPI resolution.
        T_s2t: (B, 4, 4) source→target pose.
        min_valid_planes: a target pixel is valid when at least this many planes project inside the
            source image.
    Returns:
        ``composite`` outputs plus ``mask`` (B,1,H,W) float validity.
    """
    B, D = mpi.disparity.shape
    height, width = mpi.size
    H_t2s = plane_homography_t2s(K_src, K_tgt, T_s2t, mpi.disparity)  # (B,D,3,3)
    pix = pixel_grid(height, width, device=K_tgt.device, dtype=K_tgt.dtype)  # (3,HW)
    src = H_t2s @ pix  # (B,D,3,HW)
    w = src[:, :, 2]
    w = w.masked_fill(w.abs() < EPS, EPS)
    x, y = src[:, :, 0] / w, src[:, :, 1] / w  # (B,D,HW) source pixel coordinates
    inside = (x > -1) & (x < width) & (y > -1) & (y < height)
    xy = torch.stack([x, y]).movedim(0, -1)  # planar (x plane, y plane) memory: vectorised arithmetic
    grid = pixels_to_grid_sample(xy, height, width).view(B * D, height, width, 2)

    planes = torch.cat([mpi.rgb, mpi.sigma], dim=2).view(B * D, 4, height, width)
    warped = F.grid_sample(planes, grid, mode="bilinear", padding_mode="border", align_corners=False)
    warped = warped.view(B, D, 4, height, width)

    z, ray_norm = plane_depth_along_target_rays(K_tgt, T_s2t, mpi.disparity, height, width)
    in_front = (z > 0).unsqueeze(2)
    sigma = warped[:, :, 3:] * in_front  # planes behind the target camera contribute nothing
    out = composite(warped[:, :, :3], sigma, z.clamp_min(EPS).unsqueeze(2), ray_norm.unsqueeze(1))
    valid_planes = (inside & in_front.view(B, D, -1)).sum(1).view(B, 1, height, width)
    out["mask"] = (valid_planes >= min_valid_planes).to(out["rgb"].dtype)
    return out
