"""Errors that name the bad input end an invocation with one line, also when a DataLoader worker or
Hydra's ``instantiate`` raised them."""

import pytest
import torch
from hydra.utils import instantiate

from datamodules.errors import DataConfigError, FrameReadError
from mononerf.run_config import one_line, refusing


class Unreadable(torch.utils.data.Dataset):
    def __len__(self):
        return 2

    def __getitem__(self, index):
        raise FrameReadError(f"cannot read /data/scene/color/{index}.jpg: missing, unreadable or not an image")


def test_a_worker_error_is_its_original_line():
    with pytest.raises(FrameReadError) as err:  # re-raised in this process with the worker's traceback
        next(iter(torch.utils.data.DataLoader(Unreadable(), num_workers=1)))
    assert "Original Traceback" in str(err.value)
    assert one_line(err.value) == "FrameReadError: cannot read /data/scene/color/0.jpg: missing, unreadable or not an image"
    assert one_line(FrameReadError("a: b")) == "FrameReadError: a: b"


def test_refusing_exits_with_the_line_of_a_wrapped_error_and_passes_others():
    config = {"_target_": "datamodules.datamodule.VideoDataModule", "kind": "re10k", "root": ".", "resize": "foo"}
    with pytest.raises(SystemExit) as exit_info:
        with refusing(DataConfigError):
            instantiate(config)
    assert exit_info.value.code == "DataConfigError: resize must be one of ('squash', 'crop'), got 'foo'"
    with pytest.raises(KeyError):
        with refusing(DataConfigError):
            raise KeyError("not a refusal")
