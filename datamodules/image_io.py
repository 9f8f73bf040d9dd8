"""Reading colour frames and 16-bit depth maps with OpenCV."""

from pathlib import Path

import cv2
import numpy as np

from datamodules.errors import FrameReadError


def _imread(path: str | Path, flags: int) -> np.ndarray:
    try:
        array = cv2.imread(str(path), flags)
    except cv2.error as err:
        raise FrameReadError(f"cannot decode {path}: {err}") from None
    if array is None:
        raise FrameReadError(f"cannot read {path}: missing, unreadable or not an image")
    return array


def read_rgb(path: str | Path) -> np.ndarray:
    """Colour image as (H, W, 3) uint8, RGB channel order (grey and alpha are converted)."""
    return cv2.cvtColor(_imread(path, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def read_depth(path: str | Path, units_per_metre: float) -> np.ndarray:
    """Single-channel uint16 depth image as (H, W) float32 metres; 0 stays 0 (invalid)."""
    raw = _imread(path, cv2.IMREAD_UNCHANGED)
    if raw.ndim != 2 or raw.dtype != np.uint16:
        raise FrameReadError(
            f"{path}: expected a single-channel 16-bit depth image, got {raw.dtype} {raw.shape}"
        )
    return raw.astype(np.float32) / np.float32(units_per_metre)
