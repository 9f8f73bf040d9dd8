"""Run folder names that stay the same across the processes of one job and across requeues.

``run_id()`` (the ``run_id`` config resolver, the default ``run_name``) is

* ``slurm-<job id>`` (``slurm-<array job id>_<task id>`` in an array) under SLURM: a requeued job
  keeps its id, so it finds its folder and ``ckpt_path=last`` resumes after pre-emption;
* ``torchrun-<rendezvous id>`` under ``torchrun --rdzv-id=<id>``: every rank, and a restarted
  launch with the same id, use one folder;
* otherwise the local start time ``YYYY-MM-DD_HH-MM-SS``, taken once per process; but with
  ``ckpt_path=last`` (outside a multirun) the most recent such run of the task that has a
  ``last.ckpt``, so a resumed run keeps its folder (config, log, checkpoints and metrics in one
  place; ``.hydra/`` holds the config of the latest invocation that trained, the checkpoint the
  trained model's).
"""

import os
import re
import time
from functools import lru_cache
from pathlib import Path

TIMESTAMP = re.compile(r"\d{4}-\d{2}-\d{2}_\d{2}-\d{2}-\d{2}")


@lru_cache(maxsize=1)
def _start_time() -> str:
    return time.strftime("%Y-%m-%d_%H-%M-%S")


def _in_multirun() -> bool:
    """Whether this is a job of a Hydra multirun (whose folders are named by the sweep, not here)."""
    from hydra.core.hydra_config import HydraConfig

    return HydraConfig.initialized() and HydraConfig.get().mode.name == "MULTIRUN"


def latest_timestamped_run(task_dir: Path) -> str | None:
    """Name of the most recently written timestamped run folder of ``task_dir`` with a ``last.ckpt``."""
    runs = [p for p in Path(task_dir).glob("*/checkpoints/last.ckpt") if TIMESTAMP.fullmatch(p.parents[1].name)]
    return max(runs, key=lambda p: p.stat().st_mtime).parents[1].name if runs else None


def run_id(task_dir: str | None = None, ckpt_path: str | None = None) -> str:
    """The run folder name (module docstring); ``task_dir`` holds the task's runs."""
    env = os.environ
    if env.get("SLURM_ARRAY_JOB_ID"):
        return f"slurm-{env['SLURM_ARRAY_JOB_ID']}_{env.get('SLURM_ARRAY_TASK_ID', '0')}"
    if env.get("SLURM_JOB_ID"):
        return f"slurm-{env['SLURM_JOB_ID']}"
    rendezvous = env.get("TORCHELASTIC_RUN_ID", "none")
    if rendezvous not in ("", "none"):
        return f"torchrun-{rendezvous}"
    if ckpt_path == "last" and task_dir is not None and not _in_multirun():
        return latest_timestamped_run(Path(task_dir)) or _start_time()
    return _start_time()
