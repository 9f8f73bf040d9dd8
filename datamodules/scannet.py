"""ScanNet scenes as exported by SensReader (also used for other RGB-D videos in that layout).

Layout of a scene folder ``<root>/<scene>/``::

    color/<i>.jpg                      colour frames (png accepted), i = original frame index
    depth/<i>.png                      uint16 depth, ``depth_units`` per metre (1000), 0 = invalid
    pose/<i>.txt                       4×4 camera-to-world, OpenCV axes
    intrinsic/intrinsic_color.txt      4×4 (or 3×3) pixel K of the colour frames

Any folder of the root with ``color/`` and ``pose/`` is a scene; other folders are ignored. A
split file lists one scene per line, or one frame per line as ``<scene>/color/<i>.jpg`` (P2Net's
ScanNet depth test list): then its scenes are the split, and the depth task scores only the
listed frames.
Frames are sorted by their index; files not named ``<int>.<ext>`` are ignored. Frames without a
pose file, with a malformed one, or whose pose holds inf/NaN (tracking failures) or is not rigid
are dropped with one ``DataWarning`` per scene and reason; a scene whose intrinsics are malformed
or non-positive, or none of whose first ``SIZE_PROBES`` frames can be read (they give the colour
resolution K is normalised by), is skipped with a ``DataWarning``; an unreadable frame of a kept
scene is handled when a clip reads it, like any corrupt frame. GT depth
is assumed registered to the colour frame with the same field of view (true of SensReader
exports), so it is cropped and resized like the colour frame. Timestamps are ``i / fps``.
"""

import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from datamodules.errors import DatasetFormatError, DataWarning, FrameReadError, format_error, read_text
from datamodules.image_io import read_rgb
from datamodules.sequence import FOV_RANGE_DEG, FileSequence, SplitReport, implausible_intrinsics, keep_valid_cameras, warn_dropped

COLOR_EXTENSIONS = (".jpg", ".jpeg", ".png")
SIZE_PROBES = 10  # frames tried in order for the colour resolution


def find_scenes(root: str | Path) -> list[str]:
    """Sorted names of the scene folders (those holding ``color/`` and ``pose/``) of ``root``."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"ScanNet root not found: {root}")
    return sorted(
        path.name for path in root.iterdir() if (path / "color").is_dir() and (path / "pose").is_dir()
    )


FRAME_LINE = re.compile(r"(?P<scene>[^/]+)/color/(?P<index>\d+)\.(?:jpg|jpeg|png)", re.IGNORECASE)


@dataclass(frozen=True)
class SplitFile:
    """A split file: its ``scenes`` in order of first mention and, for a file of frame lines,
    ``frames`` (scene → listed frame ids; ``None`` for a list of scenes)."""

    scenes: list[str]
    frames: dict[str, set[str]] | None


def read_split_file(path: str | Path) -> SplitFile:
    """One scene name per non-blank line, or one frame ``<scene>/color/<i>.jpg`` per line (the
    layout of P2Net's 533-frame ``scannet_test_depth.txt``); one file holds one kind of line."""
    entries = []
    for lineno, line in enumerate(read_text(path).splitlines(), start=1):
        line = line.strip()
        if not line:
            continue
        if "/" not in line:
            entries.append((line, None))
        elif match := FRAME_LINE.fullmatch(line):
            entries.append((match["scene"], str(int(match["index"]))))
        else:
            raise format_error(path, lineno, f"expected a scene name or <scene>/color/<index>.jpg, got {line!r}")
        if (entries[-1][1] is None) != (entries[0][1] is None):
            raise format_error(path, lineno, "scene names and frame lines mixed in one split file")
    scenes = list(dict.fromkeys(scene for scene, _ in entries))
    if not entries or entries[0][1] is None:
        return SplitFile(scenes, None)
    frames: dict[str, set[str]] = {}
    for scene, frame in entries:
        frames.setdefault(scene, set()).add(frame)
    return SplitFile(scenes, frames)


def read_matrix(path: str | Path, shapes: tuple[tuple[int, int], ...] = ((4, 4),)) -> np.ndarray:
    """Whitespace-separated matrix file as float64 (non-finite values are kept)."""
    try:
        values = np.array(read_text(path).split(), dtype=np.float64)
    except ValueError:
        raise format_error(path, None, "not a whitespace-separated matrix of numbers") from None
    for shape in shapes:
        if values.size == shape[0] * shape[1]:
            return values.reshape(shape)
    raise format_error(
        path, None, f"expected a matrix of shape {' or '.join(map(str, shapes))}, found {values.size} numbers"
    )


def _indexed_files(folder: Path, extensions: tuple[str, ...]) -> dict[int, Path]:
    files = {}
    for path in folder.iterdir() if folder.is_dir() else ():
        if path.suffix.lower() in extensions and path.stem.isdigit():
            files.setdefault(int(path.stem), path)
    return files


def _read_poses(scene_dir: Path, indices: list[int], report: SplitReport) -> tuple[list[int], list[np.ndarray]]:
    """The frames of ``indices`` with a readable 4×4 pose file, and their poses."""
    where = f"ScanNet scene {scene_dir}"
    kept, poses, dropped = [], [], {"without a pose file": [], "with a malformed pose file": []}
    for index in indices:
        pose_path = scene_dir / "pose" / f"{index}.txt"
        if not pose_path.is_file():
            dropped["without a pose file"].append(f"pose/{index}.txt")
            continue
        try:
            poses.append(read_matrix(pose_path))
        except DatasetFormatError:
            dropped["with a malformed pose file"].append(f"pose/{index}.txt")
            continue
        kept.append(index)
    for reason, files in dropped.items():
        if files:
            warn_dropped(where, reason, files, report)
    return kept, poses


def _colour_size(frames: list[Path]) -> tuple[int, int]:
    """(H, W) of the first readable of ``frames[:SIZE_PROBES]``; ``FrameReadError`` when none is."""
    problems = []
    for frame in frames[:SIZE_PROBES]:
        try:
            return read_rgb(frame).shape[:2]
        except FrameReadError as err:
            problems.append(err)
    last = problems[-1] if problems else "no frames"
    raise FrameReadError(f"none of its first {len(problems)} colour frames can be read ({last})")


def _normalised_intrinsics(scene_dir: Path, frames: list[Path]) -> np.ndarray:
    """(fx/W, fy/H, cx/W, cy/H) of the scene's colour camera, at the resolution of its first
    readable frame; raises ``DatasetFormatError`` (missing or malformed file, non-finite values,
    non-positive focal lengths, implausible at that resolution) or ``FrameReadError`` (``_colour_size``)."""
    path = scene_dir / "intrinsic" / "intrinsic_color.txt"
    if not path.is_file():
        raise format_error(path, None, "no such file")
    K = read_matrix(path, ((4, 4), (3, 3)))[:3, :3]
    if not np.isfinite(K).all():
        raise format_error(path, None, f"non-finite values in the intrinsics {K.tolist()}")
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        raise format_error(path, None, f"focal lengths must be positive, got fx={K[0, 0]}, fy={K[1, 1]}")
    height, width = _colour_size(frames)
    normalised = np.array([K[0, 0] / width, K[1, 1] / height, K[0, 2] / width, K[1, 2] / height])
    if implausible_intrinsics(normalised[None])[0]:
        raise format_error(path, None, f"fx={K[0, 0]:g} fy={K[1, 1]:g} cx={K[0, 2]:g} cy={K[1, 2]:g} px for the {width}x{height} "
                                       f"colour frames: principal point outside them, or a field of view outside "
                                       f"{FOV_RANGE_DEG[0]:g}..{FOV_RANGE_DEG[1]:g} deg (intrinsics of another resolution?)")
    return normalised


def load_scene(
    scene_dir: str | Path, report: SplitReport, depth_units: float = 1000.0, fps: float = 30.0
) -> FileSequence | None:
    """Index one scene folder; None (recorded in ``report``) when no frame has a valid pose or
    the scene's camera cannot be read."""
    scene_dir = Path(scene_dir)
    colors = _indexed_files(scene_dir / "color", COLOR_EXTENSIONS)
    depths = _indexed_files(scene_dir / "depth", (".png",))
    uncoloured = sorted(set(_indexed_files(scene_dir / "pose", (".txt",))) - set(colors))
    if uncoloured:  # exported frames missing on disk: the clips would bridge the gap
        warn_dropped(f"ScanNet scene {scene_dir}", "without a colour frame", [f"pose/{i}.txt" for i in uncoloured], report)
    indices, poses = _read_poses(scene_dir, sorted(colors), report)
    if indices:
        labels = [f"pose/{index}.txt" for index in indices]
        c2w = np.stack(poses)
        keep = keep_valid_cameras(f"ScanNet scene {scene_dir}", labels, None, c2w, report)
        indices, c2w = [i for i, k in zip(indices, keep) if k], c2w[keep]
    if not indices:
        report.skipped_sequences["without a frame with a valid pose"] += 1
        return None
    try:
        normalised = _normalised_intrinsics(scene_dir, [colors[index] for index in indices])
    except (DatasetFormatError, FrameReadError) as err:
        warnings.warn(f"ScanNet: skipping scene {scene_dir.name}: {err}", DataWarning, stacklevel=2)
        report.skipped_sequences["with an unreadable camera or first frames"] += 1
        return None
    return FileSequence(
        name=scene_dir.name,
        frame_ids=[str(index) for index in indices],
        timestamps=np.array(indices, dtype=np.float64) / fps,
        intrinsics=np.tile(normalised, (len(indices), 1)),
        c2w=c2w,
        image_paths=[str(colors[index]) for index in indices],
        depth_paths=[str(depths[index]) if index in depths else None for index in indices],
        depth_units=depth_units,
    )


def load_scenes(
    root: str | Path, names: list[str], report: SplitReport, depth_units: float, fps: float
) -> list[FileSequence]:
    """Index the named scenes of ``root``; a name without a scene folder raises."""
    root = Path(root)
    sequences = []
    for name in names:
        if not (root / name / "color").is_dir():
            raise FileNotFoundError(
                f"ScanNet scene {name!r} listed for {report.split} has no folder {root / name / 'color'}"
            )
        sequence = load_scene(root / name, report, depth_units, fps)
        if sequence is not None:
            sequences.append(sequence)
    return sequences
