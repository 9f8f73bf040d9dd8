"""Run folder names that stay the same across the processes of one job and across requeues.

``run_id()`` (the ``run_id`` config resolver, the default ``run_name``) is

* ``slurm-<job id>`` (``slurm-<array job id>_<task id>`` in an array) under SLURM: a requeued job
  keeps its id, so it finds its folder and ``ckpt_path=last`` resumes after pre-emption;
* ``torchrun-<rendezvous id>`` under ``torchrun --rdzv-id=<id>``: every rank, and a restarted
  launch with the same id, use one folder;
* otherwise the local start time ``YYYY-MM-DD_HH-MM-SS``, taken once per process.
"""

import os
import time
from functools import lru_cache


@lru_cache(maxsize=1)
def _start_time() -> str:
    return time.strftime("%Y-%m-%d_%H-%M-%S")


def run_id() -> str:
    env = os.environ
    if env.get("SLURM_ARRAY_JOB_ID"):
        return f"slurm-{env['SLURM_ARRAY_JOB_ID']}_{env.get('SLURM_ARRAY_TASK_ID', '0')}"
    if env.get("SLURM_JOB_ID"):
        return f"slurm-{env['SLURM_JOB_ID']}"
    rendezvous = env.get("TORCHELASTIC_RUN_ID", "none")
    if rendezvous not in ("", "none"):
        return f"torchrun-{rendezvous}"
    return _start_time()
