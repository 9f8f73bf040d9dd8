"""NYU Depth v2 for depth evaluation (no poses: c2w is the identity).

Two sources are read:

* the labeled ``.mat`` (MATLAB v7.3 = HDF5, read with h5py). h5py sees MATLAB arrays transposed:
  ``images`` is (1449, 3, 640, 480) uint8 and ``depths`` (1449, 640, 480) float metres; frame i
  becomes an (480, 640, 3) image and a (480, 640) depth map. An optional ``splits.mat``
  (HDF5 or MATLAB v5) holds 1-based ``trainNdxs`` / ``testNdxs`` (795 / 654 frames).
* a folder of image + 16-bit depth PNG pairs: ``rgb/rgb_<id>.jpg`` (or .png) and
  ``depth/sync_depth_<id>.png`` (``depth_units`` per metre, 1000 = millimetres, 0 = invalid),
  with optional per-file intrinsics in ``test_annotations.json`` (``cam_in`` = fx, fy, cx, cy).

Frames without annotated intrinsics use the NYU colour camera's K (given at 640×480).
"""

import json
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from datamodules.errors import DataConfigError, format_error
from datamodules.image_io import read_rgb
from datamodules.sequence import FileSequence, Sequence

NYU_SIZE = (480, 640)  # height, width
NYU_PIXEL_INTRINSICS = (518.8579, 519.46961, 325.58245, 253.73617)  # fx, fy, cx, cy at 640×480


def _normalised(pixel_intrinsics, height: int, width: int) -> np.ndarray:
    fx, fy, cx, cy = pixel_intrinsics
    return np.array([fx / width, fy / height, cx / width, cy / height], dtype=np.float64)


def _still_frames(name: str, frame_ids: list[str], fps: float, intrinsics: np.ndarray) -> dict:
    count = len(frame_ids)
    return dict(
        name=name,
        frame_ids=frame_ids,
        timestamps=np.arange(count, dtype=np.float64) / fps,
        intrinsics=intrinsics,
        c2w=np.tile(np.eye(4), (count, 1, 1)),
    )


@dataclass(kw_only=True)
class NYUMatSequence(Sequence):
    """Frames of the labeled ``.mat``; ``indices`` are 0-based rows of its arrays.

    The HDF5 file is opened per read, so instances are safe to use in DataLoader workers.
    """

    mat_path: str
    indices: np.ndarray

    @property
    def has_depth(self) -> np.ndarray:
        return np.ones(len(self), dtype=bool)

    def read_image(self, index: int) -> np.ndarray:
        with h5py.File(self.mat_path, "r") as mat:
            return np.ascontiguousarray(mat["images"][self.indices[index]].transpose(2, 1, 0))

    def read_depth(self, index: int) -> np.ndarray:
        with h5py.File(self.mat_path, "r") as mat:
            return np.ascontiguousarray(mat["depths"][self.indices[index]].T, dtype=np.float32)


def _require_file(path: str | Path, expected: str):
    """FileNotFoundError naming ``path`` unless it is a file."""
    if not Path(path).is_file():
        raise FileNotFoundError(f"{path}: no such file (expected {expected})")


def _require_hdf5(path: str | Path, expected: str):
    """FileNotFoundError or DatasetFormatError naming ``path`` unless it is an HDF5 file."""
    _require_file(path, expected)
    if not h5py.is_hdf5(path):
        raise format_error(path, None, f"not an HDF5 file (expected {expected})")


def read_split_indices(path: str | Path, split: str) -> np.ndarray:
    """0-based frame indices of ``split`` ("train" or "test") from an NYU ``splits.mat``."""
    key = f"{split}Ndxs"
    _require_file(path, "the NYU splits.mat")
    if h5py.is_hdf5(path):
        with h5py.File(path, "r") as mat:
            values = mat[key][()] if key in mat else None
    else:
        from scipy.io import loadmat  # only MATLAB v5 files need SciPy
        from scipy.io.matlab import MatReadError

        try:
            values = loadmat(path).get(key)
        except (MatReadError, ValueError, TypeError, OSError) as err:
            raise format_error(path, None, f"not a MATLAB v5 or HDF5 file ({err})") from None
    if values is None:
        raise format_error(path, None, f"no {key} array (splits are 'train' and 'test')")
    return np.asarray(values, dtype=np.int64).reshape(-1) - 1


def load_mat(
    mat_path: str | Path, splits_path: str | Path | None, split: str, fps: float = 30.0
) -> NYUMatSequence:
    """The frames of ``split`` (all 1449 without a splits file) of the labeled ``.mat``."""
    _require_hdf5(mat_path, "the NYU labeled .mat (MATLAB v7.3) or a folder of PNG pairs")
    with h5py.File(mat_path, "r") as mat:
        for key in ("images", "depths"):
            if key not in mat:
                raise format_error(mat_path, None, f"no {key!r} array (expected the NYU labeled .mat)")
        count = mat["images"].shape[0]
        shapes = (mat["images"].shape, mat["depths"].shape)
    height, width = NYU_SIZE
    if shapes != ((count, 3, width, height), (count, width, height)):
        raise format_error(mat_path, None, f"unexpected shapes images {shapes[0]}, depths {shapes[1]}")
    indices = np.arange(count) if splits_path is None else read_split_indices(splits_path, split)
    if indices.size and (indices.min() < 0 or indices.max() >= count):
        raise format_error(splits_path, None, f"{split} indices outside 1..{count}")
    intrinsics = np.tile(_normalised(NYU_PIXEL_INTRINSICS, *NYU_SIZE), (len(indices), 1))
    frame_ids = [f"{index + 1:04d}" for index in indices]  # 1-based, as in the NYU toolbox
    return NYUMatSequence(
        **_still_frames(f"nyu_{split}", frame_ids, fps, intrinsics), mat_path=str(mat_path), indices=indices
    )


def load_png_folder(root: str | Path, depth_units: float = 1000.0, fps: float = 30.0) -> FileSequence:
    """Image + depth PNG pairs of ``root`` (``rgb/rgb_<id>.*``, ``depth/sync_depth_<id>.png``), with
    the ``cam_in`` of an optional ``test_annotations.json``; a ``depth_scale`` it gives must equal
    ``depth_units`` (``DataConfigError`` naming both otherwise)."""
    root = Path(root)
    images = sorted(
        path for path in (root / "rgb").glob("rgb_*") if path.suffix.lower() in (".jpg", ".jpeg", ".png")
    )
    if not images:
        raise FileNotFoundError(f"no rgb/rgb_<id>.jpg images under {root}")
    annotations, scales = {}, set()
    listing = root / "test_annotations.json"
    if listing.is_file():
        try:
            entries = json.loads(listing.read_text())["files"]
            annotations = {Path(entry["rgb"]).name: [float(v) for v in entry["cam_in"]] for entry in entries}
            if any(len(cam) != 4 for cam in annotations.values()):
                raise ValueError("a cam_in without 4 numbers")
            scales = {float(entry["depth_scale"]) for entry in entries if "depth_scale" in entry}
        except (ValueError, KeyError, TypeError) as err:
            raise format_error(listing, None, f"expected {{'files': [{{'rgb': ..., 'cam_in': [fx, fy, cx, cy]}}, ...]}} ({type(err).__name__}: {err})") from None
    if scales - {float(depth_units)}:
        raise DataConfigError(
            f"{listing} gives depth_scale {', '.join(f'{s:g}' for s in sorted(scales))} per metre for its depth PNGs, "
            f"data.depth_units is {depth_units:g}: set data.depth_units to the file's"
        )
    height, width = read_rgb(images[0]).shape[:2]
    default = _normalised(NYU_PIXEL_INTRINSICS, *NYU_SIZE)
    intrinsics = np.stack(
        [
            _normalised(annotations[p.name], height, width) if p.name in annotations else default
            for p in images
        ]
    )
    frame_ids = [path.stem.removeprefix("rgb_") for path in images]
    depth_paths = [root / "depth" / f"sync_depth_{frame_id}.png" for frame_id in frame_ids]
    return FileSequence(
        **_still_frames(root.name, frame_ids, fps, intrinsics),
        image_paths=[str(path) for path in images],
        depth_paths=[str(path) if path.is_file() else None for path in depth_paths],
        depth_units=depth_units,
    )
