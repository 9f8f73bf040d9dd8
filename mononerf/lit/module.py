"""LightningModule wrapping the MonoNeRF autoencoder and its objective."""

import math

import lightning.pytorch as pl
import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from torchmetrics import MeanMetric
from torchmetrics.image import PeakSignalNoiseRatio

from mononerf.geometry.poses import rotation_angle_deg
from mononerf.losses.objective import LossWeights, MonoNeRFObjective
from mononerf.models.mononerf import MonoNeRF


def _plain(cfg) -> dict:
    return OmegaConf.to_container(cfg, resolve=True) if isinstance(cfg, DictConfig) else dict(cfg)


class MonoNeRFModule(pl.LightningModule):
    """Self-supervised training of MonoNeRF on video clips.

    Args:
        net: keyword arguments of ``MonoNeRF`` (plane count, depth range, sub-network options).
        loss: keyword arguments of ``LossWeights``.
        optimizer: partial optimizer config (``_target_`` + ``_partial_``), completed with the parameters.
        scheduler: optional partial LR scheduler config; stepped per epoch.
        calibration: enable the auto scale calibration losses.
        max_bad_steps: consecutive non-finite steps after which training stops.
    """

    def __init__(
        self,
        net: dict,
        loss: dict,
        optimizer: dict,
        scheduler: dict | None = None,
        calibration: bool = True,
        max_bad_steps: int = 20,
    ):
        super().__init__()
        self.save_hyperparameters()
        self.model = MonoNeRF(**_plain(net))
        self.objective = MonoNeRFObjective(LossWeights(**_plain(loss)), calibration=calibration)
        self.val_psnr = PeakSignalNoiseRatio(data_range=1.0, dim=(1, 2, 3))
        self.val_psnr_copy = PeakSignalNoiseRatio(data_range=1.0, dim=(1, 2, 3))
        self.val_loss = MeanMetric()
        self.bad_steps = 0
        self.skipped_steps = 0

    # -- training ------------------------------------------------------------------------------
    def training_step(self, batch: dict, batch_idx: int):
        out = self.model(batch)
        terms = self.objective(batch, out)
        if not torch.isfinite(terms["total"]):
            return self._skip_bad_step(batch, "loss")
        self.bad_steps = 0
        B = batch["images"].shape[0]
        self.log("train/loss", terms["total"], prog_bar=True, batch_size=B)
        self.log_dict({f"train/{k}": v for k, v in terms.items() if k != "total"}, batch_size=B)
        self.log_dict(self._collapse_statistics(out), batch_size=B)
        self._last_outputs = out
        return terms["total"]

    def _collapse_statistics(self, out: dict) -> dict:
        """Statistics that reveal the known collapses (depth at a range limit, zero motion)."""
        depth = out["mono_depth"][0].detach()
        rendered = out["source"][0]["depth"].detach()
        T = out["T_s2t"].detach()
        net = self.model
        return {
            "stats/mono_disp_mean": (1.0 / depth).mean(),
            "stats/rendered_disp_mean": (1.0 / rendered.clamp_min(1e-3)).mean(),
            "stats/mono_at_limits": ((depth < net.min_depth * 1.05) | (depth > net.max_depth * 0.95)).float().mean(),
            "stats/translation_norm": T[..., :3, 3].norm(dim=-1).mean(),
            "stats/rotation_deg": rotation_angle_deg(T).mean(),
        }

    def _skip_bad_step(self, batch: dict, what: str):
        self.bad_steps += 1
        self.skipped_steps += 1
        frames = list(zip(batch.get("sequence", []), [ids[0] for ids in batch.get("frame_ids", [[]])]))
        self.print(f"non-finite {what} at step {self.global_step}: batch {frames}; step skipped ({self.bad_steps} in a row)")
        self.log("train/skipped_steps", float(self.skipped_steps))
        if self.bad_steps >= self.hparams.max_bad_steps:
            raise FloatingPointError(
                f"{self.bad_steps} consecutive non-finite steps; stopping. The last checkpoint predates the problem."
            )
        return None

    def on_after_backward(self):
        grads = [p.grad for p in self.parameters() if p.grad is not None]
        if grads and not torch.isfinite(torch.stack([g.norm() for g in grads])).all():
            for g in grads:
                g.zero_()
            self.bad_steps += 1
            self.skipped_steps += 1
            self.print(f"non-finite gradient at step {self.global_step}; update zeroed")

    # -- validation ----------------------------------------------------------------------------
    def validation_step(self, batch: dict, batch_idx: int):
        out = self.model(batch)
        terms = self.objective(batch, out)
        rendered = out["target"][0]["rgb"].clamp(0, 1)
        targets = batch["images"][:, out["target_index"]].flatten(0, 1)
        copy = batch["images"][:, out["source_index"]].repeat_interleave(len(out["target_index"]), 0)
        self.val_psnr(rendered, targets)
        self.val_psnr_copy(copy, targets)
        self.val_loss(terms["total"])
        self.log_dict(
            {"val/psnr": self.val_psnr, "val/psnr_copy_source": self.val_psnr_copy, "val/loss": self.val_loss},
            batch_size=batch["images"].shape[0],
            prog_bar=True,
        )

    # -- optimisation --------------------------------------------------------------------------
    def configure_optimizers(self):
        optimizer = instantiate(self.hparams.optimizer)(self.parameters())
        if not self.hparams.scheduler:
            return optimizer
        scheduler = instantiate(self.hparams.scheduler)(optimizer)
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": scheduler, "interval": "epoch"}}
