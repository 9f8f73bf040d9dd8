"""Fixtures for the data-layer tests: small RealEstate10K-layout roots built in tmp_path."""

import shutil
from pathlib import Path

import pytest


@pytest.fixture
def tiny_re10k(re10k_factory) -> Path:
    """train: 4 sequences of 12 frames (no val folder), test: 1 sequence of 31 frames."""
    return re10k_factory({"train": [12, 12, 12, 12], "test": [31]})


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

