"""Reading a video, a folder of images or one image, subsampled and brought to the working resolution.

Videos (mp4, mov, avi, mkv, webm, m4v) are decoded with imageio's ffmpeg plugin and subsampled to
``fps``: a frame is kept when it is the first at or after the next multiple of ``1 / fps`` seconds.
A folder of images is read in name order (numbers inside names compared by value) and has no frame
rate of its own: ``input_fps`` gives it one, otherwise every image is kept. ``max_frames`` then keeps
the first frames only, so the spacing between kept frames stays the same.
"""

import logging
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator

import imageio.v3 as iio
import numpy as np
import torch

from datamodules.errors import FrameReadError
from datamodules.image_io import read_rgb
from datamodules.transforms import Box, crop_box, fit_image
from mononerf.predict.errors import PredictError
from mononerf.predict.inference import Track, no_bar

log = logging.getLogger(__name__)

VIDEO_EXTENSIONS = (".mp4", ".mov", ".avi", ".mkv", ".webm", ".m4v")
IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".ppm", ".pgm")


@dataclass
class Frames:
    """Kept frames at the working resolution.

    images: (N, 3, H, W) float32 in [0, 1]; names: file-name stems of the outputs; timestamps: (N,)
    float64 seconds; kind: "video", "folder" or "image"; source_hw: the input resolution; box: the
    region of the input frame that was resized (all of it unless ``resize="crop"``).
    """

    images: torch.Tensor
    names: list[str]
    timestamps: torch.Tensor
    kind: str
    source_hw: tuple[int, int]
    box: Box


def keep_at_rate(frames: Iterable, source_fps: float, fps: float | None) -> Iterator[tuple[int, object]]:
    """(index, frame) of the frames kept when going from ``source_fps`` down to ``fps`` (all if None)."""
    next_time = 0.0
    for index, frame in enumerate(frames):
        time = index / source_fps
        if fps is None or fps >= source_fps or time >= next_time - 1e-9:
            yield index, frame
            if fps is not None:
                while next_time <= time + 1e-9:
                    next_time += 1.0 / fps


def natural_key(path: Path) -> list:
    """Sort key comparing the digit runs of a file name by value."""
    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", path.name)]


def image_files(folder: Path) -> list[Path]:
    """The images of ``folder`` in natural name order; two images with one stem (which names their
    outputs) raise ``PredictError``."""
    files = sorted((p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS), key=natural_key)
    first_of: dict[str, Path] = {}
    for p in files:
        if p.stem in first_of:
            raise PredictError(f"input={folder}: {first_of[p.stem].name} and {p.name} share the name {p.stem}, "
                               f"which names their outputs; keep one of them")
        first_of[p.stem] = p
    return files


def read_image(path: Path, folder: Path | None = None) -> np.ndarray:
    """RGB pixels of one image; the error names the folder it was read from, if any."""
    try:
        return read_rgb(path)
    except FrameReadError as err:
        raise PredictError(f"input={folder}: {err}" if folder is not None else f"input: {err}") from None


def video_frames(path: Path) -> tuple[float, Iterator[np.ndarray]]:
    """Frame rate and a frame iterator of a video; unreadable files raise ``PredictError``."""
    if path.stat().st_size == 0:
        raise PredictError(f"input={path}: the file is empty")
    try:
        meta = iio.immeta(path, plugin="FFMPEG")
    except Exception as err:  # imageio / ffmpeg report broken files with several exception types
        raise PredictError(f"input={path}: cannot read the video ({first_sentence(err)})") from None
    fps = float(meta.get("fps") or 0.0)
    if not np.isfinite(fps) or fps <= 0:
        raise PredictError(f"input={path}: the video reports no frame rate")
    duration = float(meta.get("duration") or 0.0)
    return fps, decoded(path, round(duration * fps) if np.isfinite(duration) else 0)


def decoded(path: Path, expected: int) -> Iterator[np.ndarray]:
    """The frames of a video; a decoding failure raises ``PredictError``, and a video that ends
    well before the ``expected`` frame count of its header (a truncated file) is logged."""
    count = 0
    try:
        for count, frame in enumerate(iio.imiter(path, plugin="FFMPEG"), 1):
            yield frame
    except Exception as err:
        raise PredictError(f"input={path}: cannot decode the video ({first_sentence(err)})") from None
    if count < 0.9 * expected - 1:
        log.warning("input=%s: the video ended after %d frames, its header gives about %d: the file may be truncated",
                    path, count, expected)


def first_sentence(err: Exception) -> str:
    """The first sentence of the first line of an error message (ffmpeg's run on with advice)."""
    lines = str(err).strip().splitlines()
    return lines[0].split(". ")[0].rstrip(".") if lines else type(err).__name__


def read_frames(
    path: str | Path,
    size: tuple[int, int],
    resize: str = "squash",
    fps: float | None = 10.0,
    max_frames: int | None = None,
    input_fps: float | None = None,
    track: Track = no_bar,
) -> Frames:
    """Read ``path`` (video, image folder or image) as :class:`Frames` at the working ``size`` (H, W)."""
    path = Path(path)
    if not path.exists():
        raise PredictError(f"input={path}: no such file or folder")
    if path.is_dir():
        files = image_files(path)
        if not files:
            raise PredictError(f"input={path}: the folder holds no images ({', '.join(IMAGE_EXTENSIONS)})")
        kind, rate = "folder", float(input_fps or fps or 1.0)
        source = ((p.stem, lambda p=p: read_image(p, path)) for p in files)
    elif path.suffix.lower() in VIDEO_EXTENSIONS:
        kind, (rate, frames) = "video", video_frames(path)
        source = ((f"frame{i:06d}", lambda f=f: f) for i, f in enumerate(frames))
    elif path.suffix.lower() in IMAGE_EXTENSIONS:
        kind, rate = "image", 1.0
        source = iter([(path.stem, lambda: read_image(path))])
    else:
        raise PredictError(f"input={path}: not a video ({', '.join(VIDEO_EXTENSIONS)}), "
                           f"image ({', '.join(IMAGE_EXTENSIONS)}) or folder of images")
    images, names, stamps, source_hw = [], [], [], None
    for index, (name, load) in track(keep_at_rate(source, rate, fps if kind != "image" else None), "reading", None):
        if max_frames is not None and len(images) >= max_frames:
            break
        pixels = load()
        if source_hw is None:
            source_hw = pixels.shape[:2]
        elif pixels.shape[:2] != source_hw:
            raise PredictError(f"input={path}: {name} is {pixels.shape[0]}x{pixels.shape[1]}, "
                               f"the first frame {source_hw[0]}x{source_hw[1]}; frames must share one size")
        images.append(fit_image(np.ascontiguousarray(pixels[..., :3]), crop_box(*source_hw, size, resize), size))
        names.append(name)
        stamps.append(index / rate)
    if not images:
        raise PredictError(f"input={path}: the video has no frames")
    return Frames(
        images=torch.stack(images),
        names=names,
        timestamps=torch.tensor(stamps, dtype=torch.float64),
        kind=kind,
        source_hw=tuple(source_hw),
        box=crop_box(*source_hw, size, resize),
    )
