"""Shared by the prediction tests: writing videos, composing ``conf/predict.yaml``."""

from pathlib import Path

import imageio.v3 as iio
import numpy as np
from hydra import compose, initialize_config_dir

CONF = Path(__file__).resolve().parents[2] / "conf"
VIDEO_FPS = 30


def write_video(path: Path, frames: list[np.ndarray], fps: float = VIDEO_FPS) -> Path:
    """``frames`` (H, W, 3) uint8 as an H.264 mp4."""
    iio.imwrite(path, np.stack(frames), plugin="FFMPEG", fps=fps, codec="libx264")
    return path


def predict_config(out: Path, *overrides: str):
    """The composed ``conf/predict.yaml`` writing to ``out``."""
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose("predict", overrides=[f"out={out}", *overrides])
