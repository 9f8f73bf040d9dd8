"""Image reconstruction terms (L1, SSIM) and the monodepth2-style photometric error."""

import torch
import torch.nn.functional as F

from mononerf.precision import full_precision

SSIM_SIGMA = 1.5
SSIM_C1, SSIM_C2 = 0.01**2, 0.03**2  # data range 1
SSIM_EPS = 1e-12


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


def gaussian_blur(x: torch.Tensor, window: int) -> torch.Tensor:
    """Separable Gaussian blur (σ = 1.5, ``window`` taps, normalised) with reflection padding."""
    taps = torch.arange(window, dtype=x.dtype, device=x.device) - window // 2
    kernel = torch.exp(-(taps**2) / (2 * SSIM_SIGMA**2))
    kernel = kernel / kernel.sum()
    channels, radius = x.shape[1], window // 2
    x = F.conv2d(F.pad(x, (radius, radius, 0, 0), mode="reflect"), kernel.view(1, 1, 1, -1).expand(channels, -1, -1, -1), groups=channels)
    return F.conv2d(F.pad(x, (0, 0, radius, radius), mode="reflect"), kernel.view(1, 1, -1, 1).expand(channels, -1, -1, -1), groups=channels)


def ssim(a: torch.Tensor, b: torch.Tensor, window: int) -> torch.Tensor:
    """Per-pixel SSIM map (B,C,H,W) with a Gaussian window, as ``kornia.metrics.ssim`` (data range 1).

    The five local moments are blurred in one batched depthwise convolution.
    """
    mu_a, mu_b, aa, bb, ab = gaussian_blur(torch.cat([a, b, a * a, b * b, a * b], dim=1), window).chunk(5, dim=1)
    mu_aa, mu_bb, mu_ab = mu_a * mu_a, mu_b * mu_b, mu_a * mu_b
    num = (2 * mu_ab + SSIM_C1) * (2 * (ab - mu_ab) + SSIM_C2)
    den = (mu_aa + mu_bb + SSIM_C1) * ((aa - mu_aa) + (bb - mu_bb) + SSIM_C2)
    return num / (den + SSIM_EPS)


@full_precision
def dssim_map(pred: torch.Tensor, target: torch.Tensor, window: int) -> torch.Tensor:
    """Per-pixel structural dissimilarity ``(1 − SSIM)/2`` in [0, 1] averaged over channels, (B,1,H,W)."""
    return ((1.0 - ssim(pred, target, window)) / 2).clamp(0, 1).mean(1, keepdim=True)


@full_precision
def photometric_error(pred: torch.Tensor, target: torch.Tensor, alpha: float = 0.85, window: int = 3) -> torch.Tensor:
    """``alpha·DSSIM + (1 − alpha)·L1`` per pixel, (B,1,H,W)."""
    return alpha * dssim_map(pred, target, window) + (1.0 - alpha) * l1_map(pred, target)
