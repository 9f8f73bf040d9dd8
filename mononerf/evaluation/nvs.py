"""Single-image novel view synthesis on (source, target) pairs (``task=nvs``, 5 frames apart).

The MPI is built from the source frame and rendered into the target camera with the GT relative
pose ``T_s2t = inv(c2w_t) @ c2w_s``. GT translations are in data units and the model works in its
own units, so the translation is rescaled first (``pose_scale``):

- ``predicted`` (default): by ``|t_pred| / |t_gt|``, with ``t_pred`` from the model's own pose
  estimate for the pair (1 when the GT translation is zero);
- ``depth``: by the median over valid pixels of rendered / GT source depth (needs GT depth);
- ``none``: unchanged.

Metrics: PSNR, SSIM, LPIPS on the full target frame. Baseline: the source frame copied unchanged.
"""

from pathlib import Path
from typing import Literal, Optional

import torch
from torchvision.utils import make_grid

from mononerf.evaluation import io
from mononerf.config import check_integer
from mononerf.evaluation.base import Evaluation, check_choice
from mononerf.geometry.poses import relative_pose
from mononerf.metrics.depth import median, resize_to
from mononerf.metrics.nvs import NVSMetrics

PoseScale = Literal["predicted", "depth", "none"]


def split_pairs(batch: dict) -> dict:
    """Source / target images, intrinsics, GT ``T_s2t`` and frame names of a batch of 2-frame clips."""
    idx = torch.arange(batch["images"].shape[0], device=batch["images"].device)
    s = batch["source_index"].to(idx.device)
    t = 1 - s
    pair = {
        "source": batch["images"][idx, s],
        "target": batch["images"][idx, t],
        "K_src": batch["K"][idx, s],
        "K_tgt": batch["K"][idx, t],
        "T_s2t": relative_pose(batch["c2w"][idx, s], batch["c2w"][idx, t]),
        "target_ids": [ids[j] for ids, j in zip(batch["frame_ids"], t.tolist())],
        "target_first": t < s,  # the target frame precedes the source in the video
    }
    if "depth" in batch:
        pair["source_depth"] = [d[j] for d, j in zip(batch["depth"], s.tolist())]
    return pair


def median_depth_ratio(rendered: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """Median over GT-valid pixels of rendered / GT depth; (1, H, W) rendered is resized to GT's size."""
    rendered = resize_to(rendered[None], gt.shape[-2:])[0]
    valid = gt > 0
    if not valid.any():
        raise ValueError("pose_scale=depth: a source frame has no valid GT depth")
    return median(rendered[valid] / gt[valid])


def error_map(a: torch.Tensor, b: torch.Tensor, gain: float = 4.0) -> torch.Tensor:
    """Grey (B, 3, H, W) image of the channel-mean absolute error, amplified by ``gain``."""
    return ((a - b).abs().mean(1, keepdim=True) * gain).clamp(0, 1).expand(-1, 3, -1, -1)


class NVSEvaluation(Evaluation):
    """NVS protocol; ``grid_path`` receives a source / target / rendered / error grid of ``grid_items`` pairs."""

    @staticmethod
    def check_options(pose_scale="predicted", lpips_net="vgg", grid_items=8, **_) -> None:
        check_choice("pose_scale", pose_scale, ("predicted", "depth", "none"))
        check_choice("lpips_net", lpips_net, ("vgg", "alex", None))
        check_integer(grid_items, "task.grid_items", 0)

    def __init__(
        self,
        model: Optional[torch.nn.Module] = None,
        predictions: Optional[str] = None,
        export: Optional[str] = None,
        pose_scale: PoseScale = "predicted",
        lpips_net: Optional[str] = "vgg",
        grid_path: Optional[str] = None,
        grid_items: int = 8,
    ):
        self.check_options(pose_scale, lpips_net, grid_items)
        super().__init__(model, predictions, export)
        self.pose_scale = pose_scale
        self.metrics = NVSMetrics(lpips_net)
        self.baseline = self.metrics.clone()
        self.grid_path = Path(grid_path) if grid_path is not None else None
        self.grid_items = grid_items
        self.grid_rows: list[torch.Tensor] = []
        self.scales: list[torch.Tensor] = []
        self.written: set[Path] = set()

    def translation_scale(self, pair: dict, mpi) -> torch.Tensor:
        """(B,) factor taking GT translations to model units."""
        B = pair["source"].shape[0]
        if self.pose_scale == "none":
            return pair["source"].new_ones(B)
        if self.pose_scale == "depth":
            if "source_depth" not in pair:
                raise KeyError("pose_scale=depth needs GT depth in the batch (data.load_depth=true)")
            rendered = self.model.render_source(mpi, pair["K_src"])["depth"]
            return torch.stack([median_depth_ratio(r, g) for r, g in zip(rendered, pair["source_depth"])])
        gt_norm = pair["T_s2t"][:, :3, 3].norm(dim=-1)
        pred_norm = self.model.predict_pose(pair["source"], pair["target"], pair["target_first"])[:, :3, 3].norm(dim=-1)
        return torch.where(gt_norm > 1e-9, pred_norm / gt_norm.clamp_min(1e-9), torch.ones_like(gt_norm))

    def render(self, pair: dict) -> torch.Tensor:
        """(B, 3, H, W) target views rendered from the source MPI with the rescaled GT pose."""
        mpi = self.model.build_mpi(pair["source"])
        scale = self.translation_scale(pair, mpi)
        self.scales.append(scale.detach().double().cpu())
        T = pair["T_s2t"].clone()
        T[:, :3, 3] *= scale[:, None]
        return self.model.render(mpi, pair["K_src"], pair["K_tgt"], T)["rgb"].clamp(0, 1)

    def update(self, batch: dict) -> None:
        pair = split_pairs(batch)
        if self.model is not None:
            rendered = self.render(pair)
        else:
            paths = [io.image_path(self.predictions, s, f) for s, f in zip(batch["sequence"], pair["target_ids"])]
            rendered = torch.stack([io.load_image(p, pair["target"].shape[-2:]) for p in paths]).to(pair["target"])
        self.metrics.update(rendered, pair["target"])
        self.baseline.update(pair["source"], pair["target"])
        if self.export is not None:
            for image, seq, frame in zip(rendered, batch["sequence"], pair["target_ids"]):
                self.save(io.image_path(self.export, seq, frame), image)
        if self.grid_path is not None and len(self.grid_rows) < self.grid_items:
            parts = (pair["source"], pair["target"], rendered, error_map(rendered, pair["target"]))
            self.grid_rows.extend(torch.stack(row) for row in zip(*(p.detach().cpu() for p in parts)))
        self.n_samples += len(rendered)

    def save(self, path: Path, image: torch.Tensor) -> None:
        if path in self.written:
            raise ValueError(f"{path} would be written twice: export supports one source per target frame")
        self.written.add(path)
        io.save_image(path, image)

    def finish(self) -> tuple[dict, dict]:
        """Also writes the image grid: one row per pair (source, target, rendered, error ×4)."""
        if self.grid_path is not None and self.grid_rows:
            rows = torch.cat(self.grid_rows[: self.grid_items])
            io.save_image(self.grid_path, make_grid(rows, nrow=4, padding=2, pad_value=1.0))
        metrics = self.metrics.compute()
        if self.scales:
            scales = torch.cat(self.scales)
            metrics.update(pose_scale_median=median(scales), pose_scale_min=scales.min(), pose_scale_max=scales.max())
        return metrics, self.baseline.compute()

    def meta(self) -> dict:
        return {"lpips_weights": self.metrics.lpips_source}
