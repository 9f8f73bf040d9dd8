"""Sweep configs, job folder names, skipping finished jobs, resuming and the sweep report."""

import csv
import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig, OmegaConf

from mononerf import report, sweep
from mononerf.config import ConfigError

ROOT = Path(__file__).resolve().parents[1]
SWEEPS = {
    "planes": ["model.num_planes"],
    "calibration": ["model.calibration"],
    "data_ratio": ["data.ratio"],
    "planes_calibration": ["model.num_planes", "model.calibration"],
}
HEADLINE = ["nvs/psnr", "nvs/ssim", "depth/abs_rel", "depth/a1", "pose/ate_rmse"]


def compose_train(overrides: list):
    with initialize_config_dir(version_base="1.3", config_dir=str(ROOT / "conf")):
        return compose("train", overrides=overrides, return_hydra_config=True)


@pytest.mark.parametrize("name", sorted(SWEEPS))
def test_sweep_configs_compose(name):
    cfg = compose_train([f"sweep={name}"])
    assert cfg.hydra.mode.name == "MULTIRUN"
    assert list(cfg.hydra.sweeper.params) == SWEEPS[name]
    assert cfg.ckpt_path == "last" and cfg.sweep_name == name
    assert list(cfg.eval_tasks) == ["depth", "pose", "nvs"]


def test_job_folder_names_keep_seed_and_drop_paths():
    cfg = compose_train(
        [
            "sweep=planes",
            "model.num_planes=16",
            "seed=3",
            "data.root=/a/b",
            "paths.log_dir=/x/y",
            "eval_tasks=[depth]",
            "trainer=gpu",
            "ckpt_path='/c/step=1.ckpt'",
            "sweep_name=s",
        ]
    )
    assert cfg.hydra.job.override_dirname == "model.num_planes-16_seed-3"


def fake_cfg(tmp_path: Path, ckpt_path="last", root="/data") -> DictConfig:
    run_dir = tmp_path / "job"
    run_dir.mkdir(exist_ok=True)
    return OmegaConf.create(
        {
            "paths": {"output_dir": str(run_dir)},
            "data": {"root": root},
            "seed": 1,
            "eval_tasks": ["depth"],
            "ckpt_path": ckpt_path,
        }
    )


def test_run_job_skips_finished_jobs_and_records_failures(tmp_path):
    calls = []

    def train_fn(cfg):
        calls.append(1)
        result = sweep.results_path(cfg.paths.output_dir, "depth")
        result.parent.mkdir(parents=True, exist_ok=True)
        result.write_text("{}")
        return {"val/loss": 0.5}

    cfg = fake_cfg(tmp_path)
    run_dir = Path(cfg.paths.output_dir)
    assert sweep.run_job(cfg, train_fn) == {"val/loss": 0.5}
    done = json.loads((run_dir / sweep.DONE).read_text())
    assert done["seed"] == 1 and done["metrics"] == {"val/loss": 0.5}
    assert sweep.run_job(cfg, train_fn) == {"val/loss": 0.5} and len(calls) == 1  # skipped
    sweep.results_path(run_dir, "depth").unlink()
    sweep.run_job(cfg, train_fn)
    assert len(calls) == 2  # results missing: run again
    sweep.run_job(fake_cfg(tmp_path, ckpt_path=None), train_fn)
    assert len(calls) == 3  # a fresh start is never skipped
    with pytest.raises(ConfigError, match="holds a finished job on data.root=/data, not /other"):
        sweep.run_job(fake_cfg(tmp_path, root="/other"), train_fn)

    def broken(cfg):
        raise RuntimeError("out of memory")

    with pytest.raises(RuntimeError):
        sweep.run_job(fake_cfg(tmp_path, ckpt_path=None), broken)
    assert not (run_dir / sweep.DONE).exists()
    assert "RuntimeError: out of memory" in json.loads((run_dir / sweep.FAILED).read_text())["error"]


def test_only_global_rank_zero_records_the_job(tmp_path, monkeypatch):
    """Lightning's DDP processes run the job as well; their metrics lack the evaluation's."""
    monkeypatch.setattr(sweep.rank_zero_only, "rank", 1)
    cfg = fake_cfg(tmp_path, ckpt_path=None)
    assert sweep.run_job(cfg, lambda cfg: {"val/loss": 0.5}) == {"val/loss": 0.5}
    assert not any(Path(cfg.paths.output_dir).glob("*.json"))


RESULTS = {  # task -> (metrics, baseline) of a fabricated job; psnr and abs_rel get the plane count added
    "depth": ({"abs_rel": 0.1, "a1": 0.9}, {"abs_rel": 0.3, "a1": 0.5}),
    "pose": ({"ate_rmse": 0.01}, {"ate_rmse": 0.2, "constant_velocity_ate_rmse": 0.05}),
    "nvs": ({"psnr": 20.0, "ssim": 0.5, "lpips": 0.2}, {"psnr": 18.0, "ssim": 0.4, "lpips": 0.3}),
}


def make_job(sweep_dir: Path, planes: int, status: str):
    """A job folder as train.py leaves it: done, failed, or incomplete (nvs results only)."""
    job = sweep_dir / f"model.num_planes-{planes}"
    (job / ".hydra").mkdir(parents=True)
    (job / ".hydra" / "overrides.yaml").write_text(f"- model.num_planes={planes}\n- debug=smoke\n")
    (job / ".hydra" / "config.yaml").write_text("seed: 0\neval_tasks: [depth, pose, nvs]\n")
    tasks = list(RESULTS) if status == "done" else ["nvs"] if status == "incomplete" else []
    for task in tasks:
        values, baseline = RESULTS[task]
        values = {k: v + planes if k in ("psnr", "abs_rel") else v for k, v in values.items()}
        (job / "eval" / task).mkdir(parents=True)
        sweep.write_json(sweep.results_path(job, task), {**values, "baseline": baseline})
    if status == "done":
        sweep.write_json(job / sweep.DONE, {"metrics": {}})
    if status == "failed":
        sweep.write_json(job / sweep.FAILED, {"error": "Traceback ...\nValueError: bad value\n"})


def test_report_lists_failed_and_incomplete_jobs(tmp_path):
    for planes, status in [(16, "done"), (4, "done"), (32, "failed"), (64, "incomplete")]:
        make_job(tmp_path, planes, status)
    out = report.write_report(tmp_path)
    text = out["md"].read_text()
    assert "4 jobs" in text and "2 done, 1 failed, 1 incomplete" in text
    assert "`model.num_planes-32`: failed; ValueError: bad value" in text
    assert "`model.num_planes-64`: incomplete; no done.json; no results for depth, pose" in text
    assert "| baseline (constant velocity) |  |  |  |  |  |  |  | 0.0500 |  |" in text
    rows = list(csv.DictReader(out["csv"].open()))
    assert [r["model.num_planes"] for r in rows if r["row"] == "model"] == ["4", "16", "32", "64"]
    assert [r["status"] for r in rows if r["row"] == "model"] == ["done", "done", "failed", "incomplete"]
    baseline = [r for r in rows if r["row"] == "baseline"]
    assert len(baseline) == 1 and float(baseline[0]["nvs/psnr"]) == 18.0 and float(baseline[0]["pose/ate_rmse"]) == 0.2
    assert out["png"].stat().st_size > 0
    before = {p: out[p].read_bytes() for p in ("md", "csv")}
    again = report.write_report(tmp_path)
    assert {p: again[p].read_bytes() for p in ("md", "csv")} == before


def test_report_refuses_what_is_no_sweep_folder(tmp_path):
    with pytest.raises(SystemExit, match=f"error: no such sweep folder: {tmp_path / 'nowhere'}"):
        report.main([str(tmp_path / "nowhere")])
    with pytest.raises(SystemExit, match=f"error: {tmp_path}: not a sweep folder"):
        report.main([str(tmp_path)])
    assert not list(tmp_path.iterdir())  # no report written into it


def run_train(args: list, tmp_path: Path):
    env = {**os.environ, "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1"), "HYDRA_FULL_ERROR": "1"}
    proc = subprocess.run([sys.executable, "train.py", *args], cwd=ROOT, env=env, capture_output=True, text=True)
    (tmp_path / "train_output.txt").write_text(proc.stdout + proc.stderr)
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-4000:]


def tiny_data(tmp_path: Path) -> Path:
    """4 synthetic sequences of 30 frames (a pose clip) at 64x64."""
    data = tmp_path / "data"
    subprocess.run(
        [sys.executable, "-m", "datamodules.synthetic", "--out", str(data), "--num-train", "2", "--num-val", "1",
         "--num-test", "1", "--frames", "30", "--size", "64", "--workers", "1"],
        cwd=ROOT, check=True, capture_output=True,
    )  # fmt: skip
    return data


def model_rows(sweep_dir: Path) -> list:
    jobs = report.find_jobs(sweep_dir)
    rows = report.build_rows(jobs, report.swept_keys(sweep_dir, jobs), report.METRICS)
    return [r for r in rows if r["row"] == "model"]


def test_tiny_sweep_end_to_end_and_resume(tmp_path):
    data, logs = tiny_data(tmp_path), tmp_path / "logs"
    args = [
        "sweep=planes_calibration",
        "model.num_planes=2,4",
        "debug=smoke",
        f"data.root={data}",
        f"paths.log_dir={logs}",
        "data.depth_stride=5",
        "data.nvs_stride=5",
        "sweep_name=tiny",
    ]
    run_train(["-m", *args], tmp_path)
    sweep_dir = logs / "train" / "multirun" / "tiny"
    found = report.find_jobs(sweep_dir)
    jobs = {(j.overrides["model.num_planes"], j.overrides["model.calibration"]): j.path for j in found}
    assert len(jobs) == 4 and all(j.status == "done" for j in found)
    first, second = jobs[("2", "True")], jobs[("2", "False")]
    first_mtime = (first / "checkpoints" / "last.ckpt").stat().st_mtime_ns

    # interrupt: the second job stopped after step 1, the last two after training
    ckpts = second / "checkpoints"
    state = torch.load(ckpts / "step0000001.ckpt", map_location="cpu", weights_only=False)
    for key in state["callbacks"]:
        if key.startswith("ModelCheckpoint"):
            state["callbacks"][key]["last_model_path"] = str(ckpts / "last.ckpt")  # as in a real last.ckpt
    torch.save(state, ckpts / "last.ckpt")
    (ckpts / "step0000002.ckpt").unlink()
    step1_mtime = (ckpts / "step0000001.ckpt").stat().st_mtime_ns
    for job in [second, jobs[("4", "True")], jobs[("4", "False")]]:
        (job / sweep.DONE).unlink()
        shutil.rmtree(job / "eval")
    text = report.write_report(sweep_dir)["md"].read_text()
    assert "1 done, 0 failed, 3 incomplete" in text and "no results for depth, pose, nvs" in text

    run_train(args, tmp_path)  # no -m: the sweep config sets the multirun mode
    assert (first / "checkpoints" / "last.ckpt").stat().st_mtime_ns == first_mtime  # skipped
    assert (ckpts / "step0000001.ckpt").stat().st_mtime_ns == step1_mtime  # resumed, not restarted
    assert torch.load(ckpts / "last.ckpt", map_location="cpu", weights_only=False, mmap=True)["global_step"] == 2
    assert not list(ckpts.glob("last-v*.ckpt"))

    out = report.write_report(sweep_dir)
    assert "4 done, 0 failed, 0 incomplete" in out["md"].read_text() and out["png"].is_file()
    rows = model_rows(sweep_dir)
    assert len(rows) == 4
    for row in rows:
        assert all(math.isfinite(row[name]) for name in HEADLINE), row
        assert row["nvs/lpips"] is None or math.isfinite(row["nvs/lpips"])  # None without LPIPS weights
        assert row["seed"] == 0
    shutil.rmtree(logs)  # about 4 GB of checkpoints


@pytest.mark.slow
def test_joblib_launcher_runs_jobs_in_parallel(tmp_path):
    data, logs = tiny_data(tmp_path), tmp_path / "logs"
    args = ["sweep=calibration", "hydra/launcher=joblib", "hydra.launcher.n_jobs=2", "debug=smoke", "eval_tasks=[nvs]"]
    run_train([*args, f"data.root={data}", f"paths.log_dir={logs}", "data.nvs_stride=5"], tmp_path)
    jobs = report.find_jobs(logs / "train" / "multirun" / "calibration")
    assert sorted(j.overrides["model.calibration"] for j in jobs) == ["False", "True"]
    assert all(j.status == "done" for j in jobs)
    shutil.rmtree(logs)


def test_sweep_folder_resolves_before_any_job_starts():
    """The sweeper reads ``hydra.sweep.dir`` before the first job exists: the default paths must
    resolve without a running Hydra job (no ``hydra:runtime`` interpolation)."""
    cfg = compose_train(["sweep=planes"])
    assert cfg.hydra.sweep.dir == f"{os.getcwd()}/outputs/train/multirun/planes"
