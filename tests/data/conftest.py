"""Fixtures for the data-layer tests: small RealEstate10K-layout roots built in tmp_path."""

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from datamodules.re10k import write_camera_file

HEIGHT, WIDTH = 24, 36
INTRINSICS = (0.9, 1.2, 0.5, 0.5)


def make_re10k_root(root: Path, split_lengths: dict[str, list[int]], seed: int = 0) -> Path:
    """RealEstate10K root with random frames and mm depth; sequence ``<split>_<i>`` has the
    given number of frames, 1/30 s apart, the camera moving 0.1 m a frame along x."""
    rng = np.random.default_rng(seed)
    for split, lengths in split_lengths.items():
        for i, count in enumerate(lengths):
            name = f"{split}_{i}"
            stamps = 1_000_000 + np.round(np.arange(count) * 1e6 / 30).astype(np.int64)
            w2c = np.tile(np.eye(4)[:3], (count, 1, 1))
            w2c[:, 0, 3] = -0.1 * np.arange(count)
            write_camera_file(
                root / split / f"{name}.txt", f"test://{name}", stamps, np.tile(INTRINSICS, (count, 1)), w2c
            )
            for folder in ("frames", "depth"):
                (root / folder / split / name).mkdir(parents=True)
            for stamp in stamps:
                cv2.imwrite(
                    str(root / "frames" / split / name / f"{stamp}.png"),
                    rng.integers(0, 256, (HEIGHT, WIDTH, 3), np.uint8),
                )
                cv2.imwrite(
                    str(root / "depth" / split / name / f"{stamp}.png"),
                    np.full((HEIGHT, WIDTH), 2500, np.uint16),
                )
    return root


@pytest.fixture
def tiny_re10k(tmp_path) -> Path:
    """train: 4 sequences of 12 frames (no val folder), test: 1 sequence of 31 frames."""
    return make_re10k_root(tmp_path / "re10k", {"train": [12, 12, 12, 12], "test": [31]})


@pytest.fixture
def hololens_missing_frame(shared_data, tmp_path) -> Path:
    """Copy of the HoloLens RealEstate10K root (frames linked) with frame 1500000 removed."""
    source = shared_data / "hololens_re10k"
    root = tmp_path / "hololens"
    (root / "test").mkdir(parents=True)
    shutil.copy(source / "test" / "hololens000.txt", root / "test")
    frames = root / "frames" / "test" / "hololens000"
    frames.mkdir(parents=True)
    for path in (source / "frames" / "test" / "hololens000").iterdir():
        if path.stem != "1500000":
            (frames / path.name).symlink_to(path)
    (root / "depth" / "test").mkdir(parents=True)
    (root / "depth" / "test" / "hololens000").symlink_to(source / "depth" / "test" / "hololens000")
    return root


@pytest.fixture
def re10k_factory(tmp_path):
    """``make(split_lengths)``: a RealEstate10K root under tmp_path (see ``make_re10k_root``)."""
    return lambda split_lengths: make_re10k_root(tmp_path / "re10k", split_lengths)
