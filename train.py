"""Train MonoNeRF: `python train.py [group=option ...] [key=value ...]`.

See README.md ("Training") for the config groups, resuming and sweeps.
"""

import logging
from pathlib import Path

import hydra
import lightning.pytorch as pl
from hydra.utils import instantiate
from lightning.pytorch.utilities import rank_zero_only
from omegaconf import DictConfig, OmegaConf

from datamodules.errors import DATA_ERRORS
from mononerf.config import ConfigError, build_module, check_resumable, validate
from mononerf.evaluation.runner import evaluate_after_training, load_task
from mononerf.lit.checkpoint_io import CheckpointError
from mononerf.run_config import record_config, refusing
from mononerf.sweep import run_job

log = logging.getLogger("mononerf.train")


def resolve_checkpoint(cfg: DictConfig) -> str | None:
    """Turn ``ckpt_path`` into a file path.

    ``last`` means ``<run folder>/checkpoints/last.ckpt`` (with the default run name that folder is
    the task's most recent timestamped run that has one: ``mononerf.launch.run_id``); none there
    starts afresh.
    """
    ckpt = cfg.get("ckpt_path")
    if ckpt in (None, ""):
        return None
    if ckpt != "last":
        if not Path(ckpt).is_file():
            raise ConfigError(f"ckpt_path: no such checkpoint file: {ckpt}")
        return str(ckpt)
    own = Path(cfg.paths.output_dir) / "checkpoints" / "last.ckpt"
    if own.is_file():
        log.info("resuming %s", own)
        return str(own)
    log.info("ckpt_path=last: no checkpoint yet in %s, starting fresh", own.parent)
    return None


def train(cfg: DictConfig, ckpt_path: str | None) -> dict:
    """Fit the model described by ``cfg`` (from ``ckpt_path`` when given, after the checks of ``main``
    and ``run_job``: ``.hydra/`` then records this invocation); returns the final logged metrics."""
    rank_zero_only(record_config)(cfg)  # one writer (Lightning's DDP processes run this script too)
    pl.seed_everything(cfg.seed, workers=True)
    datamodule = instantiate(cfg.data, _convert_="all")
    module = build_module(cfg)
    callbacks = [instantiate(c) for c in cfg.get("callbacks", {}).values()]
    loggers = [instantiate(c) for c in cfg.get("logger", {}).values()] if cfg.get("logger") else False
    trainer = instantiate(cfg.trainer, callbacks=callbacks, logger=loggers)
    log.info("run folder: %s", cfg.paths.output_dir)
    trainer.fit(module, datamodule=datamodule, ckpt_path=ckpt_path)
    metrics = {k: float(v) for k, v in trainer.callback_metrics.items()}
    if cfg.get("eval_tasks") and trainer.is_global_zero:  # once, not on every DDP process
        last = Path(cfg.paths.output_dir) / "checkpoints" / "last.ckpt"
        metrics.update(evaluate_after_training(cfg, str(last)))
    return metrics


@hydra.main(version_base="1.3", config_path="conf", config_name="train")
def main(cfg: DictConfig) -> float | None:
    OmegaConf.set_struct(cfg, True)
    with refusing(ConfigError, CheckpointError, *DATA_ERRORS):  # one line, not Hydra's traceback
        validate(cfg)
        for name in cfg.get("eval_tasks") or []:  # known, with valid defaults: before training, not after
            load_task(name)
        ckpt_path = resolve_checkpoint(cfg)
        if ckpt_path is not None:  # also before a finished run's stored metrics are returned
            check_resumable(cfg, ckpt_path, own_run=cfg.ckpt_path == "last")
        metrics = run_job(cfg, lambda job_cfg: train(job_cfg, ckpt_path))
    return metrics.get("val/loss")


if __name__ == "__main__":
    main()
