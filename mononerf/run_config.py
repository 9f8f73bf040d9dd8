"""The record of a run's config in its run folder: ``.hydra/config.yaml``, ``hydra.yaml`` and
``overrides.yaml``, the files Hydra writes.

Hydra writes them when it creates the folder, before the job function runs; in a folder that
already holds a run (a resumed training run, a prediction's ``out``), an invocation that is then
refused (another model config, an earlier prediction without ``overwrite=true``) would replace the
record of the run that made the folder. So ``conf/hydra/default.yaml`` and ``conf/predict.yaml``
set ``hydra.output_subdir: null`` and the entry points call ``record_config`` once their checks
have passed. ``exit_refused`` ends a refused invocation with its reason, in the run's log file too;
``refusing`` does that for the errors that name the bad input, wherever they are raised.
"""

import logging
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator, NoReturn

from hydra.core.hydra_config import HydraConfig
from hydra.errors import InstantiationException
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
    """End a refused invocation: ``message`` as the one line on stderr (no traceback) and, as an error
    record, in the run folder's log file (Hydra's ``<task>.log``, which would otherwise be left
    empty, or end with the last invocation's lines and say nothing of this one)."""
    record = logging.LogRecord("mononerf", logging.ERROR, __file__, 0, message, None, None)
    for handler in logging.getLogger().handlers:
        if isinstance(handler, logging.FileHandler):
            handler.handle(record)
    sys.exit(message)


def one_line(err: BaseException) -> str:
    """``"<type>: <message>"`` of a refused invocation's error. A DataLoader worker's error comes back
    with the worker's traceback as its message (``Caught <type> in DataLoader worker process N.
    Original Traceback ...``): of that, the last line's message is kept, the one the data layer wrote."""
    message = str(err)
    if message.startswith("Caught ") and "Original Traceback" in message:
        name, separator, original = message.rstrip().splitlines()[-1].partition(": ")
        if separator and name.rsplit(".", 1)[-1] == type(err).__name__:
            message = original
    return f"{type(err).__name__}: {message}"


@contextmanager
def refusing(*errors: type[BaseException]) -> Iterator[None]:
    """Within it, one of ``errors`` (also when Hydra's ``instantiate`` wrapped it, or a DataLoader
    worker raised it) ends the invocation with ``exit_refused(one_line(error))``: one line, no traceback.
    Any other exception propagates."""
    try:
        yield
    except Exception as err:
        cause = err
        while isinstance(cause, InstantiationException) and cause.__cause__ is not None:
            cause = cause.__cause__
        if not isinstance(cause, errors):
            raise
        exit_refused(one_line(cause))
