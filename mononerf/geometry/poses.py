"""Rigid transforms in the project's convention.

All poses are 4×4 homogeneous matrices acting on column vectors in OpenCV camera axes.
``T_s2t`` maps source-camera points to target-camera points: ``X_t = T_s2t @ X_s``.
"""

import torch
from kornia.geometry.conversions import Rt_to_matrix4x4, axis_angle_to_rotation_matrix
from kornia.geometry.linalg import relative_transformation


def pose_from_axis_angle(axis_angle: torch.Tensor, translation: torch.Tensor) -> torch.Tensor:
    """Build ``[R | t]`` from an axis-angle rotation and a translation.

    Args:
        axis_angle: (B, 3) rotation vector (angle = norm, radians).
        translation: (B, 3).
    Returns:
        (B, 4, 4) rigid transform ``X' = R X + t``.
    """
    return Rt_to_matrix4x4(axis_angle_to_rotation_matrix(axis_angle), translation.unsqueeze(-1))


def relative_pose(c2w_source: torch.Tensor, c2w_target: torch.Tensor) -> torch.Tensor:
    """``T_s2t = inv(c2w_t) @ c2w_s`` for (N, 4, 4) or (4, 4) camera-to-world poses (kornia's
    closed-form rigid inverse)."""
    return relative_transformation(c2w_target, c2w_source)
