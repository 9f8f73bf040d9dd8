"""predict.py's camera trajectory with a model trained here, from scratch, on synthetic rooms (60
steps of the demo config, about a minute on 2 CPU cores): on held-out scenes its
Sim(3)-aligned error is far below that of a still camera."""

import subprocess
import sys
from pathlib import Path

import torch
from predict_utils import predict_config

from datamodules.re10k import parse_camera_file, w2c_to_c2w
from datamodules.synthetic import generate
from mononerf.evaluation.io import read_tum
from mononerf.metrics.trajectory import ate
from mononerf.predict.pipeline import predict

ROOT = Path(__file__).resolve().parents[2]


def test_trajectory_of_a_model_trained_in_the_test(tmp_path):
    data = tmp_path / "rooms"
    generate(data, layout="re10k", num_train=8, num_val=1, num_test=2, frames=40, size=64, seed=11, workers=2)
    subprocess.run(
        [sys.executable, "train.py", "experiment=demo", f"data.root={data}", f"paths.log_dir={tmp_path}",
         "run_name=trained", "eval_tasks=[]", "trainer.max_epochs=1", "ckpt_path=null"],
        cwd=ROOT, check=True, capture_output=True,
    )
    checkpoint = tmp_path / "train" / "trained" / "checkpoints" / "last.ckpt"
    errors, still = [], []
    for camera_file in sorted((data / "test").glob("*.txt")):
        out = tmp_path / "predict" / camera_file.stem
        frames = data / "frames" / "test" / camera_file.stem
        predict(predict_config(out, f"input={frames}", f"ckpt_path={checkpoint}", f"camera_file={camera_file}",
                               "max_frames=30", "path_frames=2"))
        estimate = read_tum(out / "trajectory.txt")[1][:, :3, 3]
        gt = torch.from_numpy(w2c_to_c2w(parse_camera_file(camera_file).w2c[:30]))[:, :3, 3]
        errors.append(ate(estimate, gt)["ate_rmse"].item())
        still.append(ate(torch.zeros_like(gt), gt)["ate_rmse"].item())
    assert sum(errors) < 0.5 * sum(still), f"ATE rmse {errors}, zero motion {still}"
