"""Re-runnable training jobs: a finished job folder is skipped, an unfinished one resumes.

After training and evaluation, ``done.json`` (metrics, seed, eval tasks, data root, overrides) is
written atomically to the run folder; a job that raises writes ``failed.json`` (the traceback)
instead. With ``ckpt_path=last`` (the sweep configs' default), a folder holding ``done.json`` and
``eval/<task>/results.json`` for every task of ``eval_tasks``, trained as long as the
config asks (``max_steps``, ``max_epochs``, ``limit_train_batches``), is not trained again: its stored
metrics are returned. Otherwise ``train.py`` resumes from the folder's ``last.ckpt``.
"""

import json
import logging
import traceback
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable, Optional

from hydra.core.hydra_config import HydraConfig
from lightning.pytorch.utilities import rank_zero_only
from omegaconf import DictConfig

from mononerf.config import ConfigError
from mononerf.files import write_atomic

DONE = "done.json"
FAILED = "failed.json"

log = logging.getLogger(__name__)


def results_path(run_dir: Path, task: str) -> Path:
    """``results.json`` of one evaluation task of a run folder."""
    return Path(run_dir) / "eval" / task / "results.json"


def write_json(path: Path, payload: dict) -> None:
    """Write ``payload`` to ``path`` atomically (temporary file in the same folder, then rename)."""
    write_atomic(path, json.dumps(payload, indent=2) + "\n")


def _record(cfg: DictConfig) -> dict:
    overrides = list(HydraConfig.get().overrides.task) if HydraConfig.initialized() else []
    return {
        "seed": cfg.get("seed"),
        "eval_tasks": list(cfg.get("eval_tasks") or []),
        "data_root": str(cfg.data.root),
        "training": _training_length(cfg),
        "overrides": overrides,
        "time": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }


def _training_length(cfg: DictConfig) -> dict:
    """The trainer settings that say how long a job trains; a longer run of a finished job trains on."""
    trainer = cfg.get("trainer") or {}
    return {key: trainer.get(key) for key in ("max_steps", "max_epochs", "limit_train_batches")}


def finished(cfg: DictConfig) -> Optional[dict]:
    """The ``done.json`` record of the run folder when its job is complete for ``cfg``, else None.

    Raises ``ConfigError`` when the folder's finished job read another ``data.root`` (the data root
    is not part of a sweep job's folder name).
    """
    run_dir = Path(cfg.paths.output_dir)
    done = run_dir / DONE
    if not done.is_file():
        return None
    record = json.loads(done.read_text())
    if record.get("data_root") != str(cfg.data.root):
        raise ConfigError(
            f"{run_dir} holds a finished job on data.root={record.get('data_root')}, not {cfg.data.root}: "
            f"use another sweep_name (or run_name), or delete {done} to train again"
        )
    if record.get("training") != _training_length(cfg):
        log.info("%s: finished with %s, now %s; training on", run_dir, record.get("training"), _training_length(cfg))
        return None
    missing = [task for task in cfg.get("eval_tasks") or [] if not results_path(run_dir, task).is_file()]
    if missing:
        log.info("%s: training finished but no results for %s; resuming to evaluate", run_dir, missing)
        return None
    return record


def run_job(cfg: DictConfig, train_fn: Callable[[DictConfig], dict]) -> dict:
    """``train_fn(cfg)`` unless ``ckpt_path=last`` and the run folder's job is finished (then its
    stored metrics); writes ``done.json`` or, when ``train_fn`` raises, ``failed.json`` (global rank
    0 only: Lightning's DDP processes run the job too, without the evaluation's metrics)."""
    if cfg.get("ckpt_path") == "last":
        record = finished(cfg)
        if record is not None:
            log.info("%s: finished job (%s), not trained again", cfg.paths.output_dir, DONE)
            return record["metrics"]
    run_dir, writer = Path(cfg.paths.output_dir), rank_zero_only.rank == 0
    for stale in (DONE, FAILED) if writer else ():
        (run_dir / stale).unlink(missing_ok=True)
    try:
        metrics = train_fn(cfg)
    except Exception:
        if writer:
            write_json(run_dir / FAILED, {**_record(cfg), "error": traceback.format_exc()})
        raise
    if writer:
        write_json(run_dir / DONE, {**_record(cfg), "metrics": metrics})
    return metrics
