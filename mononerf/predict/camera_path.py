"""Camera paths around the chosen frame, as ``T_s2t`` (M, 4, 4) from that frame's camera.

``amplitude`` is in model units (the pipeline uses a fraction of the frame's median depth):

- ``zoom``: the camera moves straight forward and back again, ``z = amplitude · sin θ``;
- ``swing``: it swings left and right, ``x = amplitude · sin θ``, turning to keep looking at the
  point ``focus`` straight ahead;
- ``trajectory``: the estimated poses of every kept frame seen from the chosen one.
"""

import math

import torch
from kornia.geometry.linalg import inverse_transformation

PATHS = ("zoom", "swing", "trajectory")


def look_at(center: torch.Tensor, focus: torch.Tensor) -> torch.Tensor:
    """(4, 4) camera-to-world of an OpenCV camera at ``center`` looking at ``focus`` (y stays down)."""
    forward = (focus - center) / (focus - center).norm()
    right = torch.linalg.cross(torch.tensor([0.0, 1.0, 0.0], dtype=center.dtype), forward)
    right = right / right.norm()
    down = torch.linalg.cross(forward, right)
    c2w = torch.eye(4, dtype=center.dtype)
    c2w[:3, :3] = torch.stack([right, down, forward], 1)
    c2w[:3, 3] = center
    return c2w


def camera_path(
    kind: str, frames: int, amplitude: float, focus: float, c2w: torch.Tensor | None = None, frame: int = 0
) -> torch.Tensor:
    """``T_s2t`` (M, 4, 4) float64 of the path ``kind`` (see the module docstring).

    ``frames`` poses for ``zoom`` and ``swing``; for ``trajectory``, ``c2w`` (N, 4, 4) are the
    estimated poses and ``frame`` the chosen frame.
    """
    if kind == "trajectory":
        return inverse_transformation(c2w.double()) @ c2w[frame].double()
    angles = [2 * math.pi * k / frames for k in range(frames)]
    poses = []
    for angle in angles:
        if kind == "zoom":
            c2w_k = torch.eye(4, dtype=torch.float64)
            c2w_k[2, 3] = amplitude * math.sin(angle)
        elif kind == "swing":
            center = torch.tensor([amplitude * math.sin(angle), 0.0, 0.0], dtype=torch.float64)
            c2w_k = look_at(center, torch.tensor([0.0, 0.0, focus], dtype=torch.float64))
        else:
            raise ValueError(f"path must be one of {PATHS}, got {kind!r}")
        poses.append(inverse_transformation(c2w_k))
    return torch.stack(poses)
