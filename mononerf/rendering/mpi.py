"""Rendering a multiplane image (MPI) into a target view.

An MPI is a stack of ``D`` fronto-parallel planes in the source camera, near → far, each with
RGB (sigmoid) and density σ ≥ 0 per pixel. A target view is rendered NeRF-style: every plane is
warped to the target with its plane-induced homography (one batched ``grid_sample`` for all
planes), each target ray meets the planes at analytically known distances, and the samples are
composited with ``w_i = exp(−Σ_{j<i} σ_j δ_j) (1 − exp(−σ_i δ_i))``, computed in log space.
Rendering always runs in float32 (or float64), also under autocast.

When every plane lies in front of the target camera for every pixel (any pose a video clip
produces), the target depth of plane ``i`` at pixel ``p`` is ``z = a_i / c_p`` (a per-plane times a
per-pixel factor), so ``σδ = σ_warped · |a_{i+1} − a_i| · ‖K⁻¹x_p‖ / c_p`` and the per-pixel factor
is applied once to the running sums instead of forming ``z`` and ``δ`` for every plane and pixel
(``composite_separable``); otherwise ``composite`` takes the general per-sample form. On the CPU
the separable case runs warp and compositing as one fused kernel with its own backward pass
(``warp_composite_fused``, rendering/fused.py), which keeps only what its backward reads. The
validity mask is solved per pixel as an interval of plane disparities (``count_valid_planes``;
the fused kernel counts the planes it samples inside the source image instead).
Without autograd (viewing, evaluation) the compositing runs in place, and on the PyTorch path an
``MPI`` keeps its RGBA planes for the next view (the fused kernel reads ``rgb`` and ``sigma``, or
the pixel-major copy that ``MPI.for_viewing`` makes for an MPI rendered into many views).
Every path is checked against a per-plane reference in tests/geometry/test_rendering.py, and the
fused kernel against the PyTorch path in tests/geometry/test_fused_render.py.
"""

from dataclasses import dataclass, field
from functools import cached_property

import torch
import torch.nn.functional as F

from mononerf.geometry.homography import plane_homography_parts, target_ray_plane_factors
from mononerf.geometry.intrinsics import grid_sample_normalisation, invert_intrinsics, pixel_grid
from mononerf.precision import full_precision
from mononerf.rendering import fused as fused_cpu

LAST_DELTA = 1e3  # distance assigned to the farthest plane, so its sample is opaque
EPS = 1e-6
LOG_T_MIN = -80.0  # transmittances below e^-80 ≈ 1.8e-35 are computed as e^-80 (see ``transmittance``)


@dataclass
class MPI:
    """A multiplane image in the source camera.

    rgb: (B, D, 3, H, W) in [0, 1]; sigma: (B, D, 1, H, W) ≥ 0; disparity: (B, D) descending.
    pixel_major: None, or (B, D, H, W, 4) RGBσ per pixel with ``rgb`` and ``sigma`` views of it
    (``to_pixel_major``).
    """

    rgb: torch.Tensor
    sigma: torch.Tensor
    disparity: torch.Tensor
    pixel_major: torch.Tensor | None = field(default=None, repr=False)

    @classmethod
    def from_pixel_major(cls, planes: torch.Tensor, disparity: torch.Tensor) -> "MPI":
        """The MPI of pixel-major planes (B, D, H, W, 4) of RGBσ, its ``rgb`` and ``sigma`` views of them."""
        return cls(
            rgb=planes[..., :3].permute(0, 1, 4, 2, 3),
            sigma=planes[..., 3:].permute(0, 1, 4, 2, 3),
            disparity=disparity,
            pixel_major=planes,
        )

    def to_pixel_major(self) -> "MPI":
        """This MPI with its planes copied into one pixel-major tensor, the layout the fused CPU
        kernel renders fastest without autograd (``fused_cpu.pixel_major_is_vectorised``); the copy
        costs about a third of one view's render."""
        if self.pixel_major is not None:
            return self
        B, D, _, height, width = self.rgb.shape
        planes = torch.empty(B, D, height, width, 4, device=self.rgb.device, dtype=self.rgb.dtype)
        planes[..., :3] = self.rgb.permute(0, 1, 3, 4, 2)
        planes[..., 3] = self.sigma[:, :, 0]
        return MPI.from_pixel_major(planes, self.disparity)

    def for_viewing(self) -> "MPI":
        """The MPI to keep for rendering many views without autograd: pixel-major where the fused
        kernel renders that layout faster, else this MPI."""
        use = not torch.is_grad_enabled() and fused_cpu.usable(self.rgb) and fused_cpu.pixel_major_is_vectorised()
        return self.to_pixel_major() if use else self

    @property
    def size(self) -> tuple[int, int]:
        return self.rgb.shape[-2], self.rgb.shape[-1]

    def repeat_interleave(self, repeats: int) -> "MPI":
        """Each item ``repeats`` times in a row (batch B → B·repeats), e.g. once per target view."""
        if self.pixel_major is not None:
            return MPI.from_pixel_major(self.pixel_major.repeat_interleave(repeats, 0), self.disparity.repeat_interleave(repeats, 0))
        return MPI(
            rgb=self.rgb.repeat_interleave(repeats, 0),
            sigma=self.sigma.repeat_interleave(repeats, 0),
            disparity=self.disparity.repeat_interleave(repeats, 0),
        )

    @cached_property
    def rgba(self) -> torch.Tensor:
        """(B, D, 4, H, W) RGB and σ in one tensor, the layout the warp samples (kept for re-renders)."""
        return torch.cat([self.rgb, self.sigma], dim=2)


def transmittance(sigma: torch.Tensor, deltas, scale: torch.Tensor | float = 1.0) -> torch.Tensor:
    """``T_i = exp(−scale · Σ_{j<i} σ_j δ_j)`` for i = 0 … D: (B, D+1, …).

    Args:
        sigma: (B, D, …) densities; deltas: D tensors or numbers (one per plane, broadcastable to
            ``sigma[:, i]``);
        scale: broadcastable to ``sigma[:, i]``, a per-ray factor of every δ (``composite_separable``).

    The sums run plane by plane (``torch.cumsum`` along a dimension that is not the innermost one is
    an unvectorised strided loop on CPU, an order of magnitude slower). Transmittances below
    e^LOG_T_MIN ≈ 1.8e-35 are computed as that: behind opaque content the log-transmittance
    reaches −10³ and below, and on CPU ``exp`` of an argument under −87 (where float32
    underflows) takes a slow path whose denormal results slow every later product, 10–100× per
    element. No output changes beyond rounding.
    """
    deltas = [torch.as_tensor(d, dtype=sigma.dtype, device=sigma.device) for d in deltas]
    if not _records_graph(sigma, *deltas, scale):  # in place: no (B, D+1, …) stack and temporaries
        log_t = sigma.new_empty(sigma.shape[0], sigma.shape[1] + 1, *sigma.shape[2:])
        log_t[:, 0] = 0.0
        for i, (plane, delta) in enumerate(zip(sigma.unbind(1), deltas)):
            torch.addcmul(log_t[:, i], plane, delta, value=-1.0, out=log_t[:, i + 1])
        return log_t.mul_(scale).clamp_min_(LOG_T_MIN).exp_()
    running = torch.zeros_like(sigma[:, 0])
    sums = [running]
    for plane, delta in zip(sigma.unbind(1), deltas):
        running = torch.addcmul(running, plane, delta, value=-1.0)
        sums.append(running)
    return torch.exp((torch.stack(sums, 1) * scale).clamp_min(LOG_T_MIN))


def _records_graph(*values) -> bool:
    """Whether autograd records operations on these tensors (numbers ignored)."""
    return torch.is_grad_enabled() and any(torch.is_tensor(v) and v.requires_grad for v in values)


def _weights(T: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Sample weights ``T_i − T_{i+1} = T_i (1 − exp(−σ_i δ_i))`` (B, D, …) and opacity ``Σ w = 1 − T_D``."""
    return T[:, :-1] - T[:, 1:], 1.0 - T[:, -1]


def sum_over_planes(weights: torch.Tensor, values: torch.Tensor) -> torch.Tensor:
    """``(weights * values).sum(1)`` for (B, D, 1, …) weights and (B, D, C, …) values: (B, C, …).

    Without autograd the planes are accumulated one by one (no (B, D, C, …) temporary: twice as fast
    on CPU); with it, the product form keeps the backward pass to two whole-tensor products.
    """
    if _records_graph(weights, values):
        return (weights * values).sum(1)
    out = torch.zeros_like(values[:, 0])
    for w, v in zip(weights.unbind(1), values.unbind(1)):
        out.addcmul_(w, v)
    return out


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
    deltas = [*((z[:, 1:] - z[:, :-1]).abs() * ray_norm).unbind(1), LAST_DELTA]
    weights, opacity = _weights(transmittance(sigma, deltas))
    out_rgb = sum_over_planes(weights, rgb)
    depth = sum_over_planes(weights, z) / opacity.clamp_min(EPS)
    return {"rgb": out_rgb, "depth": depth, "opacity": opacity, "weights": weights}


@full_precision
def composite_separable(
    rgb: torch.Tensor, sigma: torch.Tensor, numer: torch.Tensor, denom: torch.Tensor, ray_norm: torch.Tensor
) -> dict:
    """``composite`` for samples at camera z ``numer_i / denom_p``, all of them in front of the camera.

    Args:
        rgb: (B, D, 3, H, W); sigma: (B, D, 1, H, W); numer: (B, D) positive, increasing or
        decreasing; denom, ray_norm: (B, H·W) positive (``target_ray_plane_factors``).
    Returns:
        the outputs of ``composite`` for ``z = numer / denom``, equal to it up to rounding.
    """
    B, D, _, height, width = rgb.shape
    scale = (ray_norm / denom).view(B, 1, height, width)  # δ_i = |Δnumer_i| · scale
    gaps = (numer[:, 1:] - numer[:, :-1]).abs().view(B, D - 1, 1, 1, 1)
    deltas = [*gaps.unbind(1), LAST_DELTA / scale]  # the farthest plane's δ is LAST_DELTA, unscaled
    weights, opacity = _weights(transmittance(sigma, deltas, scale[:, None]))
    out_rgb = sum_over_planes(weights, rgb)
    weighted_numer = torch.einsum("bd,bdp->bp", numer, weights.view(B, D, -1)).view(B, 1, height, width)
    depth = weighted_numer / denom.view(B, 1, height, width) / opacity.clamp_min(EPS)
    return {"rgb": out_rgb, "depth": depth, "opacity": opacity, "weights": weights}


def warp_composite_fused(
    mpi: MPI, u: torch.Tensor, v: torch.Tensor, numer: torch.Tensor, denom: torch.Tensor, ray_norm: torch.Tensor
) -> dict:
    """Warp (grid ``u + d·v``) and ``composite_separable`` in one pass of the fused CPU kernel.

    Args:
        mpi: planes (B, D, ·, H, W); u, v: (B, HW, 2); numer: (B, D); denom, ray_norm: (B, HW).
        Pixel-major planes (``MPI.to_pixel_major``) are read as they are when nothing needs a gradient.
    Returns:
        ``rgb`` (B,3,H,W), ``depth`` and ``opacity`` (B,1,H,W), equal to the PyTorch path up to
        rounding, and ``valid_planes`` (B,1,H,W): how many planes are sampled inside the source image
        (``count_valid_planes``; here every plane is in front of the target camera).
    """
    B, _, _, height, width = mpi.rgb.shape
    gaps = F.pad((numer[:, 1:] - numer[:, :-1]).abs(), (0, 1))  # the last entry is unused
    rays = [t.contiguous() for t in (u, v, mpi.disparity, gaps, ray_norm / denom, numer, denom)]
    constants = (LAST_DELTA, LOG_T_MIN, EPS)
    inputs = (mpi.rgb, mpi.sigma, u, v, ray_norm)
    if mpi.pixel_major is not None and not (torch.is_grad_enabled() and any(t.requires_grad for t in inputs)):
        outputs = torch.ops.mononerf_render.forward_pixel_major(mpi.pixel_major.contiguous(), *rays, *constants)
    else:
        outputs = fused_cpu.warp_composite(mpi.rgb, mpi.sigma, *rays, constants)
    image, depth, opacity, valid_planes = (t.view(B, -1, height, width) for t in outputs)
    return {"rgb": image, "depth": depth, "opacity": opacity, "valid_planes": valid_planes}


def source_transmittance(mpi: MPI) -> torch.Tensor:
    """Transmittance ``A_i = exp(−Σ_{j<i} σ_j δ_j)`` in front of each plane along the source optical axis.

    δ is the depth gap between planes: the ray-length factor ‖K⁻¹x‖ of off-axis source pixels (up
    to 1.41 at the corners of a square 70° view) is left out, as the result only weights a colour
    blend. Returns (B, D, 1, H, W).
    """
    depth = 1.0 / mpi.disparity
    deltas = [*(depth[:, 1:] - depth[:, :-1]).view(*depth.shape[:1], -1, 1, 1, 1).unbind(1), LAST_DELTA]
    return transmittance(mpi.sigma, deltas)[:, :-1]


@full_precision
def blend_source(mpi: MPI, image: torch.Tensor) -> MPI:
    """Plane colours ``A_i·I + (1 − A_i)·c_i`` for the source image (B,3,H,W) at the MPI resolution."""
    A = source_transmittance(mpi)
    return MPI(rgb=A * image[:, None] + (1.0 - A) * mpi.rgb, sigma=mpi.sigma, disparity=mpi.disparity)


@full_precision
def render_source(mpi: MPI, K: torch.Tensor) -> dict:
    """Render the MPI from its own (source) camera, pixel K (B,3,3): no warping, planes at z = 1/d.

    Returns ``rgb`` (B,3,H,W), ``depth`` D̂_s, ``opacity`` and ``mask`` (ones) (B,1,H,W), and the
    compositing ``weights`` (B,D,1,H,W), near → far.
    """
    height, width = mpi.size
    rays = invert_intrinsics(K) @ pixel_grid(height, width, device=K.device, dtype=K.dtype)
    ray_norm = rays.square().sum(1).sqrt()  # (B, HW); Tensor.norm(dim=1) is slow on CPU
    out = composite_separable(mpi.rgb, mpi.sigma, 1.0 / mpi.disparity, torch.ones_like(ray_norm), ray_norm)
    out["mask"] = torch.ones_like(out["opacity"])
    return out


def source_grid_parts(
    K_src: torch.Tensor, K_tgt: torch.Tensor, T_s2t: torch.Tensor, denom: torch.Tensor, height: int, width: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """``u, v`` (B, HW, 2): target pixel p samples plane i at the ``grid_sample`` coordinates
    (``align_corners=False``) ``u_p + d_i v_p`` of the source image.

    Plane i's homography is ``P + d_i Q`` (``plane_homography_parts``) and its homogeneous scale is
    ``denom`` (B, HW, from ``target_ray_plane_factors``) for every plane, hence the split."""
    P, Q = plane_homography_parts(K_src, K_tgt, T_s2t)
    to_grid = grid_sample_normalisation(height, width, K_src)[:2]
    rays = pixel_grid(height, width, device=K_tgt.device, dtype=K_tgt.dtype) / denom[:, None]  # (B, 3, HW)
    u, v = ((to_grid @ M @ rays).transpose(1, 2) for M in (P, Q))
    return u, v


@full_precision
def render_target(
    mpi: MPI, K_src: torch.Tensor, K_tgt: torch.Tensor, T_s2t: torch.Tensor, min_valid_planes: int = 1, fused: bool = True
) -> dict:
    """Render the MPI into a target camera.

    Args:
        mpi: source-camera MPI, planes (B, D, ·, H, W).
        K_src, K_tgt: (B, 3, 3) pixel intrinsics at the MPI resolution.
        T_s2t: (B, 4, 4) source→target pose.
        min_valid_planes: a target pixel is valid when at least this many planes project inside the
            source image.
        fused: use the fused CPU kernel where it applies (``fused.usable``, every plane in front of the
            target camera); False forces the PyTorch path.
    Returns:
        ``rgb`` (B,3,H,W), ``depth``, ``opacity`` and ``mask`` (B,1,H,W) float validity; the PyTorch
        path also returns the sample ``weights`` (B,D,1,H,W).
    """
    B, D = mpi.disparity.shape
    height, width = mpi.size
    numer, denom, ray_norm = target_ray_plane_factors(K_tgt, T_s2t, mpi.disparity, height, width)
    u, v = source_grid_parts(K_src, K_tgt, T_s2t, denom, height, width)

    separable = bool((numer.amin(1) > EPS * denom.amax(1)).all() and (denom > 0).all())  # every z ≥ EPS
    if separable and fused and not mpi.disparity.requires_grad and fused_cpu.usable(mpi.rgb):
        out = warp_composite_fused(mpi, u, v, numer, denom, ray_norm)
        valid_planes = out.pop("valid_planes")  # counted by the kernel
    else:
        valid_planes = count_valid_planes(u, v, mpi.disparity, numer, denom, (height, width)).view(B, 1, height, width)
        grid = torch.addcmul(u[:, None], mpi.disparity[:, :, None, None], v[:, None])  # (B, D, HW, 2)
        warped = F.grid_sample(
            mpi.rgba.reshape(B * D, 4, height, width),  # a view where the planes are contiguous
            grid.view(B * D, height, width, 2),
            mode="bilinear",
            padding_mode="border",
            align_corners=False,
        ).view(B, D, 4, height, width)
        if separable:
            out = composite_separable(warped[:, :, :3], warped[:, :, 3:], numer, denom, ray_norm)
        else:
            z = (numer[:, :, None] / denom[:, None, :]).view(B, D, 1, height, width)
            sigma = warped[:, :, 3:] * (z > 0)  # planes behind the target camera contribute nothing
            out = composite(warped[:, :, :3], sigma, z.clamp_min(EPS), ray_norm.view(B, 1, 1, height, width))
    out["mask"] = (valid_planes >= min_valid_planes).to(out["rgb"].dtype)
    return out


def count_valid_planes(
    u: torch.Tensor, v: torch.Tensor, disparity: torch.Tensor, numer: torch.Tensor, denom: torch.Tensor, size: tuple[int, int]
) -> torch.Tensor:
    """Per target pixel, how many planes project inside the source image and lie in front of the target camera.

    Both conditions are intervals of the (positive) plane disparity d, solved per pixel instead of
    tested per plane and pixel:
    - inside: pixel x ∈ (−1, W) ⇔ grid x ∈ (−1 − 1/W, 1 + 1/W), and grid = u + d v is affine in d;
    - in front: z = numer / denom = (1/d − t_z) / denom > 0 ⇔ sign(denom) (1 − d t_z) > 0, with t_z
      the z of the target→source translation.

    Args:
        u, v: (B, HW, 2) grid coordinates ``u + d v``; disparity, numer: (B, D); denom: (B, HW)
        (``target_ray_plane_factors``); size: (height, width) of the source image.
    Returns:
        (B, HW) counts.
    """
    height, width = size
    u, v = u.detach(), v.detach()
    bound = torch.tensor([1.0 + 1.0 / width, 1.0 + 1.0 / height], device=u.device, dtype=u.dtype)
    e1, e2 = (-bound - u) / v, (bound - u) / v  # d v ∈ (−b − u, b − u)
    inf = torch.full_like(u, torch.inf)
    always = u.abs() < bound  # where v = 0 the sample does not move with d: inside for all planes or none
    lo = torch.where(v == 0, torch.where(always, -inf, inf), torch.minimum(e1, e2)).amax(-1)
    hi = torch.where(v == 0, torch.where(always, inf, -inf), torch.maximum(e1, e2)).amin(-1)

    t_z = (1.0 / disparity[:, :1] - numer[:, :1]).detach()  # (B, 1), from numer = 1/d − t_z
    limit = 1.0 / t_z  # d t_z < 1 ⇔ d < limit for t_z > 0; holds for every d > 0 when t_z ≤ 0
    ahead = denom > 0
    hi = torch.where(ahead & (t_z > 0), torch.minimum(hi, limit), hi)
    lo = torch.where(~ahead & (t_z > 0), torch.maximum(lo, limit), lo)
    hi = torch.where(~ahead & (t_z <= 0), torch.full_like(hi, -torch.inf), hi)

    ascending = disparity.sort(dim=1).values.contiguous()
    below_hi = torch.searchsorted(ascending, hi.contiguous(), side="left")  # #{d < hi}
    up_to_lo = torch.searchsorted(ascending, lo.contiguous(), side="right")  # #{d ≤ lo}
    return (below_hi - up_to_lo).clamp_min(0)
