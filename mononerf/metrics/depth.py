"""Eigen depth metrics with per-image median scaling.

Protocol, per image (all arithmetic in float64):

1. valid pixels: ``min_depth < gt < max_depth``, inside the optional crop;
2. median scaling (optional): ``ratio = median(gt) / median(pred)`` over the valid pixels
   (numpy-style median: the mean of the two middle values for an even count);
3. ``pred`` is clamped to ``[min_depth, max_depth]`` after scaling;
4. errors are computed on the valid pixels and averaged over images (not pooled over pixels).

Predictions are brought to the GT resolution with :func:`resize_to` before any of this.
"""

import math
from typing import Optional

import torch
import torch.nn.functional as F
from torchmetrics import Metric
from torchmetrics.utilities import dim_zero_cat

METRIC_NAMES = ("abs_rel", "sq_rel", "rmse", "rmse_log", "log10", "a1", "a2", "a3")

# Eigen crop of the 480×640 NYU Depth v2 frames, (top, bottom, left, right): rows 45:471, cols 41:601.
NYU_EIGEN_CROP = (45, 471, 41, 601)


def resize_to(pred: torch.Tensor, gt_hw: tuple[int, int]) -> torch.Tensor:
    """Resize depth (B, 1, h, w) to (B, 1, H, W) = ``gt_hw``.

    Interpolation is bilinear on disparity (1 / depth, ``align_corners=False``), then inverted back,
    so depth edges are not smeared towards the far side. A no-op when the size already matches.
    """
    if tuple(pred.shape[-2:]) == tuple(gt_hw):
        return pred
    disp = 1.0 / pred.clamp_min(torch.finfo(pred.dtype).tiny)
    disp = F.interpolate(disp, size=tuple(gt_hw), mode="bilinear", align_corners=False)
    return 1.0 / disp


def valid_mask(
    gt: torch.Tensor, min_depth: float, max_depth: float, crop: Optional[tuple[int, int, int, int]] = None
) -> torch.Tensor:
    """Boolean mask of GT pixels in ``(min_depth, max_depth)`` and inside ``crop`` = (top, bottom, left, right)."""
    mask = (gt > min_depth) & (gt < max_depth)
    if crop is not None:
        top, bottom, left, right = crop
        inside = torch.zeros_like(mask)
        inside[..., top:bottom, left:right] = True
        mask &= inside
    return mask


def median(x: torch.Tensor) -> torch.Tensor:
    """Median of all values, the mean of the two middle ones for an even count (``np.median``;
    ``Tensor.median`` returns the lower one)."""
    values = x.flatten().sort().values
    n = values.numel()
    return 0.5 * (values[(n - 1) // 2] + values[n // 2])


def depth_errors(
    pred: torch.Tensor,
    gt: torch.Tensor,
    min_depth: float = 0.1,
    max_depth: float = 10.0,
    median_scaling: bool = True,
    crop: Optional[tuple[int, int, int, int]] = None,
) -> Optional[dict[str, torch.Tensor]]:
    """Eigen errors of one image.

    Args:
        pred: predicted depth, any shape ending in (H, W), same shape as ``gt``.
        gt: ground-truth depth in metres (0 or out-of-range = invalid).
        median_scaling: ``False`` for metric-scale evaluation (then ``ratio`` = 1).
        crop: (top, bottom, left, right) pixel window, e.g. :data:`NYU_EIGEN_CROP`.
    Returns:
        0-d float64 tensors for :data:`METRIC_NAMES` plus ``ratio`` (the median-scaling factor),
        or ``None`` when the image has no valid GT pixel.
    """
    if pred.shape != gt.shape:
        raise ValueError(f"pred {tuple(pred.shape)} and gt {tuple(gt.shape)} differ; resize with resize_to first")
    mask = valid_mask(gt, min_depth, max_depth, crop)
    if not mask.any():
        return None
    g = gt[mask].double()
    p = pred[mask].double()
    ratio = median(g) / median(p) if median_scaling else torch.ones((), dtype=torch.float64, device=g.device)
    p = (p * ratio).clamp(min_depth, max_depth)

    thresh = torch.maximum(g / p, p / g)
    diff = g - p
    return {
        "abs_rel": (diff.abs() / g).mean(),
        "sq_rel": (diff**2 / g).mean(),
        "rmse": (diff**2).mean().sqrt(),
        "rmse_log": ((g.log() - p.log()) ** 2).mean().sqrt(),
        "log10": (g.log10() - p.log10()).abs().mean(),
        "a1": (thresh < 1.25).double().mean(),
        "a2": (thresh < 1.25**2).double().mean(),
        "a3": (thresh < 1.25**3).double().mean(),
        "ratio": ratio,
    }


class DepthMetrics(Metric):
    """Per-image Eigen errors averaged over images; DDP-safe sum states.

    ``update(pred (B, 1, H, W), gt (B, 1, H, W))`` with ``pred`` already at GT resolution.
    ``compute()`` returns the mean of each of :data:`METRIC_NAMES` and the extras ``n_images``,
    ``n_skipped`` (images without valid GT), ``ratio_median`` and ``ratio_rel_std``
    (std / median of the per-image median-scaling ratios; 1 and 0 without median scaling), and
    ``gt_in_range``, the share of the GT pixels (> 0) inside ``(min_depth, max_depth)``.
    """

    full_state_update = False
    higher_is_better = None

    def __init__(
        self,
        min_depth: float = 0.1,
        max_depth: float = 10.0,
        median_scaling: bool = True,
        crop: Optional[tuple[int, int, int, int]] = None,
        **kwargs,
    ) -> None:
        super().__init__(**kwargs)
        self.min_depth = min_depth
        self.max_depth = max_depth
        self.median_scaling = median_scaling
        self.crop = tuple(crop) if crop is not None else None
        zero = torch.zeros((), dtype=torch.float64)
        for name in METRIC_NAMES:
            self.add_state(name, default=zero.clone(), dist_reduce_fx="sum")
        self.add_state("count", default=zero.clone(), dist_reduce_fx="sum")
        self.add_state("skipped", default=zero.clone(), dist_reduce_fx="sum")
        self.add_state("ratios", default=[], dist_reduce_fx="cat")
        self.add_state("gt_pixels", default=zero.clone(), dist_reduce_fx="sum")  # GT > 0 (inside the crop)
        self.add_state("in_range_pixels", default=zero.clone(), dist_reduce_fx="sum")  # ... and in range

    def update(self, pred: torch.Tensor, gt: torch.Tensor) -> None:
        self.gt_pixels += valid_mask(gt, 0.0, math.inf, self.crop).sum()
        self.in_range_pixels += valid_mask(gt, self.min_depth, self.max_depth, self.crop).sum()
        for p, g in zip(pred, gt):
            errors = depth_errors(p, g, self.min_depth, self.max_depth, self.median_scaling, self.crop)
            if errors is None:
                self.skipped += 1
                continue
            for name in METRIC_NAMES:
                setattr(self, name, getattr(self, name) + errors[name])
            self.count += 1
            self.ratios.append(errors["ratio"].reshape(1))

    def compute(self) -> dict[str, torch.Tensor]:
        out = {name: getattr(self, name) / self.count for name in METRIC_NAMES}
        if self.count > 0:
            ratios = dim_zero_cat(self.ratios)
            out["ratio_median"] = median(ratios)
            out["ratio_rel_std"] = ratios.std(unbiased=False) / out["ratio_median"]
        else:
            out["ratio_median"] = out["ratio_rel_std"] = torch.full_like(self.count, float("nan"))
        out["n_images"] = self.count.long()
        out["n_skipped"] = self.skipped.long()
        out["gt_in_range"] = self.in_range_pixels / self.gt_pixels.clamp_min(1)
        return out
