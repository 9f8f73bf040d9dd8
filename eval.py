"""Evaluate MonoNeRF: `python eval.py task=<depth|pose|nvs> ckpt_path=<ckpt> data=<dataset> [key=value ...]`.

`predictions=<folder>` evaluates saved predictions instead of a checkpoint; `export=true` saves the
model's predictions. Protocols, options and output files: docs/evaluation.md.
"""

import hydra
from omegaconf import DictConfig

from mononerf.evaluation.runner import evaluate


@hydra.main(version_base="1.3", config_path="conf", config_name="eval")
def main(cfg: DictConfig) -> None:
    evaluate(cfg)


if __name__ == "__main__":
    main()
