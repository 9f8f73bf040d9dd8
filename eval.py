"""Evaluate MonoNeRF: `python eval.py task=<depth|pose|nvs> ckpt_path=<ckpt> data=<dataset> [key=value ...]`.

`predictions=<folder>` evaluates saved predictions instead of a checkpoint; `export=true` saves the
model's predictions. Protocols, options and output files: docs/evaluation.md.
"""

import hydra
from omegaconf import DictConfig

from datamodules.errors import DATA_ERRORS
from mononerf.config import ConfigError
from mononerf.evaluation.io import PredictionError
from mononerf.evaluation.runner import evaluate
from mononerf.lit.checkpoint_io import CheckpointError
from mononerf.run_config import record_config, refusing


@hydra.main(version_base="1.3", config_path="conf", config_name="eval")
def main(cfg: DictConfig) -> None:
    record_config(cfg)  # a new run folder per evaluation (run_name holds the start time): nothing to refuse
    with refusing(ConfigError, CheckpointError, PredictionError, *DATA_ERRORS):  # one line, not Hydra's traceback
        evaluate(cfg)


if __name__ == "__main__":
    main()
