"""Shared pytest fixtures and the builder of small RealEstate10K-layout roots."""

import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from datamodules.re10k import write_camera_file

SHARED_DATA = (Path(__file__).resolve().parents[1] / ".." / "shared" / "data").resolve()


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """Folder of real sample data next to the repository (../shared/data).

    Missing: the test is skipped, except under CI=true where it fails.
    """
    if not SHARED_DATA.is_dir():
        message = f"real sample data not found at {SHARED_DATA}"
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(message)
        pytest.skip(message)
    return SHARED_DATA


@pytest.fixture(scope="session")
def synthetic_root(tmp_path_factory) -> Path:
    """A tiny generated set (64 px; 3 train, 1 val, 1 test sequences of 16 frames) in both layouts:
    RealEstate10K at the returned root, ScanNet under ``<root>/scannet``."""
    from datamodules.synthetic import generate

    root = tmp_path_factory.mktemp("synthetic")
    generate(root, layout="both", num_train=3, num_val=1, num_test=1, frames=16, size=64, seed=3, workers=1)
    return root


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
def re10k_factory(tmp_path):
    """``make(split_lengths)``: a RealEstate10K root under tmp_path (see ``make_re10k_root``)."""
    return lambda split_lengths: make_re10k_root(tmp_path / "re10k", split_lengths)


@pytest.fixture(scope="module")
def clip_batch(synthetic_root) -> dict:
    """One training batch (2 clips, 64×64) of the ``synthetic_root`` set."""
    from datamodules.datamodule import VideoDataModule

    dm = VideoDataModule(kind="re10k", root=str(synthetic_root), image_size=[64, 64], batch_size=2, num_workers=0)
    dm.setup("fit")
    return next(iter(dm.train_dataloader()))
