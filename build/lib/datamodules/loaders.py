"""A training loader that a resumed run continues exactly where the interrupted one stopped.

``EpochShuffleSampler`` draws each epoch's order from the seed and the epoch number (Lightning
calls ``set_epoch``), so the order does not depend on how many epochs one process has run.
``ResumableLoader`` reports the epoch and the batches served in it through ``state_dict``;
Lightning stores that in every checkpoint and hands it back to ``load_state_dict`` on resume, and
the sampler then starts the epoch after those batches.
"""

import torch
from torch.utils.data import DataLoader, RandomSampler


class EpochShuffleSampler(RandomSampler):
    """A permutation of the dataset drawn from ``seed + epoch``; ``start`` skips its first indices
    in the current epoch (set by ``ResumableLoader.load_state_dict``, cleared by a new epoch)."""

    def __init__(self, data_source, seed: int):
        super().__init__(data_source)
        self.seed, self.epoch, self.start = seed, 0, 0

    def set_epoch(self, epoch: int) -> None:
        if epoch != self.epoch:
            self.epoch, self.start = epoch, 0

    def __iter__(self):
        generator = torch.Generator().manual_seed(self.seed + self.epoch)
        order = torch.randperm(len(self.data_source), generator=generator).tolist()
        start, self.start = self.start, 0
        return iter(order[start:])


class ResumableLoader(DataLoader):
    """A ``DataLoader`` over an ``EpochShuffleSampler`` whose position Lightning checkpoints."""

    def __iter__(self):
        self._epoch = getattr(self.sampler, "epoch", 0)
        self._served = getattr(self.sampler, "start", 0) // self.batch_size
        for batch in super().__iter__():
            self._served += 1
            yield batch

    def state_dict(self) -> dict:
        return {"epoch": getattr(self, "_epoch", 0), "batches": getattr(self, "_served", 0)}

    def load_state_dict(self, state: dict) -> None:
        if isinstance(self.sampler, EpochShuffleSampler):  # not after a distributed sampler replaced it
            self.sampler.epoch, self.sampler.start = state["epoch"], state["batches"] * self.batch_size
