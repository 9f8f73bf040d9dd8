"""Novel-view-synthesis metrics on (B, 3, H, W) images in [0, 1], averaged per image.

- PSNR: torchmetrics, ``data_range=1``, ``dim=(1, 2, 3)``: one PSNR per image, then the mean
  (not the PSNR of the MSE pooled over the data set).
- SSIM: torchmetrics, Gaussian window 11×11, σ = 1.5, ``data_range=1``. torchmetrics pads by
  reflection and then drops the border of the SSIM map; the zero-padded variant used by MINE /
  SynSin ("pytorch-ssim") keeps it, which reads slightly higher on small images.
- LPIPS: learned linear heads on VGG16 (default) or AlexNet features, [0, 1] inputs mapped to
  [−1, 1] (``normalize=True``). Backbone weights come from :mod:`mononerf.metrics.lpips_weights`;
  without them ``lpips`` is reported as ``None``.

The LPIPS network is kept outside the module tree, so it never appears in a ``state_dict``.
"""

from typing import Literal, Optional

import torch
from torch import nn
from torchmetrics import Metric, MetricCollection
from torchmetrics.functional.image.lpips import _lpips_update
from torchmetrics.image import PeakSignalNoiseRatio, StructuralSimilarityIndexMeasure

from mononerf.metrics.lpips_weights import build_lpips_net


class LPIPS(Metric):
    """Mean LPIPS over images. ``update(preds, target)`` with (B, 3, H, W) images in [0, 1]."""

    full_state_update = False
    higher_is_better = False

    def __init__(self, net: nn.Module, **kwargs) -> None:
        super().__init__(**kwargs)
        object.__setattr__(self, "_net", net)  # not a registered submodule: stays out of state_dict
        self.add_state("total", default=torch.zeros((), dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("count", default=torch.zeros((), dtype=torch.float64), dist_reduce_fx="sum")

    def update(self, preds: torch.Tensor, target: torch.Tensor) -> None:
        self._net.to(device=preds.device, dtype=preds.dtype)
        with torch.no_grad():
            scores = _lpips_update(preds, target, net=self._net, normalize=True).reshape(-1)
        self.total += scores.double().sum()
        self.count += scores.numel()

    def compute(self) -> torch.Tensor:
        return self.total / self.count


class NVSMetrics(MetricCollection):
    """PSNR, SSIM and (when backbone weights are available) LPIPS; ``update(preds, target)``.

    ``compute()`` returns ``psnr``, ``ssim`` and ``lpips`` (``None`` when LPIPS is unavailable or
    disabled with ``lpips_net=None``).
    """

    def __init__(self, lpips_net: Optional[Literal["vgg", "alex"]] = "vgg") -> None:
        metrics: dict[str, Metric] = {
            "psnr": PeakSignalNoiseRatio(data_range=1.0, dim=(1, 2, 3), reduction="elementwise_mean"),
            "ssim": StructuralSimilarityIndexMeasure(
                gaussian_kernel=True, kernel_size=11, sigma=1.5, data_range=1.0, reduction="elementwise_mean"
            ),
        }
        net = build_lpips_net(lpips_net) if lpips_net is not None else None
        if net is not None:
            metrics["lpips"] = LPIPS(net)
        super().__init__(metrics, compute_groups=False)
        self.lpips_source: Optional[str] = getattr(net, "weights_source", None)

    def compute(self) -> dict[str, Optional[torch.Tensor]]:
        out = dict(super().compute())
        out.setdefault("lpips", None)
        return out
