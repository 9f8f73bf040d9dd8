"""The record of a run's config in its run folder: ``.hydra/config.yaml``, ``hydra.yaml`` and
``overrides.yaml``, the files Hydra writes.

Hydra writes them when it creates the folder, before the job function runs; in a folder that
already holds a run (a resumed training run, a prediction's ``out``), a session that is then
refused (another model config, an earlier prediction without ``overwrite=true``) would replace the
record of the run that made the folder. So ``conf/hydra/default.yaml`` and ``conf/predict.yaml``
set ``hydra.output_subdir: null`` and the entry points call ``record_config`` once their checks
have passed. ``exit_refused`` ends a refused session with its reason, in the run's log file too.
"""

import logging
import sys
from pathlib import Path
from typing import NoReturn

from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

RECORD_DIR = ".hydra"


def record_config(cfg: DictConfig) -> Path:
    """Write the job's composed config (``cfg``, without the ``hydra`` node), the Hydra config and
    the command-line overrides to ``<run folder>/.hydra/``, as Hydra does; returns that folder."""
    hydra = HydraConfig.get()  # raises outside a Hydra job
    folder = Path(hydra.runtime.output_dir) / RECORD_DIR
    folder.mkdir(parents=True, exist_ok=True)
    records = {"config.yaml": cfg, "hydra.yaml": HydraConfig.instance().cfg, "overrides.yaml": hydra.overrides.task}
    for name, node in records.items():  # hydra.yaml: the {"hydra": ...} node, as Hydra writes it
        (folder / name).write_text(OmegaConf.to_yaml(node), encoding="utf-8")
    return folder


def exit_refused(message: str) -> NoReturn:
    """End a refused session: ``message`` as the one line on stderr (no traceback) and, as an error
    record, in the run folder's log file (Hydra's ``<task>.log``, which would otherwise be left
    empty, or end with the last session's lines and say nothing of this one)."""
    record = logging.LogRecord("mononerf", logging.ERROR, __file__, 0, message, None, None)
    for handler in logging.getLogger().handlers:
        if isinstance(handler, logging.FileHandler):
            handler.handle(record)
    sys.exit(message)
