"""Image reconstruction terms (L1, SSIM) and the monodepth2-style photometric error."""

import torch
import torch.nn.functional as F
from kornia.filters import filter2d_separable, get_box_kernel1d, get_gaussian_kernel1d

from mononerf.precision import full_precision

SSIM_SIGMA, SSIM_C1, SSIM_C2, SSIM_EPS = 1.5, 0.01**2, 0.03**2, 1e-12  # kornia's, for images in [0, 1]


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
def dssim_map(pred: torch.Tensor, target: torch.Tensor, window: int, box: bool = False) -> torch.Tensor:
    """Per-pixel structural dissimilarity ``(1 − SSIM)/2`` averaged over channels, (B,1,H,W).

    The local moments are averaged over a ``window``² Gaussian of σ 1.5, as kornia's ``ssim_loss``
    (reflect padding, the same arithmetic; tested equal), or with ``box`` over a flat window, as
    monodepth2's SSIM (a 3×3 average pool after reflection padding). As kornia's, but with the
    five local moments stacked and filtered by one ``filter2d_separable`` call on
    a channels-last tensor: where a gradient is recorded kornia filters them one by one in NCHW,
    which oneDNN first copies into blocks of 8 or 16 channels — the loss's filters ran 4× slower
    on the CPU. The moments are reflect-padded before the layout change: a 3-channel channels-last
    tensor pads slowly (the 20 × 3 × 128² moments of a 128² step, filter forward and backward:
    14.3 ms padded inside kornia, 8.9 ms padded first).
    """
    if box:
        kernel = get_box_kernel1d(window, device=pred.device, dtype=pred.dtype)
    else:
        kernel = get_gaussian_kernel1d(window, SSIM_SIGMA, device=pred.device, dtype=pred.dtype)
    moments = torch.cat([pred, target, pred * pred, target * target, pred * target])
    moments = F.pad(moments, (window // 2,) * 4, mode="reflect")
    blurred = filter2d_separable(moments.contiguous(memory_format=torch.channels_last), kernel, kernel, padding="valid")
    mu1, mu2, mean11, mean22, mean12 = blurred.split(pred.shape[0])
    mu1_sq, mu2_sq, mu1_mu2 = mu1**2, mu2**2, mu1 * mu2
    num = (2.0 * mu1_mu2 + SSIM_C1) * (2.0 * (mean12 - mu1_mu2) + SSIM_C2)
    den = (mu1_sq + mu2_sq + SSIM_C1) * ((mean11 - mu1_sq) + (mean22 - mu2_sq) + SSIM_C2)
    return ((1.0 - num / (den + SSIM_EPS)) / 2).clamp(0, 1).mean(1, keepdim=True)


@full_precision
def photometric_error(pred: torch.Tensor, target: torch.Tensor, alpha: float = 0.85) -> torch.Tensor:
    """monodepth2's photometric error ``alpha·DSSIM + (1 − alpha)·L1`` per pixel, (B,1,H,W), with
    its SSIM over a 3×3 box window."""
    return alpha * dssim_map(pred, target, 3, box=True) + (1.0 - alpha) * l1_map(pred, target)
