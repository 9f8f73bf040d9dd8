"""The trajectory of the `make demo` checkpoint on held-out synthetic scenes, against their GT poses."""

from pathlib import Path

import pytest
import torch
from predict_utils import predict_config

from datamodules.re10k import parse_camera_file, w2c_to_c2w
from mononerf.evaluation.io import read_tum
from mononerf.evaluation.pose import constant_velocity_trajectory
from mononerf.metrics.trajectory import ate
from mononerf.predict.pipeline import predict

DEMO_CHECKPOINT = Path(__file__).resolve().parents[2] / "outputs" / "train" / "demo" / "checkpoints" / "last.ckpt"


def demo_trajectory_errors(tmp_path) -> tuple[list, list, list]:
    """Sim(3)-aligned ATE rmse of predict.py's trajectory on the first 30 frames of 4 held-out scenes,
    with the best straight constant-speed path and zero motion on the same clips."""
    checkpoint = torch.load(DEMO_CHECKPOINT, map_location="cpu", weights_only=False)
    root = Path(checkpoint["datamodule_hyper_parameters"]["root"])
    scenes = sorted((root / "test").glob("*.txt"))[:4]
    if not scenes:
        pytest.skip(f"no test scenes under {root / 'test'}")
    errors, straight, still = [], [], []
    for camera_file in scenes:
        out = tmp_path / camera_file.stem
        frames = root / "frames" / "test" / camera_file.stem
        predict(predict_config(out, f"input={frames}", f"ckpt_path={DEMO_CHECKPOINT}", f"camera_file={camera_file}",
                               "max_frames=30", "path_frames=2"))
        est = read_tum(out / "trajectory.txt")[1][:, :3, 3]
        gt_c2w = torch.from_numpy(w2c_to_c2w(parse_camera_file(camera_file).w2c[:30]))
        gt = gt_c2w[:, :3, 3]
        errors.append(ate(est, gt)["ate_rmse"].item())
        straight.append(ate(constant_velocity_trajectory(gt_c2w[None])[0][:, :3, 3], gt)["ate_rmse"].item())
        still.append(ate(torch.zeros_like(gt), gt)["ate_rmse"].item())
    return errors, straight, still


needs_demo = pytest.mark.skipif(not DEMO_CHECKPOINT.is_file(), reason=f"no trained checkpoint at {DEMO_CHECKPOINT} (make demo)")


@pytest.mark.slow
@needs_demo
def test_demo_model_trajectory_far_below_zero_motion(tmp_path):
    errors, straight, still = demo_trajectory_errors(tmp_path)
    assert sum(errors) < 0.3 * sum(still), f"ATE rmse {errors}, zero motion {still}"


@pytest.mark.slow
@needs_demo
@pytest.mark.xfail(strict=True, reason="the 1500-step demo model does not beat the constant-velocity path yet (README, Results)")
def test_demo_model_trajectory_beats_constant_velocity(tmp_path):
    """Below the best straight constant-speed path, which any near-constant pose output matches after alignment."""
    errors, straight, still = demo_trajectory_errors(tmp_path)
    assert sum(errors) < 0.9 * sum(straight), f"ATE rmse {errors}, constant velocity {straight}"
