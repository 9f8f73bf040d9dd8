"""Common shape of the evaluation protocols."""

from pathlib import Path
from typing import Optional

import torch


class Evaluation:
    """One protocol over a test loader: predictions from a model *or* from a folder of saved ones.

    ``update(batch)`` consumes one batch; ``finish()`` returns ``(metrics, baseline)`` dicts and
    ``meta()`` anything else worth recording with the results.
    With ``export`` set, predictions are written there in the layout of
    :mod:`mononerf.evaluation.io`, which is also what ``predictions`` reads.
    """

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
