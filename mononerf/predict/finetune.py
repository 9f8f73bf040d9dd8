"""Test-time adaptation: a few steps of the training objective on 3-frame clips of the input video.

The loss is the checkpoint's own ``MonoNeRFObjective`` (its weights and calibration setting), the
optimiser Adam, and gradients are clipped to norm 10 as in training. Batch-norm layers keep their
trained statistics (a clip batch is too small and too uniform to re-estimate them); planes are
sampled stratified as in training. Steps with a non-finite loss are skipped.

A plain loop rather than a ``Trainer``: a few steps on clips already in memory, with nothing to
log, checkpoint or validate, and the model is wanted back in place for the predictions after them.
"""

import torch

from mononerf.lit.module import MonoNeRFModule
from mononerf.predict.inference import Track, clip_batch, device_of, no_bar

GRADIENT_CLIP = 10.0


def freeze_batch_norm(model: torch.nn.Module) -> None:
    for layer in model.modules():
        if isinstance(layer, torch.nn.modules.batchnorm._BatchNorm):
            layer.eval()


def finetune(
    module: MonoNeRFModule,
    images: torch.Tensor,
    K: torch.Tensor,
    clips: list[tuple[int, int, int]],
    steps: int,
    lr: float,
    batch_size: int = 2,
    seed: int = 0,
    track: Track = no_bar,
) -> list[float]:
    """Adapt ``module.model`` in place; returns the loss of every step taken (eval mode afterwards)."""
    model, device = module.model, device_of(module.model)
    optimizer = torch.optim.Adam(model.parameters(), lr=lr)
    generator = torch.Generator().manual_seed(seed)
    model.train()
    freeze_batch_norm(model)
    losses = []
    for _ in track(range(steps), "fine-tuning", steps):
        pick = torch.randperm(len(clips), generator=generator)[:batch_size].tolist()
        batch = clip_batch(images, K, [clips[i] for i in pick], device)
        loss = module.objective(batch, model(batch))["total"]
        optimizer.zero_grad(set_to_none=True)
        if not torch.isfinite(loss):
            continue
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), GRADIENT_CLIP)
        optimizer.step()
        losses.append(loss.item())
    model.eval()
    return losses
