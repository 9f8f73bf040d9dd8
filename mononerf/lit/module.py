"""LightningModule wrapping the MonoNeRF autoencoder and its objective."""

import math

import lightning.pytorch as pl
import torch
from hydra.utils import instantiate
from kornia.metrics import angle_error_mat
from lightning.pytorch.plugins.precision import MixedPrecision, Precision
from omegaconf import DictConfig, OmegaConf
from torchmetrics import MeanMetric
from torchmetrics.image import PeakSignalNoiseRatio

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
        calibration: enable the auto scale calibration losses. Without them the rendering losses
            train the pose encoder (``net.render_pose_grad`` is forced on).
        max_bad_steps: consecutive non-finite steps after which training stops.

    A step whose loss is non-finite on any process is skipped (``training_step`` returns None on
    every process: no backward, no update); one whose gradients are non-finite has them dropped
    before the optimizer sees them (no update, no change to the optimizer's moments). Both count
    as bad steps, are logged as ``train/skipped_steps`` and name the batch; ``max_bad_steps`` in a
    row raise ``FloatingPointError``. Parameters never take a non-finite update, so the last
    checkpoint is from before the problem.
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
        net = _plain(net)
        if not calibration:
            net["render_pose_grad"] = True  # no L_reproj: the rendering is the pose's only signal
        self.model = MonoNeRF(**net)
        self.objective = MonoNeRFObjective(LossWeights(**_plain(loss)), calibration=calibration)
        self.val_psnr = PeakSignalNoiseRatio(data_range=1.0, dim=(1, 2, 3))
        self.val_psnr_copy = PeakSignalNoiseRatio(data_range=1.0, dim=(1, 2, 3))
        self.val_loss = MeanMetric()
        self.bad_steps = 0
        self.skipped_steps = 0

    # -- training ------------------------------------------------------------------------------
    def training_step(self, batch: dict, batch_idx: int):
        sources = [ids[int(s)] for ids, s in zip(batch.get("frame_ids", []), batch.get("source_index", []))]
        self._batch_frames = list(zip(batch.get("sequence", []), sources))  # (sequence, source frame) per item
        out = self.model(batch)
        terms = self.objective(batch, out)
        if not self._finite_on_all_ranks(terms["total"]):
            return self._bad_step("loss")
        B = batch["images"].shape[0]
        self.log("train/loss", terms["total"], prog_bar=True, batch_size=B)
        self.log_dict({f"train/{k}": v for k, v in terms.items() if k != "total"}, batch_size=B)
        self.log_dict(self._collapse_statistics(out), batch_size=B)
        self._last_outputs = out
        return terms["total"]

    def _collapse_statistics(self, out: dict) -> dict:
        """Statistics that reveal the known collapses (depth at a range limit, zero motion, one motion
        for every pair: ``translation_spread``, the translations' mean distance from their batch mean
        per target slot over that mean's norm, is then near 0; logged for batches of 2 clips or more)."""
        depth = out["mono_depth"][0].detach()
        rendered = out["source"][0]["depth"].detach()
        T = out["T_s2t"].detach()
        R, t = T[..., :3, :3], T[..., :3, 3]  # (B, M, 3, 3), (B, M, 3)
        net = self.model
        stats = {
            "stats/mono_disp_mean": (1.0 / depth).mean(),
            "stats/rendered_disp_mean": (1.0 / rendered.clamp_min(1e-3)).mean(),
            "stats/mono_at_limits": ((depth < net.min_depth * 1.05) | (depth > net.max_depth * 0.95)).float().mean(),
            "stats/translation_norm": t.norm(dim=-1).mean(),
            "stats/rotation_deg": angle_error_mat(R, torch.eye(3, device=R.device, dtype=R.dtype).expand_as(R)).mean(),
        }
        if t.shape[0] > 1:  # one clip is its own mean
            mean_t = t.mean(dim=0, keepdim=True)
            spread = (t - mean_t).norm(dim=-1).mean(dim=0) / mean_t.norm(dim=-1).clamp_min(1e-12)
            stats["stats/translation_spread"] = spread.mean()
        return stats

    def _finite_on_all_ranks(self, value: torch.Tensor) -> bool:
        """Whether ``value`` is finite on every process, so that all of them skip the same steps."""
        finite = bool(torch.isfinite(value))
        return self.trainer.strategy.reduce_boolean_decision(finite, all=True) if self._trainer is not None else finite

    def _bad_step(self, what: str) -> None:
        """Count a skipped step, say which batch caused it, stop after ``max_bad_steps`` in a row."""
        self.bad_steps += 1
        self.skipped_steps += 1
        self.print(
            f"non-finite {what} at step {self.global_step}: batch {self._batch_frames}; "
            f"step skipped ({self.bad_steps} in a row, {self.skipped_steps} in all)"
        )
        self.log("train/skipped_steps", float(self.skipped_steps))
        if self.bad_steps >= self.hparams.max_bad_steps:
            callback = self._trainer.checkpoint_callback if self._trainer is not None else None
            last = getattr(callback, "last_model_path", "") or "none saved yet"
            raise FloatingPointError(
                f"{self.bad_steps} consecutive non-finite steps (last at step {self.global_step}, batch "
                f"{self._batch_frames}); stopping. They applied no update, so the parameters of the last "
                f"checkpoint ({last}) are from before the problem."
            )

    def on_after_backward(self):
        """Drop non-finite gradients (set to None, so the optimizer leaves parameters and moments alone).

        Under 16-bit mixed precision the gradient scaler already skips steps with inf/NaN gradients
        and lowers its scale; this check would keep it from doing so.
        """
        if self._trainer is not None and getattr(self.trainer.precision_plugin, "scaler", None) is not None:
            self.bad_steps = 0  # the loss was finite (a non-finite one is skipped before backward)
            return
        params = [p for p in self.parameters() if p.grad is not None]
        if params and not torch.isfinite(torch.stack([p.grad.norm() for p in params])).all():
            for p in params:
                p.grad = None
            self._bad_step("gradient")
        else:
            self.bad_steps = 0

    # -- validation ----------------------------------------------------------------------------
    def validation_step(self, batch: dict, batch_idx: int):
        out = self.model(batch)
        terms = self.objective(batch, out)
        rendered = out["target"][0]["rgb"].clamp(0, 1)
        targets = batch["images"][:, out["target_index"]].flatten(0, 1)
        copy = batch["images"][:, out["source_index"]].repeat_interleave(len(out["target_index"]), 0)
        self.val_psnr(rendered, targets)
        self.val_psnr_copy(copy, targets)
        self.val_loss(terms["total"], weight=batch["images"].shape[0])  # a short last batch weighs less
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

    def configure_gradient_clipping(self, optimizer, gradient_clip_val=None, gradient_clip_algorithm=None):
        """Lightning's clipping (``trainer.gradient_clip_val``), also under ``bf16-mixed`` with a fused
        optimizer (``optim.optimizer.fused``). Lightning's mixed-precision plugin refuses to clip for an
        optimizer that unscales gradients itself, which matters for fp16's gradient scaler; bf16 has
        none, so its gradients are clipped as in float32. (``16-mixed`` with a fused optimizer and
        clipping is refused by ``mononerf.config.validate``.)"""
        plugin = self.trainer.precision_plugin
        if gradient_clip_val and isinstance(plugin, MixedPrecision) and plugin.scaler is None:
            Precision.clip_gradients(plugin, optimizer, gradient_clip_val, gradient_clip_algorithm or "norm")
            return
        self.clip_gradients(optimizer, gradient_clip_val, gradient_clip_algorithm)
