"""Image reconstruction terms (L1, SSIM) and the monodepth2-style photometric error."""

import torch
from kornia.losses import ssim_loss

from mononerf.precision import full_precision


@full_precision
def masked_mean(x: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """Mean of (B,C,H,W) ``x`` over pixels where ``mask`` (B,1,H,W) is 1 (all pixels if None)."""
    if mask is None:
        return x.mean()
    mask = mask.expand_as(x)
    return (x * mask).sum() / mask.sum().clamp_min(1.0)


@full_precision
def l1_map(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Per-pixel L1 averaged over channels, (B,1,H,W)."""
    return (pred - target).abs().mean(1, keepdim=True)


@full_precision
def dssim_map(pred: torch.Tensor, target: torch.Tensor, window: int) -> torch.Tensor:
    """Per-pixel structural dissimilarity ``(1 − SSIM)/2`` averaged over channels, (B,1,H,W) (kornia)."""
    return ssim_loss(pred, target, window_size=window, reduction="none").mean(1, keepdim=True)


@full_precision
def photometric_error(pred: torch.Tensor, target: torch.Tensor, alpha: float = 0.85, window: int = 3) -> torch.Tensor:
    """``alpha·DSSIM + (1 − alpha)·L1`` per pixel, (B,1,H,W)."""
    return alpha * dssim_map(pred, target, window) + (1.0 - alpha) * l1_map(pred, target)
