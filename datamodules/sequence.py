"""In-memory index of one video: per-frame cameras and where to read each frame.

Every dataset reader produces ``Sequence`` objects; the clip samplers and ``ClipDataset``
only see this interface. ``keep_valid_cameras`` drops frames whose camera cannot be used.
"""

import warnings
from abc import ABC, abstractmethod
from collections import Counter
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from datamodules.errors import DataWarning
from datamodules.image_io import read_depth, read_rgb

RIGID_TOLERANCE = 1e-3  # max |RᵀR − I| and |bottom row − (0, 0, 0, 1)| of a usable pose
FOV_RANGE_DEG = (1.0, 170.0)  # fields of view a pinhole camera can have; outside them, a unit mistake
IMPLAUSIBLE = "with implausible intrinsics (principal point outside the image, or field of view outside 1..170 deg)"


def implausible_intrinsics(intrinsics: np.ndarray) -> np.ndarray:
    """(F,) mask of the rows of (F, 4) normalised intrinsics ``(fx/W, fy/H, cx/W, cy/H)`` that no
    pinhole camera of the image has: the principal point outside it, or a field of view outside
    ``FOV_RANGE_DEG`` (pixel values where normalised ones belong, or those of another resolution)."""
    widest, narrowest = (0.5 / np.tan(np.radians(fov) / 2) for fov in (FOV_RANGE_DEG[1], FOV_RANGE_DEG[0]))
    with np.errstate(invalid="ignore"):
        inside = ((intrinsics[:, 2:] >= 0) & (intrinsics[:, 2:] <= 1)).all(axis=1)
        focal = ((intrinsics[:, :2] >= widest) & (intrinsics[:, :2] <= narrowest)).all(axis=1)
    return ~(inside & focal)


@dataclass
class Sequence(ABC):
    """Frames of one video in temporal order.

    Attributes:
        name: sequence / scene name.
        frame_ids: (F,) frame file stems.
        timestamps: (F,) float64 seconds.
        intrinsics: (F, 4) float64 normalised (fx/W, fy/H, cx/W, cy/H) of the colour frames.
        c2w: (F, 4, 4) float64 camera-to-world, OpenCV axes (identity when unknown).
    """

    name: str
    frame_ids: list[str]
    timestamps: np.ndarray
    intrinsics: np.ndarray
    c2w: np.ndarray

    def __post_init__(self):
        count = len(self.frame_ids)
        if (
            self.timestamps.shape != (count,)
            or self.intrinsics.shape != (count, 4)
            or self.c2w.shape != (count, 4, 4)
        ):
            raise ValueError(f"sequence {self.name}: per-frame arrays disagree on the frame count")

    def __len__(self) -> int:
        return len(self.frame_ids)

    @property
    @abstractmethod
    def has_depth(self) -> np.ndarray:
        """(F,) bool: frames with a ground-truth depth map."""

    @abstractmethod
    def read_image(self, index: int) -> np.ndarray:
        """Frame ``index`` as (H, W, 3) uint8 RGB at its native resolution."""

    @abstractmethod
    def read_depth(self, index: int) -> np.ndarray:
        """GT depth of frame ``index`` as (h, w) float32 metres, 0 = invalid."""

    def depth_file(self, index: int) -> str:
        """Where the GT depth of frame ``index`` is read from, for messages."""
        return f"{self.name}/{self.frame_ids[index]}"


@dataclass(kw_only=True)
class FileSequence(Sequence):
    """A sequence whose frames are image files, with optional 16-bit depth files.

    Attributes:
        image_paths: (F,) colour image paths.
        depth_paths: (F,) depth image paths, None where a frame has no GT depth.
        depth_units: depth file value per metre (1000 for millimetres).
    """

    image_paths: list[str]
    depth_paths: list[str | None]
    depth_units: float = 1000.0

    def __post_init__(self):
        super().__post_init__()
        if len(self.image_paths) != len(self) or len(self.depth_paths) != len(self):
            raise ValueError(f"sequence {self.name}: file lists disagree on the frame count")

    @cached_property
    def has_depth(self) -> np.ndarray:
        return np.array([path is not None for path in self.depth_paths], dtype=bool)

    def read_image(self, index: int) -> np.ndarray:
        return read_rgb(self.image_paths[index])

    def read_depth(self, index: int) -> np.ndarray:
        path = self.depth_paths[index]
        if path is None:
            raise KeyError(f"sequence {self.name}: frame {self.frame_ids[index]} has no GT depth")
        return read_depth(path, self.depth_units)

    def depth_file(self, index: int) -> str:
        return str(self.depth_paths[index])


@dataclass
class SplitReport:
    """What indexing one split found, used and skipped (and why)."""

    split: str
    sequences: int = 0
    frames: int = 0
    samples: int = 0
    skipped_sequences: Counter = field(default_factory=Counter)
    skipped_frames: Counter = field(default_factory=Counter)
    notes: list[str] = field(default_factory=list)

    def __str__(self) -> str:
        parts = [f"{self.sequences} sequences, {self.frames} frames, {self.samples} samples"]
        for label, counter in (("sequences", self.skipped_sequences), ("frames", self.skipped_frames)):
            if counter:
                reasons = ", ".join(f"{count} {reason}" for reason, count in sorted(counter.items()))
                parts.append(f"skipped {label}: {reasons}")
        return "; ".join(parts + self.notes)


def camera_problems(intrinsics: np.ndarray | None, c2w: np.ndarray) -> dict[str, np.ndarray]:
    """(F,) masks of unusable cameras by reason, for (F, 4) normalised intrinsics (None: not
    checked) and (F, 4, 4) c2w.

    A pose is rigid when its rotation is orthonormal with determinant +1 and its bottom row is
    (0, 0, 0, 1), both to ``RIGID_TOLERANCE``; intrinsics must be plausible
    (``implausible_intrinsics``).
    """
    finite = np.isfinite(c2w).all(axis=(1, 2))
    pose = np.where(finite[:, None, None], c2w, np.eye(4))
    rot = pose[:, :3, :3]
    with np.errstate(all="ignore"):  # huge entries overflow to inf and fail the checks
        orthonormal = np.abs(rot @ np.swapaxes(rot, 1, 2) - np.eye(3)).max(axis=(1, 2)) <= RIGID_TOLERANCE
        bottom = np.abs(pose[:, 3] - (0.0, 0.0, 0.0, 1.0)).max(axis=1) <= RIGID_TOLERANCE
        rigid = orthonormal & bottom & (np.linalg.det(rot) > 0)
    problems = {"with a non-finite pose": ~finite, "with a non-rigid pose": finite & ~rigid}
    if intrinsics is not None:
        finite_intrinsics = np.isfinite(intrinsics).all(axis=1)
        problems["with non-finite intrinsics"] = ~finite_intrinsics
        positive = finite_intrinsics & (intrinsics[:, :2] > 0).all(axis=1)
        problems["with a non-positive focal length"] = finite_intrinsics & ~positive
        problems[IMPLAUSIBLE] = positive & implausible_intrinsics(intrinsics)
    return problems


def first_labels(labels: list[str], count: int = 5) -> str:
    """The first ``count`` labels, comma-separated, and ", ..." when there are more."""
    return ", ".join(labels[:count]) + (", ..." if len(labels) > count else "")


def warn_dropped(where: str, reason: str, labels: list[str], report: SplitReport) -> None:
    """One ``DataWarning`` "<where>: dropping N frames <reason> (<first labels>)", counted in ``report``."""
    warnings.warn(f"{where}: dropping {len(labels)} frames {reason} ({first_labels(labels)})", DataWarning, stacklevel=3)
    report.skipped_frames[reason] += len(labels)


def keep_valid_cameras(
    where: str, labels: list[str], intrinsics: np.ndarray | None, c2w: np.ndarray, report: SplitReport
) -> np.ndarray:
    """(F,) bool mask of the frames with a usable camera; the others are reported by reason,
    ``labels`` naming each frame's line or file."""
    keep = np.ones(len(labels), dtype=bool)
    for reason, bad in camera_problems(intrinsics, c2w).items():
        bad &= keep
        if bad.any():
            warn_dropped(where, reason, [labels[i] for i in np.flatnonzero(bad)], report)
            keep &= ~bad
    return keep
