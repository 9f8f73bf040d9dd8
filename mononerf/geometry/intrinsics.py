"""Pixel intrinsics helpers (pinhole, 3×3, pixel centres at integer coordinates)."""

import torch
from kornia.geometry import create_meshgrid
from kornia.geometry.conversions import convert_points_to_homogeneous


def invert_intrinsics(K: torch.Tensor) -> torch.Tensor:
    """Closed-form inverse of (…, 3, 3) pinhole intrinsics ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]``."""
    fx, fy = K[..., 0, 0], K[..., 1, 1]
    skew, cx, cy = K[..., 0, 1], K[..., 0, 2], K[..., 1, 2]
    inv = torch.zeros_like(K)
    inv[..., 0, 0] = 1.0 / fx
    inv[..., 0, 1] = -skew / (fx * fy)
    inv[..., 0, 2] = (skew * cy - cx * fy) / (fx * fy)
    inv[..., 1, 1] = 1.0 / fy
    inv[..., 1, 2] = -cy / fy
    inv[..., 2, 2] = 1.0
    return inv


def scale_intrinsics(K: torch.Tensor, scale: float) -> torch.Tensor:
    """Intrinsics of an image resized by ``scale`` in both axes (decoder pyramid level ``K / 2^s``)."""
    out = K.clone()
    out[..., :2, :] = out[..., :2, :] * scale
    return out


def pixel_grid(height: int, width: int, device=None, dtype=None) -> torch.Tensor:
    """Homogeneous pixel coordinates, (3, H·W), row-major, x = column index, y = row index."""
    grid = create_meshgrid(height, width, normalized_coordinates=False, device=device, dtype=dtype or torch.get_default_dtype())
    return convert_points_to_homogeneous(grid).reshape(-1, 3).T.contiguous()


def grid_sample_normalisation(height: int, width: int, like: torch.Tensor) -> torch.Tensor:
    """(3, 3) matrix taking homogeneous pixel coordinates to ``grid_sample(align_corners=False)``
    coordinates in [−1, 1]: ``x_norm = (2x + 1) / W − 1``, ``y_norm = (2y + 1) / H − 1``."""
    out = torch.zeros(3, 3, device=like.device, dtype=like.dtype)
    out[0, 0], out[0, 2] = 2.0 / width, 1.0 / width - 1.0
    out[1, 1], out[1, 2] = 2.0 / height, 1.0 / height - 1.0
    out[2, 2] = 1.0
    return out
