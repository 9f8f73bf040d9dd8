"""Files written by ``predict.py``: depth PNGs and previews, the trajectory plot, videos, contact sheets.

- depth: 16-bit PNG, millimetres of model units (value = round(1000 · depth), 0 never occurs
  since the depth range starts at 0.2);
- depth preview: 8-bit RGB, disparity through matplotlib's ``turbo`` colour map, one range for the
  whole clip (its 2nd–98th disparity percentiles) so colours compare across frames;
- trajectory plot: camera centres from the top (x–z) and the side (z–height), coloured by time,
  with each camera's viewing direction;
- video: H.264 mp4 through imageio's ffmpeg plugin; contact sheet: a grid of some of its frames;
  depth sheet: a grid of some input frames, each above its depth preview.
"""

from pathlib import Path

import imageio.v3 as iio
import matplotlib
import numpy as np
import torch
from matplotlib.figure import Figure
from torchvision.utils import make_grid

DEPTH_PNG_UNITS = 1000.0  # PNG value per model unit


def to_uint8(images: torch.Tensor) -> np.ndarray:
    """(…, 3, H, W) in [0, 1] to (…, H, W, 3) uint8."""
    return (images.clamp(0, 1) * 255).round().byte().movedim(-3, -1).cpu().numpy()


def write_depth_png(path: Path, depth: torch.Tensor) -> None:
    """(1, H, W) or (H, W) depth in model units as a 16-bit PNG of millimetres."""
    millimetres = (depth.reshape(depth.shape[-2:]) * DEPTH_PNG_UNITS).round().clamp(1, 65535)
    iio.imwrite(path, millimetres.cpu().numpy().astype(np.uint16))


def disparity_range(depths: torch.Tensor) -> tuple[float, float]:
    """The 2nd and 98th percentiles of the disparity of all depth maps (N, 1, H, W)."""
    disparity = (1.0 / depths.clamp_min(1e-6)).flatten().double()
    sample = disparity[torch.linspace(0, len(disparity) - 1, min(len(disparity), 1_000_000)).long()]
    low, high = torch.quantile(sample, torch.tensor([0.02, 0.98], dtype=torch.float64)).tolist()
    return low, max(high, low + 1e-6)


def colourise(depth: torch.Tensor, low: float, high: float) -> np.ndarray:
    """(H, W, 3) uint8 turbo colouring of the disparity of a (1, H, W) depth map, near = red."""
    disparity = 1.0 / depth.reshape(depth.shape[-2:]).clamp_min(1e-6).double().cpu().numpy()
    scaled = np.clip((disparity - low) / (high - low), 0, 1)
    return (matplotlib.colormaps["turbo"](scaled)[..., :3] * 255).round().astype(np.uint8)


def write_depths(
    folder: Path, names: list[str], depths: torch.Tensor, limits: tuple[float, float]
) -> tuple[list[Path], list[Path]]:
    """``<folder>/depth/<name>.png`` and ``<folder>/depth_preview/<name>.png`` for every frame, the
    previews coloured over the disparity ``limits`` (``disparity_range`` of the clip)."""
    (folder / "depth").mkdir(parents=True, exist_ok=True)
    (folder / "depth_preview").mkdir(parents=True, exist_ok=True)
    low, high = limits
    raw, previews = [], []
    for name, depth in zip(names, depths):
        raw.append(folder / "depth" / f"{name}.png")
        previews.append(folder / "depth_preview" / f"{name}.png")
        write_depth_png(raw[-1], depth)
        iio.imwrite(previews[-1], colourise(depth, low, high))
    return raw, previews


def plot_cameras(path: Path, c2w: torch.Tensor, title: str) -> None:
    """Top (x–z) and side (z–height, height = −y) views of the camera centres of (N, 4, 4) c2w."""
    centres, forward = c2w[:, :3, 3].double().numpy(), c2w[:, :3, 2].double().numpy()
    span = max(float(np.ptp(centres, axis=0).max()), 1e-3)
    fig = Figure(figsize=(10, 4.2), layout="constrained")
    axes = fig.subplots(1, 2)
    for ax, (i, j, sign, xlabel, ylabel, view) in zip(
        axes, ((0, 2, 1, "x", "z (forward)", "top"), (2, 1, -1, "z (forward)", "height (-y)", "side"))
    ):
        ax.plot(centres[:, i], sign * centres[:, j], "-", color="0.6", lw=1)
        ax.quiver(centres[:, i], sign * centres[:, j], forward[:, i], sign * forward[:, j],
                  np.arange(len(centres)), cmap="viridis", angles="xy", scale_units="xy", scale=8 / span, width=0.004)
        tips = centres + forward * span / 8  # the arrows' ends, which autoscaling leaves out
        ax.update_datalim(np.stack([tips[:, i], sign * tips[:, j]], axis=1))
        points = ax.scatter(centres[:, i], sign * centres[:, j], c=np.arange(len(centres)), cmap="viridis", s=12)
        ax.plot(centres[0, i], sign * centres[0, j], "ks", ms=6, label="first frame")
        ax.set(xlabel=xlabel, ylabel=ylabel, title=view)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    fig.colorbar(points, ax=axes, label="frame", shrink=0.8)
    axes[0].legend(loc="best", fontsize=8)
    fig.suptitle(title, fontsize=9)
    fig.savefig(path, dpi=100)


def write_video(path: Path, images: torch.Tensor, fps: float) -> None:
    """(M, 3, H, W) frames in [0, 1] as an H.264 mp4."""
    iio.imwrite(path, to_uint8(images), plugin="FFMPEG", fps=fps, codec="libx264")


def evenly_spaced(total: int, count: int) -> torch.Tensor:
    """Indices of ``min(count, total)`` evenly spaced items of ``total``, the first and the last included."""
    return torch.linspace(0, total - 1, min(count, total)).round().long()


def write_contact_sheet(path: Path, images: torch.Tensor, count: int = 8, columns: int = 4) -> None:
    """Up to ``count`` evenly spaced frames of (M, 3, H, W) in a grid with 2-pixel white gaps."""
    picks = images[evenly_spaced(len(images), count)]
    sheet = picks[0] if len(picks) == 1 else make_grid(picks, nrow=columns, padding=2, pad_value=1.0)[:, 2:-2, 2:-2]
    iio.imwrite(path, to_uint8(sheet))


def write_depth_sheet(
    path: Path, images: torch.Tensor, depths: torch.Tensor, limits: tuple[float, float], count: int = 16, columns: int = 8
) -> None:
    """Up to ``count`` evenly spaced frames of (N, 3, H, W) in [0, 1], each above its depth preview
    (depth maps (N, 1, H, W) coloured over the disparity ``limits``, as in ``depth_preview/``), as a
    contact sheet."""
    low, high = limits
    picks = evenly_spaced(len(images), count)
    previews = torch.stack([torch.from_numpy(colourise(depths[i], low, high)) for i in picks.tolist()])
    tiles = torch.cat([images[picks].cpu().float(), previews.movedim(-1, -3).float() / 255], dim=-2)
    write_contact_sheet(path, tiles, count, columns)
