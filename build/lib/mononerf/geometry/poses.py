"""Rigid transforms in the project's convention.

All poses are 4×4 homogeneous matrices acting on column vectors in OpenCV camera axes.
``T_s2t`` maps source-camera points to target-camera points: ``X_t = T_s2t @ X_s``.
"""

import torch
from kornia.geometry.conversions import axis_angle_to_rotation_matrix


def pose_from_axis_angle(axis_angle: torch.Tensor, translation: torch.Tensor) -> torch.Tensor:
    """Build ``[R | t]`` from an axis-angle rotation and a translation.

    Args:
        axis_angle: (B, 3) rotation vector (angle = norm, radians).
        translation: (B, 3).
    Returns:
        (B, 4, 4) rigid transform ``X' = R X + t``.
    """
    rot = axis_angle_to_rotation_matrix(axis_angle)
    top = torch.cat([rot, translation.unsqueeze(-1)], dim=-1)
    bottom = torch.zeros_like(top[..., :1, :])
    bottom[..., 0, 3] = 1.0
    return torch.cat([top, bottom], dim=-2)


def invert_rigid(transform: torch.Tensor) -> torch.Tensor:
    """Closed-form inverse ``[Rᵀ | −Rᵀt]`` of a (…, 4, 4) rigid transform (no matrix inverse)."""
    rot_t = transform[..., :3, :3].transpose(-1, -2)
    trans = -(rot_t @ transform[..., :3, 3:])
    out = torch.zeros_like(transform)
    out[..., :3, :3] = rot_t
    out[..., :3, 3:] = trans
    out[..., 3, 3] = 1.0
    return out


def relative_pose(c2w_source: torch.Tensor, c2w_target: torch.Tensor) -> torch.Tensor:
    """``T_s2t = inv(c2w_t) @ c2w_s`` for (…, 4, 4) camera-to-world poses."""
    return invert_rigid(c2w_target) @ c2w_source


def rotation_angle_deg(transform: torch.Tensor) -> torch.Tensor:
    """Rotation angle in degrees of the rotation part of (…, 4, 4) or (…, 3, 3) matrices."""
    rot = transform[..., :3, :3]
    cos = ((rot.diagonal(dim1=-2, dim2=-1).sum(-1) - 1.0) / 2.0).clamp(-1.0, 1.0)
    return torch.rad2deg(torch.acos(cos))
