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
    hydra_cfg = HydraConfig.instance().cfg  # {"hydra": ...} of this job
    if hydra_cfg is None:
        raise RuntimeError("record_config needs a running Hydra job (an entry point under @hydra.main)")
    folder = Path(hydra_cfg.hydra.runtime.output_dir) / RECORD_DIR
    folder.mkdir(parents=True, exist_ok=True)
    for name, node in (("config.yaml", cfg), ("hydra.yaml", hydra_cfg), ("overrides.yaml", hydra_cfg.hydra.overrides.task)):
        (folder / name).write_text(OmegaConf.to_yaml(node), encoding="utf-8")
    return folder
