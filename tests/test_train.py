"""`train.py` end to end: every experiment config composes and trains, and resuming continues exactly."""

import csv
import subprocess
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
EXPERIMENTS = sorted(p.stem for p in (ROOT / "conf" / "experiment").glob("*.yaml"))


def run_train(*overrides: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    """Run ``python train.py`` with overrides; fails the test with its output on a non-zero exit."""
    proc = subprocess.run([sys.executable, "train.py", *overrides], cwd=cwd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-5000:]
    return proc


def tiny(tmp_path: Path, data_root: Path, *extra: str) -> list[str]:
    return [
        "debug=smoke",
        "trainer=cpu",
        f"data.root={data_root}",
        f"paths.log_dir={tmp_path}",
        *extra,
    ]


@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_every_experiment_config_trains_two_steps(experiment, synthetic_root, tmp_path):
    data_root = synthetic_root / "scannet" if "scannet" in experiment else synthetic_root
    run_train(*tiny(tmp_path, data_root, f"experiment={experiment}", "trainer=cpu", "trainer.precision=32-true",
                    "eval_tasks=[]", "run_name=smoke", "callbacks.checkpoint.every_n_train_steps=1000"))
    assert (tmp_path / "train" / "smoke" / "checkpoints" / "last.ckpt").is_file()


def test_bf16_mixed_trains_with_the_fused_optimizer_and_clipping(synthetic_root, tmp_path):
    """The precision of trainer=gpu and trainer=ddp, here on the CPU, with the default fused Adam and
    gradient clipping (Lightning alone refuses that combination: tests/model/test_gradient_clipping.py)."""
    run_train(*tiny(tmp_path, synthetic_root, "trainer.precision=bf16-mixed", "run_name=bf16", "eval_tasks=[]"))
    checkpoint = torch.load(tmp_path / "train" / "bf16" / "checkpoints" / "last.ckpt", weights_only=False)
    assert checkpoint["global_step"] == 2


def _csv_rows(run: Path) -> list[dict]:
    with open(run / "csv" / "version_0" / "metrics.csv") as f:
        return list(csv.DictReader(f))


def test_resume_continues_step_learning_rate_and_metrics(synthetic_root, tmp_path):
    common = tiny(tmp_path, synthetic_root, "run_name=resume", "trainer.max_epochs=-1", "callbacks.checkpoint.every_n_train_steps=4",
                  "optim.scheduler.milestones=[1]", "trainer.limit_train_batches=2", "trainer.val_check_interval=2")
    run_train(*common, "trainer.max_steps=4")
    run = tmp_path / "train" / "resume"
    first = torch.load(run / "checkpoints" / "last.ckpt", weights_only=False)
    assert first["global_step"] == 4
    rows_before = len(_csv_rows(run))
    run_train(*common, "trainer.max_steps=8", "ckpt_path=last")
    second = torch.load(run / "checkpoints" / "last.ckpt", weights_only=False)
    assert second["global_step"] == 8
    # the learning rate keeps following the schedule across the restart (halved after epoch 1)
    assert second["lr_schedulers"][0]["last_epoch"] == 4
    assert second["optimizer_states"][0]["param_groups"][0]["lr"] == pytest.approx(0.5e-4)
    rows = _csv_rows(run)
    assert len(rows) > rows_before
    steps = [int(r["step"]) for r in rows if r.get("train/loss")]
    assert max(steps) >= 6 and steps == sorted(steps)
    validated = [r for r in rows if r.get("val/psnr")]  # validation_step ran after every epoch of 2 steps
    assert len(validated) >= 3 and all(0 < float(r["val/psnr"]) < 60 and r.get("val/psnr_copy_source") for r in validated)


def test_a_resumed_run_replaces_the_rows_logged_after_its_checkpoint(tmp_path):
    """A run killed after flushing step 5's row but checkpointed at step 3 logs steps 3-5 again."""
    from mononerf.lit.loggers import ResumableCSVLogger

    killed = ResumableCSVLogger(tmp_path, name="csv", version=0)
    for step in range(6):
        killed.log_metrics({"train/loss": 1.0 + step}, step=step)
    killed.save()
    resumed = ResumableCSVLogger(tmp_path, name="csv", version=0)
    for step in range(3, 5):
        resumed.log_metrics({"train/loss": 2.0 * step, "val/psnr": 20.0}, step=step)
    resumed.save()
    with open(tmp_path / "csv" / "version_0" / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["step"]) for r in rows] == [0, 1, 2, 3, 4]
    assert [float(r["train/loss"]) for r in rows] == [1.0, 2.0, 3.0, 6.0, 8.0] and rows[0]["val/psnr"] == ""


def _stderr_of_failing_train(tmp_path, synthetic_root, *overrides: str) -> str:
    proc = subprocess.run(
        [sys.executable, "train.py", *tiny(tmp_path, synthetic_root, *overrides)], cwd=ROOT, capture_output=True, text=True
    )
    assert proc.returncode != 0, proc.stderr[-3000:]
    return proc.stderr


def test_bad_config_stops_with_one_clear_line(synthetic_root, tmp_path):
    stderr = _stderr_of_failing_train(tmp_path, synthetic_root, "model.num_planes=1")
    assert stderr.strip().splitlines() == ["ConfigError: model.num_planes must be an integer >= 2, got 1"]
    stderr = _stderr_of_failing_train(tmp_path, synthetic_root, "data.image_size=[60,64]")
    assert stderr.strip().splitlines()[-1].startswith("ConfigError: data.image_size must be [H, W] with positive multiples of 32")
    assert len(stderr.strip().splitlines()) == 1
    stderr = _stderr_of_failing_train(tmp_path, synthetic_root, f"ckpt_path={tmp_path / 'missing.ckpt'}")
    assert stderr.strip().splitlines() == [f"ConfigError: ckpt_path: no such checkpoint file: {tmp_path / 'missing.ckpt'}"]
    stderr = _stderr_of_failing_train(tmp_path, synthetic_root, "eval_tasks=[depth,segm]")  # before training, not after
    assert stderr.strip().splitlines() == ["ConfigError: eval_tasks: no task 'segm'; the tasks are depth, pose, nvs"]
    stderr = _stderr_of_failing_train(tmp_path, synthetic_root, "data.resize=foo")  # raised inside Hydra's instantiate
    assert stderr.strip().splitlines()[-1] == "DataConfigError: resize must be one of ('squash', 'crop'), got 'foo'"
    assert "Traceback" not in stderr and "instantiate" not in stderr


def test_resuming_with_another_model_config_stops_naming_the_settings(synthetic_root, tmp_path):
    run_train(*tiny(tmp_path, synthetic_root, "run_name=first", "eval_tasks=[]"))
    first = tmp_path / "train" / "first"
    ckpt = first / "checkpoints" / "last.ckpt"
    record = {name: (first / ".hydra" / name).read_text() for name in ("config.yaml", "overrides.yaml")}
    stderr = _stderr_of_failing_train(
        tmp_path, synthetic_root, "run_name=first", "ckpt_path=last", "model.num_planes=6", "model.min_depth=0.5"
    )
    assert len(stderr.strip().splitlines()) == 1
    assert "model.num_planes=4 (this config: 6)" in stderr and "model.min_depth=0.2 (this config: 0.5)" in stderr
    # the refused invocation leaves the run folder's record of the run that made it, and its log says why
    assert {name: (first / ".hydra" / name).read_text() for name in record} == record
    last_line = (first / "train.log").read_text().strip().splitlines()[-1]
    assert last_line.endswith(stderr.strip()) and "[ERROR]" in last_line
    assert "num_planes: 4" in record["config.yaml"] and "ckpt_path" not in record["overrides.yaml"]
    # a trained-out checkpoint given to a new run would train nothing: refused, naming why
    stderr = _stderr_of_failing_train(tmp_path, synthetic_root, "run_name=second", f"ckpt_path={ckpt}")
    assert stderr.strip().splitlines() == [
        f"ConfigError: ckpt_path={ckpt} is trained to step 2 already, the end that trainer.max_steps=2 / max_epochs=1 "
        "set: raise them to train on, or evaluate it with eval.py ckpt_path=..."
    ]
    # speed knobs and initialisation-only settings may change on resume
    run_train(*tiny(tmp_path, synthetic_root, "run_name=third", f"ckpt_path={ckpt}", "trainer.max_steps=3",
                    "model.mpi_decoder.plane_chunk=2", "model.mpi_decoder.sigma_bias=1.0", "eval_tasks=[]"))


def test_last_checkpoint_holds_the_final_step(synthetic_root, tmp_path):
    run_train(*tiny(tmp_path, synthetic_root, "run_name=final", "trainer.max_epochs=-1", "trainer.max_steps=3",
                    "callbacks.checkpoint.every_n_train_steps=2", "eval_tasks=[]"))
    checkpoints = tmp_path / "train" / "final" / "checkpoints"
    assert torch.load(checkpoints / "last.ckpt", weights_only=False)["global_step"] == 3
    assert sorted(p.name for p in checkpoints.glob("step*.ckpt")) == ["step0000002.ckpt"]
