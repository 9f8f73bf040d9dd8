"""RealEstate10K: camera files, frame folders, optional GT depth, NVS pair lists.

Layout (every root configurable)::

    <cameras_root>/<split>/<seq>.txt               default cameras_root = <root>
    <frames_root>/<split>/<seq>/<timestamp>.png    default frames_root  = <root>/frames (.jpg too)
    <depth_root>/<split>/<seq>/<timestamp>.png     default depth_root   = <root>/depth (uint16 mm)

Camera file: line 1 is the video URL; every further line is
``timestamp_us fx fy cx cy 0 0`` followed by the 12 numbers of the row-major 3×4
world-to-camera matrix (OpenCV axes); fx, cx are normalised by the image width, fy, cy by the
height. ``parse_camera_file`` raises ``DatasetFormatError`` naming the file and line of a
malformed camera file; ``load_sequence`` then skips the sequence with a ``DataWarning`` quoting it.
Frames with an unusable camera (non-finite values, non-positive focal length, non-rigid pose) and listed frames
missing on disk are dropped with one ``DataWarning`` per sequence and reason.
"""

import json
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from datamodules.errors import DatasetFormatError, DataWarning, format_error, read_text
from datamodules.sequence import FileSequence, SplitReport, keep_valid_cameras

FIELDS_PER_LINE = 19  # timestamp fx fy cx cy 0 0 + 12 numbers of the 3x4 world-to-camera matrix
IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg")


@dataclass(frozen=True)
class CameraFile:
    """Parsed camera file: ``timestamps_us`` (F,) int64, ``intrinsics`` (F, 4) float64
    normalised (fx, fy, cx, cy), ``w2c`` (F, 3, 4) float64 world-to-camera, ``lines`` (F,) the
    1-based line number of each camera in the file."""

    url: str
    timestamps_us: np.ndarray
    intrinsics: np.ndarray
    w2c: np.ndarray
    lines: np.ndarray


def parse_camera_file(path: str | Path) -> CameraFile:
    """Read a camera file; raise ``DatasetFormatError`` ("<path>:<line>: ...") if malformed.

    Blank lines are ignored. Each camera line must hold 19 numbers with an integer timestamp, and
    timestamps must increase strictly. Non-finite values are kept: the sequence reader drops those
    frames (``keep_valid_cameras``).
    """
    lines = read_text(path).splitlines()
    if not lines or not lines[0].strip():
        raise format_error(path, 1, "line 1 must hold the video URL")
    if len(lines[0].split()) == FIELDS_PER_LINE:
        raise format_error(path, 1, "line 1 must hold the video URL, found a camera line")
    timestamps, rows, numbers = [], [], []
    for lineno, text in enumerate(lines[1:], start=2):
        fields = text.split()
        if not fields:
            continue
        if len(fields) != FIELDS_PER_LINE:
            raise format_error(path, lineno, f"expected {FIELDS_PER_LINE} numbers, found {len(fields)}")
        try:
            timestamp = int(fields[0])
            values = [float(value) for value in fields[1:]]
        except ValueError:
            raise format_error(path, lineno, "expected an integer timestamp and 18 numbers") from None
        if timestamps and timestamp <= timestamps[-1]:
            raise format_error(path, lineno, f"timestamp {timestamp} does not increase")
        timestamps.append(timestamp)
        rows.append(values)
        numbers.append(lineno)
    if not rows:
        raise format_error(path, None, "no camera lines")
    table = np.array(rows, dtype=np.float64)
    return CameraFile(
        url=lines[0].strip(),
        timestamps_us=np.array(timestamps, dtype=np.int64),
        intrinsics=table[:, :4],
        w2c=table[:, 6:].reshape(-1, 3, 4),
        lines=np.array(numbers, dtype=np.int64),
    )


def write_camera_file(
    path: str | Path,
    url: str,
    timestamps_us: np.ndarray,
    intrinsics_norm: np.ndarray,
    w2c: np.ndarray,
) -> None:
    """Write a camera file (creating parent folders) that ``parse_camera_file`` reads back.

    Args:
        timestamps_us: (N,) strictly increasing integer microseconds.
        intrinsics_norm: (N, 4) normalised (fx/W, fy/H, cx/W, cy/H).
        w2c: (N, 3, 4) world-to-camera, OpenCV axes.
    """
    timestamps_us = np.asarray(timestamps_us)
    intrinsics_norm = np.asarray(intrinsics_norm, dtype=np.float64)
    w2c = np.asarray(w2c, dtype=np.float64)
    count = len(timestamps_us)
    if intrinsics_norm.shape != (count, 4) or w2c.shape != (count, 3, 4):
        raise ValueError("write_camera_file: expected timestamps (N,), intrinsics (N, 4), w2c (N, 3, 4)")
    if "\n" in url or not url.strip():
        raise ValueError("write_camera_file: url must be one non-empty line")
    if np.any(np.diff(timestamps_us.astype(np.int64)) <= 0):
        raise ValueError("write_camera_file: timestamps must increase strictly")
    lines = [url.strip()]
    for timestamp, intr, pose in zip(timestamps_us, intrinsics_norm, w2c, strict=True):
        numbers = [*intr, 0.0, 0.0, *pose.reshape(-1)]
        lines.append(f"{int(timestamp)} " + " ".join(f"{value:.9f}" for value in numbers))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")


def w2c_to_c2w(w2c: np.ndarray) -> np.ndarray:
    """(…, 3, 4) world-to-camera to (…, 4, 4) camera-to-world: ``[Rᵀ | −Rᵀt]``."""
    rot_t = np.swapaxes(w2c[..., :3, :3], -1, -2)
    c2w = np.zeros(w2c.shape[:-2] + (4, 4), dtype=np.float64)
    c2w[..., :3, :3] = rot_t
    c2w[..., :3, 3] = -(rot_t @ w2c[..., :3, 3:])[..., 0]
    c2w[..., 3, 3] = 1.0
    return c2w


@dataclass(frozen=True)
class Re10kLayout:
    """Where camera files, frames and GT depth live."""

    cameras_root: Path
    frames_root: Path
    depth_root: Path

    @classmethod
    def from_root(cls, root, frames_root=None, cameras_root=None, depth_root=None) -> "Re10kLayout":
        root = Path(root)
        return cls(
            cameras_root=Path(cameras_root) if cameras_root else root,
            frames_root=Path(frames_root) if frames_root else root / "frames",
            depth_root=Path(depth_root) if depth_root else root / "depth",
        )

    def has_split(self, split: str) -> bool:
        return (self.cameras_root / split).is_dir()

    def sequence_names(self, split: str) -> list[str]:
        """Sorted names of the camera files of ``split`` (hidden files, such as macOS's ``._*``, left out)."""
        folder = self.cameras_root / split
        if not folder.is_dir():
            raise FileNotFoundError(
                f"RealEstate10K split folder not found: {folder} (the layout: <root>/<split>/ with one camera .txt "
                f"per sequence, frames under <root>/frames/; `python -m datamodules.synthetic --out <root>` writes it)"
            )
        return sorted(path.stem for path in folder.glob("*.txt") if not path.name.startswith("."))


def _files_by_stem(folder: Path, extensions: tuple[str, ...]) -> dict[str, str]:
    """Map stem -> path for the files of ``folder`` with one of ``extensions``; when a stem has
    several, the extension listed first wins."""
    found: dict[str, str] = {}
    if folder.is_dir():
        by_extension = {ext: [] for ext in extensions}
        for name in os.listdir(folder):
            stem, ext = os.path.splitext(name)
            if ext.lower() in by_extension:
                by_extension[ext.lower()].append((stem, name))
        for ext in reversed(extensions):
            found.update((stem, str(folder / name)) for stem, name in by_extension[ext])
    return found


def load_sequence(
    layout: Re10kLayout, split: str, name: str, report: SplitReport, depth_units: float = 1000.0
) -> FileSequence | None:
    """Index one sequence (GT depth files holding ``depth_units`` per metre); None (recorded in
    ``report``) when its camera file is malformed or none of its frames with a usable camera is on disk."""
    camera_path = layout.cameras_root / split / f"{name}.txt"
    try:
        cameras = parse_camera_file(camera_path)
    except DatasetFormatError as err:
        warnings.warn(f"RealEstate10K: skipping sequence {split}/{name}: {err}", DataWarning, stacklevel=2)
        report.skipped_sequences["with a malformed camera file"] += 1
        return None
    frame_dir = layout.frames_root / split / name
    if not frame_dir.is_dir():
        report.skipped_sequences["without a frames folder"] += 1
        return None
    images = _files_by_stem(frame_dir, IMAGE_EXTENSIONS)
    depths = _files_by_stem(layout.depth_root / split / name, (".png",))
    listed = [str(ts) for ts in cameras.timestamps_us]
    c2w = w2c_to_c2w(cameras.w2c)
    lines = [f"line {n}" for n in cameras.lines]
    usable = keep_valid_cameras(f"RealEstate10K {camera_path}", lines, cameras.intrinsics, c2w, report)
    candidates = np.flatnonzero(usable)
    keep = [i for i in candidates if listed[i] in images]
    missing = len(candidates) - len(keep)
    if missing:
        warnings.warn(
            f"RealEstate10K {split}/{name}: {missing} of {len(candidates)} listed frames are not in "
            f"{frame_dir}; skipping them",
            DataWarning,
            stacklevel=2,
        )
        report.skipped_frames["listed but missing on disk"] += missing
    if not keep:
        report.skipped_sequences["without a usable frame on disk"] += 1
        return None
    frame_ids = [listed[i] for i in keep]
    return FileSequence(
        name=name,
        frame_ids=frame_ids,
        timestamps=cameras.timestamps_us[keep].astype(np.float64) / 1e6,
        intrinsics=cameras.intrinsics[keep],
        c2w=c2w[keep],
        image_paths=[images[frame_id] for frame_id in frame_ids],
        depth_paths=[depths.get(frame_id) for frame_id in frame_ids],
        depth_units=depth_units,
    )


def load_sequences(
    layout: Re10kLayout, split: str, names: list[str], report: SplitReport, depth_units: float = 1000.0
) -> list[FileSequence]:
    """Index the named sequences of ``split``, dropping those without frames on disk."""
    loaded = (load_sequence(layout, split, name, report, depth_units) for name in names)
    return [sequence for sequence in loaded if sequence is not None]


def read_pair_list(path: str | Path, target_key: str = "tgt_img_obj_5_frames") -> list[tuple[str, str, str]]:
    """(sequence, source frame id, target frame id) triples from an NVS pair list.

    Two formats are recognised by their first character: MINE-style JSON lines (one object per
    line with ``sequence_id``, ``src_img_obj.frame_ts`` and ``<target_key>.frame_ts``) and
    SynSin-style text (``sequence src_ts tgt_ts ...`` per line; further columns ignored).
    """
    text = read_text(path)
    pairs = []
    json_lines = text.lstrip().startswith("{")
    for lineno, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        try:
            if json_lines:
                entry = json.loads(line)
                pair = (entry["sequence_id"], entry["src_img_obj"]["frame_ts"], entry[target_key]["frame_ts"])
            else:
                pair = tuple(line.split()[:3])
                if len(pair) != 3:
                    raise ValueError
            sequence, source, target = str(pair[0]), int(pair[1]), int(pair[2])
        except (ValueError, KeyError, TypeError):
            expected = (
                f"sequence_id, src_img_obj.frame_ts, {target_key}.frame_ts"
                if json_lines
                else "sequence src_ts tgt_ts"
            )
            raise format_error(path, lineno, f"expected {expected}") from None
        pairs.append((sequence, str(source), str(target)))
    return pairs
