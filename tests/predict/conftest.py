"""Fixtures of the prediction tests: a tiny trained checkpoint, a synthetic scene and its video."""

from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest
import torch
from lightning.pytorch import Trainer
from predict_utils import write_video


@pytest.fixture(scope="session")
def tiny_checkpoint(synthetic_root, tmp_path_factory) -> Path:
    """One training step of a 4-plane model at 64x64, saved by Lightning (datamodule hparams included)."""
    from datamodules.datamodule import VideoDataModule
    from mononerf.lit.module import MonoNeRFModule

    torch.manual_seed(0)
    net = dict(num_planes=4, num_scales=1, depth_encoder=dict(width=0.5))
    module = MonoNeRFModule(net=net, loss={}, optimizer={"_target_": "torch.optim.Adam", "_partial_": True})
    data = VideoDataModule(kind="re10k", root=str(synthetic_root), image_size=(64, 64), batch_size=1,
                           num_workers=0, load_depth=False)
    trainer = Trainer(max_steps=1, accelerator="cpu", logger=False, enable_checkpointing=False,
                      enable_progress_bar=False, enable_model_summary=False, limit_val_batches=0,
                      num_sanity_val_steps=0)
    trainer.fit(module, datamodule=data)
    path = tmp_path_factory.mktemp("predict_ckpt") / "tiny.ckpt"
    trainer.save_checkpoint(path)
    return path


@pytest.fixture(scope="session")
def scene_frames(synthetic_root) -> list[np.ndarray]:
    """The 16 frames (64x64 RGB uint8) of the synthetic test scene, in time order."""
    folder = synthetic_root / "frames" / "test"
    scene = sorted(folder.iterdir())[0]
    return [iio.imread(p)[..., :3] for p in sorted(scene.glob("*.png"), key=lambda p: int(p.stem))]


@pytest.fixture(scope="session")
def scene_video(scene_frames, tmp_path_factory) -> Path:
    """The test scene as a 30 fps mp4 (16 frames)."""
    return write_video(tmp_path_factory.mktemp("video") / "scene.mp4", scene_frames)
