"""Run folders derived from the job: the same for every rank and after a requeue."""

import os
import subprocess
import sys
import time

import pytest
import torch
from hydra import compose, initialize_config_dir

from mononerf.launch import run_id
from test_train import ROOT, tiny

JOB_VARIABLES = ("SLURM_JOB_ID", "SLURM_ARRAY_JOB_ID", "SLURM_ARRAY_TASK_ID", "TORCHELASTIC_RUN_ID")


@pytest.fixture
def clean_env(monkeypatch):
    for name in JOB_VARIABLES:
        monkeypatch.delenv(name, raising=False)
    return monkeypatch


@pytest.mark.parametrize(
    "env, expected",
    [
        ({"SLURM_JOB_ID": "4242"}, "slurm-4242"),
        ({"SLURM_JOB_ID": "4243", "SLURM_ARRAY_JOB_ID": "4240", "SLURM_ARRAY_TASK_ID": "3"}, "slurm-4240_3"),
        ({"TORCHELASTIC_RUN_ID": "exp7"}, "torchrun-exp7"),
    ],
)
def test_run_folder_comes_from_the_job(clean_env, env, expected):
    for name, value in env.items():
        clean_env.setenv(name, value)
    assert run_id() == expected
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("train", return_hydra_config=True)
    assert cfg.run_name == expected
    assert cfg.hydra.run.dir.endswith(f"train/{expected}")


def test_without_a_job_the_run_folder_is_the_start_time(clean_env):
    clean_env.setenv("TORCHELASTIC_RUN_ID", "none")  # torchrun's value when no --rdzv-id is given
    assert run_id() == run_id() and len(run_id()) == len("2026-01-01_00-00-00")


def test_requeued_slurm_job_resumes_its_own_run(synthetic_root, tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in JOB_VARIABLES} | {"SLURM_JOB_ID": "9001"}
    common = tiny(tmp_path, synthetic_root, "trainer.max_epochs=-1", "ckpt_path=last", "eval_tasks=[]")

    def run(steps: int):
        proc = subprocess.run([sys.executable, "train.py", *common, f"trainer.max_steps={steps}"], cwd=ROOT,
                              env=env, capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr[-4000:]

    run(2)
    run(4)  # the requeued job: same id, same command
    runs = list((tmp_path / "train").iterdir())
    assert [p.name for p in runs] == ["slurm-9001"]
    assert torch.load(runs[0] / "checkpoints" / "last.ckpt", weights_only=False)["global_step"] == 4


def test_resuming_the_latest_timestamped_run_continues_in_its_folder(clean_env, synthetic_root, tmp_path):
    clean_env.setenv("TORCHELASTIC_RUN_ID", "none")
    common = tiny(tmp_path, synthetic_root, "trainer.max_epochs=-1", "eval_tasks=[]")

    def run(*extra: str):
        proc = subprocess.run([sys.executable, "train.py", *common, *extra], cwd=ROOT, env=dict(os.environ),
                              capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr[-4000:]

    run("trainer.max_steps=2")
    (first,) = (tmp_path / "train").iterdir()
    time.sleep(1.1)  # a later start time: a new folder unless the run is resumed
    run("trainer.max_steps=4", "ckpt_path=last")
    assert [p.name for p in (tmp_path / "train").iterdir()] == [first.name]  # no second folder
    assert torch.load(first / "checkpoints" / "last.ckpt", weights_only=False)["global_step"] == 4
    assert "ckpt_path=last" in (first / ".hydra" / "overrides.yaml").read_text()  # the resumed invocation's config
    assert (first / "train.log").read_text().count("run folder:") == 2  # both invocations logged there


def test_only_a_single_run_resumes_the_latest_timestamped_folder(clean_env, tmp_path):
    from hydra.core.hydra_config import HydraConfig

    clean_env.setenv("TORCHELASTIC_RUN_ID", "none")
    (tmp_path / "train" / "2026-01-01_00-00-00" / "checkpoints").mkdir(parents=True)
    (tmp_path / "train" / "2026-01-01_00-00-00" / "checkpoints" / "last.ckpt").touch()
    for mode, expected in (("RUN", "2026-01-01_00-00-00"), ("MULTIRUN", run_id())):
        with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
            cfg = compose("train", overrides=[f"paths.log_dir={tmp_path}", "ckpt_path=last", f"hydra.mode={mode}"],
                          return_hydra_config=True)
        HydraConfig.instance().set_config(cfg)
        try:
            assert cfg.run_name == expected, mode  # a sweep job (e.g. its W&B name) keeps its own start time
        finally:
            HydraConfig.instance().cfg = None
