"""Training callbacks."""

from pathlib import Path

import lightning.pytorch as pl
import torch
from torchvision.utils import save_image


def disparity_to_image(disp: torch.Tensor) -> torch.Tensor:
    """Min-max normalise (B,1,H,W) disparity per image and repeat to 3 channels for a grid."""
    flat = disp.flatten(1)
    lo, hi = flat.min(1).values[:, None, None, None], flat.max(1).values[:, None, None, None]
    return ((disp - lo) / (hi - lo).clamp_min(1e-8)).expand(-1, 3, -1, -1)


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
