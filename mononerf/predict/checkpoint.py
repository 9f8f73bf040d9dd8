"""Loading a ``MonoNeRFModule`` checkpoint with the working resolution it was trained at."""

from dataclasses import dataclass
from pathlib import Path

import torch

from mononerf.config import IMAGE_SIZE_RULE, valid_image_size
from mononerf.lit.checkpoint_io import CheckpointError, load_module
from mononerf.lit.module import MonoNeRFModule
from mononerf.predict.errors import PredictError


@dataclass
class Loaded:
    """The module (eval mode), its working (H, W), whether that came from the checkpoint, and the
    resize mode of its training data ("squash" or "crop")."""

    module: MonoNeRFModule
    size: tuple[int, int]
    size_from_checkpoint: bool
    resize: str


def working_size(value, where: str) -> tuple[int, int]:
    """(H, W) from a two-number value, a size the networks take (``valid_image_size``)."""
    try:
        height, width = (int(v) for v in value)
    except (TypeError, ValueError):
        raise PredictError(f"{where}: expected [H, W], got {value}") from None
    if not valid_image_size(height, width):
        raise PredictError(f"{where}: H and W must be {IMAGE_SIZE_RULE}, got {value}")
    return height, width


def load_checkpoint(path: str | Path, device: torch.device, size=None) -> Loaded:
    """Read a checkpoint of ``train.py``; the working size is ``size`` when given (as evaluation's
    ``image_size=``), else the ``image_size`` the checkpoint's data module stores."""
    try:
        module, checkpoint = load_module(path, device)
    except CheckpointError as err:
        raise PredictError(str(err)) from None
    data = checkpoint.get("datamodule_hyper_parameters") or {}
    if size is not None:
        working, from_checkpoint = working_size(size, f"size={size}"), False
    elif data.get("image_size") is not None:
        working, from_checkpoint = working_size(data["image_size"], f"ckpt_path={path} image_size"), True
    else:
        raise PredictError(f"ckpt_path={path}: the checkpoint stores no working resolution; pass size=[H,W]")
    return Loaded(module, working, from_checkpoint, str(data.get("resize", "squash")))
