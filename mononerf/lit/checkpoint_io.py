"""Checkpoint files written atomically on any local file system.

Lightning's own save writes through an fsspec transaction whose temporary file lives in the
system temp folder; when that is another file system than the run folder (a local /tmp and a
network output folder, as on most clusters), the final move is a copy into the target, and a
job killed during it leaves a truncated ``last.ckpt``. Here the temporary file sits next to the
target, so the rename is atomic. Remote URLs keep Lightning's behaviour.
"""

import io
from pathlib import Path
from typing import Any, Optional

import torch
from lightning.fabric.utilities.cloud_io import _is_local_file_protocol
from lightning.pytorch.plugins.io import TorchCheckpointIO

from mononerf.files import write_atomic


class AtomicCheckpointIO(TorchCheckpointIO):
    """``TorchCheckpointIO`` whose local saves are write-to-temporary-then-rename."""

    def save_checkpoint(self, checkpoint: dict[str, Any], path, storage_options: Optional[Any] = None) -> None:
        if not _is_local_file_protocol(path) or storage_options is not None:
            return super().save_checkpoint(checkpoint, path, storage_options)
        buffer = io.BytesIO()
        torch.save(checkpoint, buffer)
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        write_atomic(path, buffer.getvalue())
