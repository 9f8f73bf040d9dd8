"""Shared pytest fixtures."""

import os
from pathlib import Path

import pytest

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
