"""Single-image depth evaluation (Eigen metrics with per-image median scaling).

Batches are single-frame clips (``task=depth``) with GT depth at its native resolution. The model's
prediction is the rendered source depth D̂_s (``depth_source="rendered"``, the MPI rendered at the
identity pose) or the monocular depth head (``"monocular"``). Predictions are resized to the GT
resolution (bilinear on disparity) before the metrics. Baseline: a constant depth map, which median
scaling turns into each image's GT median.
"""

import logging
from typing import Literal, Optional

import torch

from datamodules.nyu import NYU_SIZE
from mononerf.evaluation import io
from mononerf.config import ConfigError
from mononerf.evaluation.base import Evaluation, check_choice, check_depth_range
from mononerf.metrics.depth import METRIC_NAMES, NYU_EIGEN_CROP, DepthMetrics, resize_to

log = logging.getLogger(__name__)
LOW_GT_IN_RANGE = 0.5  # below this share of GT pixels in range, the units are likely wrong


def gt_depths(batch: dict) -> list[torch.Tensor]:
    """GT depth of the first frame of every clip, each (1, 1, h, w)."""
    if "depth" not in batch:
        raise KeyError("the depth task needs GT depth in the batch (data.load_depth=true)")
    return [d[:1] for d in batch["depth"]]


class DepthEvaluation(Evaluation):
    """Depth protocol. ``crop="auto"`` applies the NYU Eigen crop to NYU data and no crop otherwise."""

    @staticmethod
    def check_options(depth_source="rendered", min_depth=0.1, max_depth=10.0, median_scaling=True, crop=None, **_) -> None:
        check_choice("depth_source", depth_source, ("rendered", "monocular"))
        check_depth_range(min_depth, max_depth)
        check_choice("median_scaling", median_scaling, (True, False))
        box = crop in (None, "auto") or (
            isinstance(crop, (list, tuple)) and len(crop) == 4 and all(isinstance(v, int) and v >= 0 for v in crop)
            and crop[0] < crop[1] and crop[2] < crop[3]
        )
        if not box:
            raise ConfigError(f"task.crop must be auto, null or [top, bottom, left, right] pixels (top < bottom, left < right); got {crop!r}")

    def __init__(
        self,
        model: Optional[torch.nn.Module] = None,
        predictions: Optional[str] = None,
        export: Optional[str] = None,
        depth_source: Literal["rendered", "monocular"] = "rendered",
        min_depth: float = 0.1,
        max_depth: float = 10.0,
        median_scaling: bool = True,
        crop=None,
        dataset_kind: Optional[str] = None,
    ):
        self.check_options(depth_source, min_depth, max_depth, median_scaling, crop)
        super().__init__(model, predictions, export)
        if crop == "auto":
            crop = NYU_EIGEN_CROP if dataset_kind == "nyu" else None
        self.depth_source = depth_source
        self.metrics = DepthMetrics(min_depth, max_depth, median_scaling, crop)
        self.plane_weights = None  # Σ over images of the mean source-view weight of each plane
        self.baseline = DepthMetrics(min_depth, max_depth, True, crop)

    def predict(self, batch: dict) -> torch.Tensor:
        """Model depth (B, 1, H, W) at the working resolution for the first frame of every clip."""
        images, K = batch["images"][:, 0], batch["K"][:, 0]
        if self.depth_source == "monocular":
            return self.model.predict_depth(images)
        rendered = self.model.render_source(self.model.build_mpi(images), K)
        weights = rendered["weights"].mean(dim=(2, 3, 4)).sum(0).double().cpu()
        self.plane_weights = weights if self.plane_weights is None else self.plane_weights + weights
        return rendered["depth"]

    def update(self, batch: dict) -> None:
        frames, gts = [ids[0] for ids in batch["frame_ids"]], gt_depths(batch)
        if self.model is not None:
            preds = list(self.predict(batch)[:, None])
        else:
            preds = [
                io.load_depth(self.predictions, seq, frame, tuple(gt.shape[-2:]))
                for seq, frame, gt in zip(batch["sequence"], frames, gts)
            ]
        for pred, gt, seq, frame in zip(preds, gts, batch["sequence"], frames):
            if self.metrics.crop == NYU_EIGEN_CROP and tuple(gt.shape[-2:]) != NYU_SIZE:
                raise ConfigError(
                    f"{seq}/{frame}: the NYU Eigen crop is defined on the 480x640 frame, the GT depth is "
                    f"{gt.shape[-2]}x{gt.shape[-1]}: evaluate with data.depth_size=native and data.resize=squash"
                )
            pred = resize_to(pred.to(gt), gt.shape[-2:])
            self.metrics.update(pred, gt)
            self.baseline.update(torch.ones_like(gt), gt)
            if self.export is not None:
                io.save_depth(self.export, seq, frame, pred)
            self.n_samples += 1

    def finish(self) -> tuple[dict, dict]:
        """``ConfigError`` when no image had a GT pixel in range: no metric is defined then; a
        warning when fewer than ``LOW_GT_IN_RANGE`` of the GT pixels are in range (``gt_in_range``)."""
        metrics, baseline = self.metrics.compute(), self.baseline.compute()
        where = f"({self.metrics.min_depth}, {self.metrics.max_depth}) m (task.min_depth, task.max_depth)"
        if self.n_samples and not metrics["n_images"]:
            raise ConfigError(
                f"none of the {self.n_samples} test images has GT depth in {where}"
                f"{' after the crop' if self.metrics.crop else ''}: check the GT's depth value per metre (data.depth_units)"
            )
        if metrics["gt_in_range"] < LOW_GT_IN_RANGE:
            log.warning(
                "only %.0f%% of the GT depth pixels lie in %s, the others are not scored: check the GT's depth "
                "value per metre (data.depth_units)", 100 * float(metrics["gt_in_range"]), where,
            )
        return metrics, {name: baseline[name] for name in METRIC_NAMES}

    def meta(self) -> dict:
        """With rendered depth, ``plane_weights``: the mean compositing weight of each plane (near →
        far) over the images, how the MPI spreads the scenes over its planes (a scene left on the
        farthest one or two planes renders blurred views)."""
        if self.plane_weights is None:
            return {}
        return {"plane_weights": [round(w, 4) for w in (self.plane_weights / self.n_samples).tolist()]}
