"""Loading a ``MonoNeRFModule`` checkpoint with the working resolution it was trained at."""

from dataclasses import dataclass
from pathlib import Path

import torch

from mononerf.lit.module import MonoNeRFModule
from mononerf.predict.errors import PredictError

BACKBONE_STRIDE = 32


@dataclass
class Loaded:
    """The module (eval mode), its working (H, W), whether that came from the checkpoint, and the
    resize mode of its training data ("squash" or "crop")."""

    module: MonoNeRFModule
    size: tuple[int, int]
    size_from_checkpoint: bool
    resize: str


def working_size(value, where: str) -> tuple[int, int]:
    """(H, W) from a two-number value; both positive multiples of the backbone stride."""
    try:
        height, width = (int(v) for v in value)
    except (TypeError, ValueError):
        raise PredictError(f"{where}: expected [H, W], got {value}") from None
    if min(height, width) <= 0 or height % BACKBONE_STRIDE or width % BACKBONE_STRIDE:
        raise PredictError(f"{where}: H and W must be positive multiples of {BACKBONE_STRIDE}, got {value}")
    return height, width


def load_checkpoint(path: str | Path, device: torch.device, size=None) -> Loaded:
    """Read a checkpoint of ``train.py``; ``size`` is used when it stores no ``image_size``."""
    path = Path(path)
    if not path.is_file():
        raise PredictError(f"ckpt_path={path}: no such checkpoint file")
    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:  # torch reports truncated or foreign files with several exception types
        raise PredictError(f"ckpt_path={path}: not a readable checkpoint ({type(err).__name__})") from None
    hparams = checkpoint.get("hyper_parameters") if isinstance(checkpoint, dict) else None
    if not isinstance(hparams, dict) or "net" not in hparams or "state_dict" not in checkpoint:
        raise PredictError(f"ckpt_path={path}: not a MonoNeRFModule checkpoint (no model hyper-parameters)")
    try:
        module = MonoNeRFModule(**hparams)
        module.load_state_dict(checkpoint["state_dict"])
    except (TypeError, RuntimeError, ValueError, KeyError) as err:
        reason = " ".join(str(err).split())[:240] or type(err).__name__
        raise PredictError(f"ckpt_path={path}: incompatible with this model code ({reason})") from None
    data = checkpoint.get("datamodule_hyper_parameters") or {}
    if data.get("image_size") is not None:
        working, from_checkpoint = working_size(data["image_size"], f"ckpt_path={path} image_size"), True
    elif size is not None:
        working, from_checkpoint = working_size(size, f"size={size}"), False
    else:
        raise PredictError(f"ckpt_path={path}: the checkpoint stores no working resolution; pass size=[H,W]")
    return Loaded(module.to(device).eval(), working, from_checkpoint, str(data.get("resize", "squash")))
