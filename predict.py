"""Depth, camera trajectory and novel views for your own video:
`python predict.py input=<video | image folder | image> ckpt_path=<ckpt> [out=<folder>] [key=value ...]`.

Options: conf/predict.yaml; outputs: README.md ("Use it on your own video"). Bad input stops with
one line naming the input and the problem.
"""

import re
import sys

import hydra
from omegaconf import DictConfig

from mononerf.predict.errors import PredictError
from mononerf.predict.pipeline import predict
from mononerf.run_config import exit_refused, record_config

LIST_KEYS = re.compile(r"^(intrinsics|size)=([^\[\]'\"]*,[^\[\]'\"]*)$")


def lists_from_commas(argv: list[str]) -> list[str]:
    """``intrinsics=a,b,c,d`` / ``size=H,W`` as Hydra lists (a bare comma would mean a sweep)."""
    return [LIST_KEYS.sub(r"\1=[\2]", arg) for arg in argv]


@hydra.main(version_base="1.3", config_path="conf", config_name="predict")
def main(cfg: DictConfig) -> None:
    try:
        predict(cfg, on_accepted=lambda: record_config(cfg))
    except PredictError as err:
        exit_refused(f"error: {err}")


if __name__ == "__main__":
    sys.argv = lists_from_commas(sys.argv)
    main()
