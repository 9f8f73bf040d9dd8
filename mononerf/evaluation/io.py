"""Files written and read by the evaluation: predictions, trajectories, images, results.

Layouts (``<dir>`` is the export / predictions folder):

- depth: ``<dir>/<sequence>/<frame_stem>.npy``, float32 (H, W) at GT resolution, model units;
- trajectories: ``<dir>/<sequence>.txt`` in TUM format, one line per frame
  ``timestamp tx ty tz qx qy qz qw`` (camera-to-world, timestamp in seconds);
- novel views: ``<dir>/<sequence>/<target_stem>.png``, 8-bit RGB at the working resolution.
"""

import json
import math
from pathlib import Path
from typing import Any, Optional

import imageio.v3 as iio
import numpy as np
import torch
from kornia.geometry.conversions import quaternion_to_rotation_matrix, rotation_matrix_to_quaternion

from mononerf.files import write_atomic

TIMESTAMP_TOLERANCE_S = 1e-4


class PredictionError(ValueError):
    """A saved prediction that cannot be scored: the message names the file and the problem."""


# -- depth ---------------------------------------------------------------------------------------
def depth_path(root: Path, sequence: str, frame: str) -> Path:
    return Path(root) / sequence / f"{frame}.npy"


def save_depth(root: Path, sequence: str, frame: str, depth: torch.Tensor) -> None:
    """Write a depth map (…, H, W) as float32 (H, W)."""
    path = depth_path(root, sequence, frame)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.save(path, depth.detach().reshape(depth.shape[-2:]).cpu().numpy().astype(np.float32))


def load_depth(root: Path, sequence: str, frame: str, gt_hw: tuple[int, int] | None = None) -> torch.Tensor:
    """Read a depth map as (1, 1, H, W) float32; ``PredictionError`` naming the file when it is
    missing, unreadable, not 2-D, negative or not finite anywhere (zeros are clamped to the
    protocol's minimum depth, as any depth below it), without a positive depth, or (given the GT's
    ``gt_hw``) of another aspect ratio than the GT."""
    path = depth_path(root, sequence, frame)
    if not path.is_file():
        raise PredictionError(f"no depth prediction for {sequence}/{frame}: {path}")
    try:
        depth = np.load(path)
    except (ValueError, OSError, EOFError) as err:
        raise PredictionError(f"{path}: not a readable .npy array ({type(err).__name__})") from None
    depth = depth.reshape(depth.shape[-2:]) if depth.ndim >= 2 and math.prod(depth.shape[:-2]) == 1 else depth
    if depth.ndim != 2 or not np.issubdtype(depth.dtype, np.number):
        raise PredictionError(f"{path}: expected a 2-D array of depths (H, W), got {depth.dtype} {depth.shape}")
    bad = int((~(np.isfinite(depth) & (depth >= 0))).sum())
    if bad or not (depth > 0).any():
        what = f"{bad} of {depth.size} depths are negative or not finite" if bad else "no depth is positive"
        raise PredictionError(f"{path}: {what}")
    if gt_hw is not None and abs(depth.shape[0] * gt_hw[1] - depth.shape[1] * gt_hw[0]) > 0.01 * depth.shape[1] * gt_hw[0]:
        raise PredictionError(
            f"{path}: prediction is {depth.shape[0]}x{depth.shape[1]}, GT {gt_hw[0]}x{gt_hw[1]}: another aspect ratio"
        )
    return torch.from_numpy(depth.astype(np.float32))[None, None]


# -- trajectories --------------------------------------------------------------------------------
def write_tum(path: Path, timestamps: torch.Tensor, c2w: torch.Tensor) -> None:
    """Write (N,) timestamps and (N, 4, 4) camera-to-world poses as a TUM trajectory file."""
    c2w = c2w.detach().double().cpu()
    quat_wxyz = rotation_matrix_to_quaternion(c2w[:, :3, :3].contiguous())
    stamps = timestamps.detach().double().cpu()[:, None]
    rows = torch.cat([stamps, c2w[:, :3, 3], quat_wxyz[:, 1:], quat_wxyz[:, :1]], 1)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(" ".join(f"{v:.17g}" for v in row) + "\n" for row in rows.tolist()))


def read_tum(path: Path) -> tuple[torch.Tensor, torch.Tensor]:
    """Read a TUM trajectory file: (N,) float64 timestamps and (N, 4, 4) float64 c2w poses;
    ``PredictionError`` naming the file (and line) when it is missing or a line is not 8 finite
    numbers with a non-zero quaternion."""
    path = Path(path)
    if not path.is_file():
        raise PredictionError(f"no trajectory prediction: {path}")
    values = []
    for number, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        try:
            row = [float(v) for v in line.split()]
        except ValueError:
            row = []
        if len(row) != 8 or not all(math.isfinite(v) for v in row) or not any(row[4:]):
            raise PredictionError(f"{path}:{number}: expected 'timestamp tx ty tz qx qy qz qw' (8 finite numbers), got {line.strip()!r}")
        values.append(row)
    if not values:
        raise PredictionError(f"{path}: no poses")
    rows = torch.tensor(values, dtype=torch.float64)
    quat_wxyz = torch.cat([rows[:, 7:8], rows[:, 4:7]], 1)
    quat_wxyz = quat_wxyz / quat_wxyz.norm(dim=1, keepdim=True)
    c2w = torch.eye(4, dtype=torch.float64).repeat(len(rows), 1, 1)
    c2w[:, :3, :3] = quaternion_to_rotation_matrix(quat_wxyz)
    c2w[:, :3, 3] = rows[:, 1:4]
    return rows[:, 0], c2w


def match_timestamps(
    query: torch.Tensor, reference: torch.Tensor, tolerance: float = TIMESTAMP_TOLERANCE_S, source: str = "the trajectory"
):
    """Index into ``reference`` of the nearest timestamp to each of ``query``; ``PredictionError``
    naming ``source`` when one is missing."""
    query, reference = query.double().cpu(), reference.double().cpu()
    gap, index = (query[:, None] - reference[None, :]).abs().min(dim=1)
    if (gap > tolerance).any():
        missing = query[gap > tolerance].tolist()
        raise PredictionError(
            f"{source}: no pose within {tolerance} s of timestamps {missing[:5]}{' ...' if len(missing) > 5 else ''}"
        )
    return index


# -- images --------------------------------------------------------------------------------------
def image_path(root: Path, sequence: str, frame: str) -> Path:
    return Path(root) / sequence / f"{frame}.png"


def save_image(path: Path, image: torch.Tensor) -> None:
    """Write a (3, H, W) image in [0, 1] as 8-bit PNG (rounded)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    pixels = (image.detach().clamp(0, 1) * 255).round().byte().permute(1, 2, 0).cpu().numpy()
    iio.imwrite(path, pixels)


def load_image(path: Path, hw: tuple[int, int] | None = None) -> torch.Tensor:
    """Read an 8-bit RGB(A) image as (3, H, W) float32 in [0, 1]; ``PredictionError`` naming the file
    when it is missing, unreadable, not 8-bit colour, or (given ``hw``) of another size."""
    if not Path(path).is_file():
        raise PredictionError(f"no rendered view: {path}")
    try:
        pixels = iio.imread(path)
    except Exception as err:  # imageio reports broken files with several exception types
        raise PredictionError(f"{path}: not a readable image ({type(err).__name__})") from None
    if pixels.dtype != np.uint8 or pixels.ndim != 3 or pixels.shape[2] not in (3, 4):
        raise PredictionError(f"{path}: expected an 8-bit RGB image, got {pixels.dtype} {pixels.shape}")
    if hw is not None and tuple(pixels.shape[:2]) != tuple(hw):
        raise PredictionError(
            f"{path}: view is {pixels.shape[0]}x{pixels.shape[1]}, the target {hw[0]}x{hw[1]} "
            f"(views exported at another working resolution: evaluate with data.image_size=[{pixels.shape[0]},{pixels.shape[1]}])"
        )
    return torch.from_numpy(np.ascontiguousarray(pixels[..., :3])).permute(2, 0, 1).float() / 255.0


# -- results -------------------------------------------------------------------------------------
def plain(value: Any) -> Any:
    """Tensors → Python numbers (recursively through dicts), for JSON."""
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if torch.is_tensor(value):
        return value.item() if value.numel() == 1 else value.tolist()
    return value


def cell(value: Any, missing: str = "n/a") -> str:
    """A markdown table cell: 4 decimals for finite floats, ``missing`` for None, others as ``str``."""
    if value is None:
        return missing
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return f"{value:.4f}" if isinstance(value, float) else str(value)


def results_table(metrics: dict, baseline: dict) -> str:
    """Markdown table: one row per metric, columns model and baseline."""
    lines = ["| metric | model | baseline |", "|---|---|---|"]
    for name, value in metrics.items():
        lines.append(f"| {name} | {cell(value)} | {cell(baseline.get(name)) if name in baseline else ''} |")
    for name, value in baseline.items():  # baselines without a model counterpart of the same name
        if name not in metrics:
            lines.append(f"| {name} |  | {cell(value)} |")
    return "\n".join(lines)


def write_results(out_dir: Path, metrics: dict, baseline: dict, meta: dict) -> str:
    """Write ``results.json`` (metric → value, ``baseline``, and ``meta``: task, checkpoint, dataset,
    ``n_samples``, config) and ``results.md`` to ``out_dir``, each atomically; returns the markdown table."""
    metrics, baseline, meta = plain(metrics), plain(baseline), plain(meta)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_atomic(out_dir / "results.json", json.dumps({**metrics, "baseline": baseline, **meta}, indent=2) + "\n")
    table = results_table(metrics, baseline)
    header = "\n".join(f"- {key}: {meta[key]}" for key in ("checkpoint", "predictions", "dataset", "n_samples"))
    write_atomic(out_dir / "results.md", f"# {meta['task']} evaluation\n\n{header}\n\n{table}\n")
    return table
