"""Training callbacks."""

from pathlib import Path

import lightning.pytorch as pl
import numpy as np
import torch
from kornia.enhance import normalize_min_max
from lightning.fabric.utilities.seed import _collect_rng_states, _set_rng_states
from lightning.pytorch.utilities import rank_zero_info
from lightning.pytorch.utilities.exceptions import SIGTERMException
from torchvision.utils import save_image


def disparity_to_image(disp: torch.Tensor) -> torch.Tensor:
    """Min-max normalise (B,1,H,W) disparity per image and repeat to 3 channels for a grid."""
    return normalize_min_max(disp.float()).expand(-1, 3, -1, -1)


class ImageGridLogger(pl.Callback):
    """Saves ``images/step_XXXXXXX.png`` in the run folder every ``every_n_steps`` training steps.

    Rows are batch items; columns: source, first target, rendered target, monocular disparity
    1/D_s, rendered source disparity 1/D̂_s.
    """

    def __init__(self, every_n_steps: int = 200, max_items: int = 4):
        self.every_n_steps, self.max_items = every_n_steps, max_items

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx):
        step = trainer.global_step
        out = getattr(pl_module, "_last_outputs", None)
        if out is None or step % self.every_n_steps != 0 or not trainer.is_global_zero:
            return
        n = min(self.max_items, batch["images"].shape[0])
        M = len(out["target_index"])
        source = batch["images"][:n, out["source_index"]]
        target = batch["images"][:n, int(out["target_index"][0])]
        rendered = out["target"][0]["rgb"].detach()[::M][:n].clamp(0, 1)
        mono = disparity_to_image(out["mono_disp"][0].detach()[:n])
        rend = disparity_to_image(1.0 / out["source"][0]["depth"].detach()[:n].clamp_min(1e-3))
        grid = torch.stack([source, target, rendered, mono, rend], dim=1).flatten(0, 1)
        path = Path(trainer.default_root_dir) / "images" / f"step_{step:07d}.png"
        path.parent.mkdir(parents=True, exist_ok=True)
        save_image(grid.float().cpu(), path, nrow=5)


class PreemptionCheckpoint(pl.Callback):
    """On SIGTERM (cluster pre-emption, ``kill``) saves ``last.ckpt`` before the run exits, so that
    ``ckpt_path=last`` continues from the last completed step.

    Lightning turns SIGTERM into ``SIGTERMException`` between two batches; the checkpoint is written
    only if this process completed a training step (never over a resumable ``last.ckpt`` with an
    unrestored state).
    """

    def __init__(self):
        self.stepped = False

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx):
        self.stepped = True

    def on_exception(self, trainer, pl_module, exception):
        checkpoint = trainer.checkpoint_callback
        if not isinstance(exception, SIGTERMException) or not self.stepped or checkpoint is None:
            return
        path = Path(checkpoint.dirpath) / f"{checkpoint.CHECKPOINT_NAME_LAST}{checkpoint.FILE_EXTENSION}"
        trainer.save_checkpoint(path)
        rank_zero_info(f"SIGTERM: saved {path} at step {trainer.global_step}; resume with ckpt_path=last")


class FinalCheckpoint(pl.Callback):
    """Saves ``last.ckpt`` when training ends, unless the periodic checkpoint callback has just saved
    that step: with ``every_n_train_steps`` it saves nothing at the end of training, and the
    evaluation after training (and a later resume) would otherwise read a state up to
    ``every_n_train_steps − 1`` steps old."""

    def on_train_end(self, trainer, pl_module):
        checkpoint = trainer.checkpoint_callback
        if checkpoint is None or trainer.global_step == 0:
            return
        if getattr(checkpoint, "_last_global_step_saved", None) == trainer.global_step:
            return
        trainer.save_checkpoint(Path(checkpoint.dirpath) / f"{checkpoint.CHECKPOINT_NAME_LAST}{checkpoint.FILE_EXTENSION}")


class RNGStateCheckpoint(pl.Callback):
    """Makes a resumed run draw the same random numbers as an uninterrupted one.

    Checkpoints carry the torch (CPU and CUDA), NumPy and Python RNG states, restored when training
    starts. The state after each training batch is kept and put back when a validation ends, so
    validation (its loader draws a seed before ``on_validation_start``) does not move the training
    stream (stratified planes, auto-masking noise) whether or not it is repeated after a resume.
    """

    def __init__(self):
        self._loaded = None
        self._outside_validation = None

    def state_dict(self) -> dict:
        # NumPy's key array as a tensor: checkpoints then load with torch.load(weights_only=True), as read_checkpoint does
        state = _collect_rng_states()
        kind, keys, *rest = state["numpy"]
        return {**state, "numpy": (kind, torch.from_numpy(keys.astype(np.int64)), *rest)}

    def load_state_dict(self, state_dict: dict) -> None:
        kind, keys, *rest = state_dict["numpy"]
        self._loaded = {**state_dict, "numpy": (kind, np.asarray(keys, dtype=np.uint32), *rest)}

    def on_train_start(self, trainer, pl_module):
        if self._loaded is not None:
            _set_rng_states(self._loaded)
            self._loaded = None

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx):
        self._outside_validation = _collect_rng_states()  # before a validation after this batch starts

    def on_validation_start(self, trainer, pl_module):
        if self._outside_validation is None:  # the sanity check, before any training batch
            self._outside_validation = _collect_rng_states()

    def on_validation_end(self, trainer, pl_module):
        _set_rng_states(self._outside_validation)
        self._outside_validation = None
