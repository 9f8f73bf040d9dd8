"""Plane-induced homography between a target view and the source frustum of an MPI.

The MPI lives in the source camera. Plane ``i`` is ``{X_s : z = 1/d_i}`` (normal n = (0, 0, 1)).
With the target→source pose ``X_s = R X_t + t`` (``R = R_s2tᵀ``, ``t = −R_s2tᵀ t_s2t``), a target
pixel ``x_t`` on plane ``i`` comes from the source pixel

    x_s ~ K_s [(1 − d_i nᵀt) R + d_i t nᵀR] K_t⁻¹ x_t,

which is ``K_s (R + t nᵀR / (1/d_i − nᵀt)) K_t⁻¹`` multiplied by the scalar ``d_i (1/d_i − nᵀt)``.
The closed form needs no matrix inverse and no division by ``1/d_i − nᵀt``.
"""

import torch
from kornia.geometry.linalg import inverse_transformation

from mononerf.geometry.intrinsics import invert_intrinsics, pixel_grid


def plane_homography_parts(K_src: torch.Tensor, K_tgt: torch.Tensor, T_s2t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The plane homography is affine in the plane's disparity: ``H(d) = P + d Q``.

    ``(1 − d nᵀt) R + d t nᵀR = R + d (t nᵀR − (nᵀt) R)``, so ``P = K_s R K_t⁻¹`` and
    ``Q = K_s (t nᵀR − (nᵀt) R) K_t⁻¹``. Args as ``plane_homography_t2s``; returns (B, 3, 3) each.
    """
    T_t2s = inverse_transformation(T_s2t)
    rot, trans = T_t2s[:, :3, :3], T_t2s[:, :3, 3]  # (B,3,3), (B,3)
    t_nR = trans[:, :, None] * rot[:, 2:3, :]  # t nᵀR
    n_t = trans[:, 2, None, None]  # nᵀt
    K_inv = invert_intrinsics(K_tgt)
    return K_src @ rot @ K_inv, K_src @ (t_nR - n_t * rot) @ K_inv


def plane_homography_t2s(
    K_src: torch.Tensor, K_tgt: torch.Tensor, T_s2t: torch.Tensor, disparity: torch.Tensor
) -> torch.Tensor:
    """Homographies taking target pixels to source pixels for every plane.

    Args:
        K_src, K_tgt: (B, 3, 3) pixel intrinsics.
        T_s2t: (B, 4, 4) source→target pose.
        disparity: (B, D) plane disparities (1 / depth in the source frame).
    Returns:
        (B, D, 3, 3) homographies ``x_s ~ H x_t`` (unnormalised homogeneous scale: the third
        coordinate of ``H x_t`` is ``nᵀR K_t⁻¹ x_t`` for every plane, ``target_ray_plane_factors``).
    """
    P, Q = plane_homography_parts(K_src, K_tgt, T_s2t)
    return P[:, None] + disparity[..., None, None] * Q[:, None]


def target_ray_plane_factors(
    K_tgt: torch.Tensor, T_s2t: torch.Tensor, disparity: torch.Tensor, height: int, width: int, eps: float = 1e-6
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Where each target ray meets each source plane, as a per-plane and a per-pixel factor.

    Target ray ``X_t = λ K_t⁻¹ x_t`` meets plane ``nᵀ(R X_t + t) = 1/d`` at
    ``λ = (1/d − nᵀt) / (nᵀR K_t⁻¹ x_t)``; ``λ`` is the target-camera z of the hit.

    Returns:
        numer: (B, D) ``1/d_i − nᵀt``; denom: (B, H·W) ``nᵀR K_t⁻¹ x_t`` (|denom| ≥ eps), so that
        ``z = numer / denom``; ray_norm: (B, H·W) ``‖K_t⁻¹ x_t‖``, converting z differences to
        distances along the ray.
    """
    T_t2s = inverse_transformation(T_s2t)
    rot, trans = T_t2s[:, :3, :3], T_t2s[:, :3, 3]
    pix = pixel_grid(height, width, device=K_tgt.device, dtype=K_tgt.dtype)  # (3, HW)
    rays = invert_intrinsics(K_tgt) @ pix  # (B,3,HW)
    denom = (rot[:, 2:3, :] @ rays).squeeze(1)  # (B,HW)
    denom = torch.where(denom.abs() < eps, torch.full_like(denom, eps), denom)
    numer = 1.0 / disparity - trans[:, 2:3]  # (B,D)
    ray_norm = rays.square().sum(1).sqrt()  # Tensor.norm(dim=1) is an order of magnitude slower on CPU
    return numer, denom, ray_norm
