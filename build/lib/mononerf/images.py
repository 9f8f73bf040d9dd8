"""Image resizing helpers shared by losses, evaluation and prediction."""

import torch
import torch.nn.functional as F


def resize_like(x: torch.Tensor, size) -> torch.Tensor:
    """Resize (B,C,H,W) to ``size`` = (h, w): area filter when shrinking, bilinear when enlarging."""
    size = tuple(int(v) for v in size)
    if tuple(x.shape[-2:]) == size:
        return x
    if x.shape[-1] > size[-1]:
        return F.interpolate(x, size=size, mode="area")
    return F.interpolate(x, size=size, mode="bilinear", align_corners=False)
