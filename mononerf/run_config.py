"""The record of a run's config in its run folder: ``.hydra/config.yaml``, ``hydra.yaml`` and
``overrides.yaml``, the files Hydra writes.

Hydra writes them when it creates the folder, before the job function runs; in a folder that
already holds a run (a resumed training run, a prediction's ``out``), a session that is then
refused (another model config, an earlier prediction without ``overwrite=true``) would replace the
record of the run that made the folder. So ``conf/hydra/default.yaml`` and ``conf/predict.yaml``
set ``hydra.output_subdir: null`` and the entry points call ``record_config`` once their checks
have passed.
"""

from pathlib import Path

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
