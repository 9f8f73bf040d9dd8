"""Re-runnable training jobs: a finished job folder is skipped, an unfinished one resumes.

After training and evaluation, ``done.json`` (metrics, seed, eval tasks, data root, overrides) is
written atomically to the run folder; a job that raises writes ``failed.json`` (the traceback)
instead. With ``ckpt_path=last`` (the sweep configs' default), a folder holding ``done.json`` and
``eval/<task>/results.json`` for every task of ``eval_tasks`` is not trained again: its stored
metrics are returned. Otherwise ``train.py`` resumes from the folder's ``last.ckpt``.
"""

import json
import logging
import os
import tempfile
import traceback
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable, Optional

from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

DONE = "done.json"
FAILED = "failed.json"

log = logging.getLogger(__name__)


def results_path(run_dir: Path, task: str) -> Path:
    """``results.json`` of one evaluation task of a run folder."""
    return Path(run_dir) / "eval" / task / "results.json"


def write_json(path: Path, payload: dict) -> None:
    """Write ``payload`` to ``path`` atomically (temporary file in the same folder, then rename)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(payload, f, indent=2)
            f.write("\n")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _record(cfg: DictConfig) -> dict:
    overrides = list(HydraConfig.get().overrides.task) if HydraConfig.initialized() else []
    return {
        "seed": cfg.get("seed"),
        "eval_tasks": list(cfg.get("eval_tasks") or []),
        "data_root": str(cfg.data.root),
        "overrides": overrides,
        "time": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }


def finished(cfg: DictConfig) -> Optional[dict]:
    """The ``done.json`` record of the run folder when its job is complete for ``cfg``, else None.

    Raises ``ValueError`` when the folder's finished job read another ``data.root`` (the data root is
    not part of a sweep job's folder name).
    """
    run_dir = Path(cfg.paths.output_dir)
    done = run_dir / DONE
    if not done.is_file():
        return None
    record = json.loads(done.read_text())
    if record.get("data_root") != str(cfg.data.root):
        raise ValueError(
            f"{run_dir} holds a finished job on data.root={record.get('data_root')}, not {cfg.data.root}: "
            f"use another sweep_name (or run_name), or delete {done} to train again"
        )
    missing = [task for task in cfg.get("eval_tasks") or [] if not results_path(run_dir, task).is_file()]
    if missing:
        log.info("%s: training finished but no results for %s; resuming to evaluate", run_dir, missing)
        return None
    return record


def run_job(cfg: DictConfig, train_fn: Callable[[DictConfig], dict]) -> dict:
    """``train_fn(cfg)`` unless ``ckpt_path=last`` and the run folder's job is finished (then its
    stored metrics); writes ``done.json`` or, when ``train_fn`` raises, ``failed.json``."""
    if cfg.get("ckpt_path") == "last":
        record = finished(cfg)
        if record is not None:
            log.info("%s: finished job (%s), not trained again", cfg.paths.output_dir, DONE)
            return record["metrics"]
    for stale in (DONE, FAILED):
        (Path(cfg.paths.output_dir) / stale).unlink(missing_ok=True)
    try:
        metrics = train_fn(cfg)
    except Exception:
        # train_fn may move the run to another folder (resuming the latest run): read it afterwards
        run_dir = Path(cfg.paths.output_dir)
        (run_dir / DONE).unlink(missing_ok=True)
        write_json(run_dir / FAILED, {**_record(cfg), "error": traceback.format_exc()})
        raise
    write_json(Path(cfg.paths.output_dir) / DONE, {**_record(cfg), "metrics": metrics})
    return metrics
