"""The camera of the input: given intrinsics, a RealEstate10K camera file, or a field-of-view guess.

Intrinsics are kept normalised as in RealEstate10K, ``(fx/W, fy/H, cx/W, cy/H)`` at the input
resolution, and turned into pixel ``K`` at the working resolution by the data layer's rule
(``datamodules.transforms.pixel_intrinsics``), so crops and resizes follow docs/conventions.md.
"""

import math
from pathlib import Path

import numpy as np
import torch

from datamodules.re10k import FIELDS_PER_LINE
from datamodules.sequence import FOV_RANGE_DEG
from datamodules.transforms import Box, pixel_intrinsics
from mononerf.predict.errors import PredictError



def parse_intrinsics(value, source_hw: tuple[int, int]) -> np.ndarray:
    """Normalised intrinsics from ``fx,fy,cx,cy``: pixels at the input resolution, or already
    normalised (fx, cx by the width, fy, cy by the height) when all four are below 2."""
    parts = value.replace(",", " ").split() if isinstance(value, str) else value
    try:
        numbers = np.array([float(v) for v in parts], dtype=np.float64)
    except (TypeError, ValueError):
        numbers = np.array([])
    if numbers.shape != (4,) or not np.all(np.isfinite(numbers)) or numbers[0] <= 0 or numbers[1] <= 0:
        raise PredictError(f"intrinsics={value}: expected four numbers fx,fy,cx,cy with fx, fy > 0")
    if np.all(numbers < 2):
        return numbers
    height, width = source_hw
    return numbers / np.array([width, height, width, height], dtype=np.float64)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def camera_file_intrinsics(path: str | Path) -> np.ndarray:
    """Normalised intrinsics of the first camera line (of ``FIELDS_PER_LINE`` fields) of a
    RealEstate10K camera file (or of a file holding camera lines only); a line of numbers only with
    another count is refused, not passed over."""
    path = Path(path)
    if path.is_dir():
        raise PredictError(f"camera_file={path}: is a folder, not a RealEstate10K camera file")
    if not path.is_file():
        raise PredictError(f"camera_file={path}: no such file")
    try:
        lines = path.read_text().splitlines()
    except UnicodeDecodeError:
        raise PredictError(f"camera_file={path}: not a text file") from None
    for number, line in enumerate(lines, 1):
        fields = line.split()
        if not fields or not _is_number(fields[0]):  # blank, or the video URL of the first line
            continue
        if len(fields) != FIELDS_PER_LINE:
            if all(map(_is_number, fields)):
                raise PredictError(f"camera_file={path}:{number}: a camera line has {FIELDS_PER_LINE} numbers "
                                   f"('timestamp fx fy cx cy 0 0' + 12 pose numbers), got {len(fields)}")
            continue  # text
        try:
            values = np.array([float(v) for v in fields[1:5]], dtype=np.float64)
        except ValueError:
            values = np.full(4, np.nan)
        if not np.all(np.isfinite(values)) or values[0] <= 0 or values[1] <= 0:
            raise PredictError(f"camera_file={path}:{number}: fx fy cx cy must be numbers with fx, fy > 0, "
                               f"got {' '.join(fields[1:5])}")
        return values
    raise PredictError(
        f"camera_file={path}: no RealEstate10K camera line "
        f"('timestamp fx fy cx cy 0 0' + 12 pose numbers, intrinsics normalised)"
    )


def fov_intrinsics(fov_deg: float, source_hw: tuple[int, int]) -> np.ndarray:
    """Normalised intrinsics of a camera with horizontal field of view ``fov_deg``, square pixels
    and the principal point at the image centre (``fov_deg`` checked by predict's options)."""
    height, width = source_hw
    fx = 0.5 / math.tan(math.radians(fov_deg) / 2)
    return np.array([fx, fx * width / height, 0.5, 0.5], dtype=np.float64)


def choose_intrinsics(
    intrinsics, camera_file, fov_deg: float, source_hw: tuple[int, int]
) -> tuple[np.ndarray, str]:
    """Normalised intrinsics and a line saying where they came from."""
    if intrinsics is not None and camera_file is not None:
        raise PredictError(f"intrinsics={intrinsics}, camera_file={camera_file}: give one of them, not both")
    if intrinsics is not None:
        norm, origin = parse_intrinsics(intrinsics, source_hw), "given intrinsics"
    elif camera_file is not None:
        norm, origin = camera_file_intrinsics(camera_file), f"camera file {camera_file}"
    else:
        norm = fov_intrinsics(float(fov_deg), source_hw)
        origin = f"guess from a {float(fov_deg):g} deg horizontal field of view"
    height, width = source_hw
    fx, fy, cx, cy = norm * np.array([width, height, width, height])
    if intrinsics is not None:
        check_plausible(f"intrinsics={intrinsics}", (fx, fy, cx, cy), source_hw,
                        "fx,fy,cx,cy in pixels at the input resolution, or all four normalised (below 2)")
    elif camera_file is not None:
        check_plausible(f"camera_file={camera_file}", (fx, fy, cx, cy), source_hw,
                        "normalised intrinsics: fx, cx divided by the width, fy, cy by the height")
    return norm, f"{origin}: fx={fx:.1f} fy={fy:.1f} cx={cx:.1f} cy={cy:.1f} px at {height}x{width}"


def check_plausible(where: str, pixels: tuple[float, float, float, float], source_hw: tuple[int, int], units: str) -> None:
    """``PredictError`` for pixel intrinsics no pinhole camera of this image has: the principal
    point outside the image, or a field of view outside ``FOV_RANGE_DEG`` (a unit mistake);
    ``units`` says what the values should have been."""
    fx, fy, cx, cy = pixels
    height, width = source_hw
    if not (0 <= cx <= width and 0 <= cy <= height):
        raise PredictError(f"{where}: the principal point cx={cx:.1f} cy={cy:.1f} px lies outside the "
                           f"{height}x{width} input image (expected {units})")
    low, high = FOV_RANGE_DEG
    for axis, focal, extent in (("horizontal", fx, width), ("vertical", fy, height)):
        fov = math.degrees(2 * math.atan(extent / (2 * focal)))
        if not low <= fov <= high:
            raise PredictError(f"{where}: a focal length of {focal:.1f} px gives a {fov:.2f} deg {axis} field of view "
                               f"of the {height}x{width} input, outside {low}..{high} deg (expected {units})")


def working_K(norm: np.ndarray, source_hw: tuple[int, int], box: Box, size: tuple[int, int]) -> torch.Tensor:
    """(3, 3) float32 pixel intrinsics at the working resolution ``size``."""
    return torch.from_numpy(pixel_intrinsics(norm, source_hw, box, size)).float()
