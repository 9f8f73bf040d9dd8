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
