"""Deterministic, seeded sequence-level splits and subsets (frames never cross splits)."""

from collections.abc import Iterable, Mapping

import numpy as np


def _shuffled(names: Iterable[str], seed: int, stream: int) -> list[str]:
    ordered = sorted(names)
    order = np.random.default_rng([seed, stream]).permutation(len(ordered))
    return [ordered[i] for i in order]


def split_by_fraction(
    names: Iterable[str], fractions: Mapping[str, float], seed: int, rest: str = "train"
) -> dict[str, list[str]]:
    """Hold out ``round(fraction · n)`` names (at least 1 for a positive fraction) per split of
    ``fractions``; the remaining names go to ``rest``, which always keeps at least one.

    The result depends only on the set of names and ``seed``; each list is sorted.
    """
    shuffled = _shuffled(names, seed, stream=0)
    result, start = {}, 0
    for split, fraction in fractions.items():
        if not 0.0 <= fraction < 1.0:
            raise ValueError(f"{split} fraction must be in [0, 1), got {fraction}")
        wanted = max(1, round(fraction * len(shuffled))) if fraction > 0 else 0
        count = max(0, min(wanted, len(shuffled) - start - 1))
        result[split] = sorted(shuffled[start : start + count])
        start += count
    result[rest] = sorted(shuffled[start:])
    return result


def subset(names: Iterable[str], ratio: float, seed: int) -> list[str]:
    """A seeded fraction ``ratio`` in (0, 1] of ``names`` (at least one), sorted.

    With one seed, a smaller ratio keeps a subset of what a larger ratio keeps.
    """
    if not 0.0 < ratio <= 1.0:
        raise ValueError(f"ratio must be in (0, 1], got {ratio}")
    shuffled = _shuffled(names, seed, stream=1)
    if not shuffled:
        return []
    return sorted(shuffled[: max(1, round(ratio * len(shuffled)))])
