"""Reading colour frames and 16-bit depth maps with OpenCV."""

from pathlib import Path

import cv2
import numpy as np

from datamodules.errors import FrameReadError

JPEG_START, JPEG_END = b"\xff\xd8", b"\xff\xd9"


def _check_jpeg_complete(head: bytes, tail: bytes, name) -> None:
    """Raise ``FrameReadError`` for a JPEG cut short (``head``: its first bytes, ``tail``: its last
    64): OpenCV decodes those without an error, filling the missing part with grey (and libjpeg
    prints a warning of its own, so this runs before decoding). A complete JPEG ends with the
    end-of-image marker (trailing zero padding allowed)."""
    if head[:2] == JPEG_START and not tail.rstrip(b"\0").endswith(JPEG_END):
        raise FrameReadError(f"{name}: truncated JPEG (no end-of-image marker)")


def _check_jpeg_file(path: str | Path) -> None:
    """``_check_jpeg_complete`` for a file; one that cannot be opened is left to the decoder's error."""
    try:
        with open(path, "rb") as f:
            head = f.read(2)
            f.seek(max(f.seek(0, 2) - 64, 0))
            tail = f.read()
    except OSError:
        return
    _check_jpeg_complete(head, tail, path)


def _imread(path: str | Path, flags: int) -> np.ndarray:
    _check_jpeg_file(path)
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


def decode_rgb(data: bytes | memoryview, name: str) -> np.ndarray:
    """``read_rgb`` for an encoded image held in memory, bytes or a memoryview (what LitData's
    reader hands over); ``name`` is used in errors."""
    _check_jpeg_complete(bytes(data[:2]), bytes(data[-64:]), name)
    array = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)
    if array is None:
        raise FrameReadError(f"cannot decode {name}: not an image")
    return cv2.cvtColor(array, cv2.COLOR_BGR2RGB)


def read_depth(path: str | Path, units_per_metre: float) -> np.ndarray:
    """Single-channel uint16 depth image as (H, W) float32 metres; 0 stays 0 (invalid)."""
    raw = _imread(path, cv2.IMREAD_UNCHANGED)
    if raw.ndim != 2 or raw.dtype != np.uint16:
        raise FrameReadError(
            f"{path}: expected a single-channel 16-bit depth image, got {raw.dtype} {raw.shape}"
        )
    return raw.astype(np.float32) / np.float32(units_per_metre)
