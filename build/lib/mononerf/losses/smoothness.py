"""Edge-aware disparity smoothness."""

import torch
from kornia.losses import inverse_depth_smoothness_loss

from mononerf.precision import full_precision


@full_precision
def edge_aware_smoothness(disp: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
    """``mean|∂x d*| e^{−|∂x I|} + mean|∂y d*| e^{−|∂y I|}`` with ``d* = d / mean(d)`` per image.

    Args:
        disp: (B,1,H,W) disparity; image: (B,3,H,W) at the same resolution.
    """
    normalised = disp / disp.mean(dim=(2, 3), keepdim=True).clamp_min(1e-7)
    return inverse_depth_smoothness_loss(normalised, image)
