"""Common shape of the evaluation protocols, and the checks of their options."""

import math
from pathlib import Path
from typing import Any, Optional

import torch

from mononerf.config import ConfigError


def _yaml(value: Any) -> str:
    """``value`` as a config file writes it (null, true, false)."""
    return "null" if value is None else str(value).lower() if isinstance(value, bool) else str(value)


def check_choice(key: str, value: Any, allowed: tuple) -> None:
    """``ConfigError`` naming ``task.<key>`` unless ``value`` is one of ``allowed``."""
    if value not in allowed:
        raise ConfigError(f"task.{key} must be one of {', '.join(map(_yaml, allowed))}; got {value!r}")


def check_depth_range(min_depth: Any, max_depth: Any) -> None:
    """``ConfigError`` unless 0 < ``min_depth`` < ``max_depth`` < inf (``task.min_depth``/``max_depth``)."""
    numbers = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (min_depth, max_depth))
    if not (numbers and 0 < min_depth < max_depth and math.isfinite(max_depth)):
        raise ConfigError(f"task.min_depth/max_depth must satisfy 0 < min_depth < max_depth (metres); got {min_depth!r}/{max_depth!r}")


class Evaluation:
    """One protocol over a test loader: predictions from a model *or* from a folder of saved ones.

    ``update(batch)`` consumes one collated test batch of the protocol's sampler (docs/datasets.md):
    ``images`` (B,N,3,H,W), ``K`` (B,N,3,3), ``c2w`` (B,N,4,4), ``timestamps`` (B,N), ``sequence``,
    ``frame_ids``, and for depth ``depth`` (B,N,1,h,w); ``finish()`` returns ``(metrics, baseline)``
    dicts and ``meta()`` anything else worth recording with the results.
    With ``export`` set, predictions are written there in the layout of
    :mod:`mononerf.evaluation.io`, which is also what ``predictions`` reads.
    """

    @staticmethod
    def check_options(**options) -> None:
        """``ConfigError`` naming the first of the protocol's options (``conf/task/<name>.yaml``) that
        it does not take; the constructor calls it, ``eval.py`` too before loading anything."""

    def __init__(self, model: Optional[torch.nn.Module], predictions: Optional[str], export: Optional[str]):
        if (model is None) == (predictions is None):
            raise ValueError("evaluate either a model or a predictions folder, not both or neither")
        if model is not None:
            model.eval()
        self.model = model
        self.predictions = Path(predictions) if predictions is not None else None
        self.export = Path(export) if export is not None else None
        self.n_samples = 0

    def to(self, device: torch.device) -> "Evaluation":
        """Move the metric objects (``self.metrics`` and ``self.baseline``) to ``device``."""
        self.metrics.to(device)
        self.baseline.to(device)
        return self

    def update(self, batch: dict) -> None:
        raise NotImplementedError

    def finish(self) -> tuple[dict, dict]:
        raise NotImplementedError

    def meta(self) -> dict:
        return {}
