"""Checkpoint files: written atomically on any local file system, and read back with checks.

Lightning's own save writes through an fsspec transaction whose temporary file lives in the
system temp folder; when that is another file system than the run folder (a local /tmp and a
network output folder, as on most clusters), the final move is a copy into the target, and a
job killed during it leaves a truncated ``last.ckpt``. Here the temporary file sits next to the
target, so the rename is atomic. Remote URLs keep Lightning's behaviour.
"""

import pickle
from pathlib import Path
from typing import Any, Optional

import torch
from lightning.fabric.utilities.cloud_io import _is_local_file_protocol
from lightning.pytorch.plugins.io import TorchCheckpointIO

from mononerf.files import atomic_file
from mononerf.lit.module import MonoNeRFModule


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: the message is one line naming ``ckpt_path``."""


class AtomicCheckpointIO(TorchCheckpointIO):
    """``TorchCheckpointIO`` whose local saves are write-to-temporary-then-rename."""

    def save_checkpoint(self, checkpoint: dict[str, Any], path, storage_options: Optional[Any] = None) -> None:
        if not _is_local_file_protocol(path) or storage_options is not None:
            return super().save_checkpoint(checkpoint, path, storage_options)
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        with atomic_file(path) as f:  # straight into the file: through an in-memory buffer it took about twice as long
            torch.save(checkpoint, f)


def read_checkpoint(path: str | Path) -> dict:
    """The dict of a ``train.py`` checkpoint (tensors memory-mapped, on the CPU); ``CheckpointError``
    when the file is missing, unreadable, or not a ``MonoNeRFModule``'s (no hyper-parameters or
    weights)."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"ckpt_path={path}: no such checkpoint file")
    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=True, mmap=True)  # no arbitrary unpickling
    except pickle.UnpicklingError:
        raise CheckpointError(f"ckpt_path={path}: holds objects other than tensors and plain values, "
                              "which are not loaded (not a train.py checkpoint)") from None
    except Exception as err:  # torch reports truncated or foreign files with several exception types
        raise CheckpointError(f"ckpt_path={path}: not a readable checkpoint ({type(err).__name__})") from None
    hparams = checkpoint.get("hyper_parameters") if isinstance(checkpoint, dict) else None
    if not isinstance(hparams, dict) or "net" not in hparams or "state_dict" not in checkpoint:
        raise CheckpointError(f"ckpt_path={path}: not a MonoNeRFModule checkpoint (no model hyper-parameters)")
    return checkpoint


def load_module(path: str | Path, device: torch.device):
    """The ``MonoNeRFModule`` of a ``train.py`` checkpoint (eval mode, on ``device``) and the raw
    checkpoint dict; ``CheckpointError`` as ``read_checkpoint``, or when it holds weights that do
    not fit the model its hyper-parameters describe."""
    checkpoint = read_checkpoint(path)
    hparams = checkpoint["hyper_parameters"]
    try:
        module = MonoNeRFModule(**hparams)
        module.load_state_dict(checkpoint["state_dict"])
    except (TypeError, RuntimeError, ValueError, KeyError) as err:
        reason = " ".join(str(err).split())[:240] or type(err).__name__
        raise CheckpointError(f"ckpt_path={path}: incompatible with this model code ({reason})") from None
    return module.to(device).eval(), checkpoint
