"""Clip samplers: pure index logic over sequence lengths (no file access).

A ``Clip`` names a sequence by its position in the split's sequence list, the frame indices
(positions in that sequence's list of frames, i.e. listed frames present on disk) and which of
its frames is the source view.
"""

from collections.abc import Iterable, Mapping
from typing import NamedTuple

import numpy as np


class Clip(NamedTuple):
    sequence: int
    frames: tuple[int, ...]
    source_index: int


def training_clips(lengths: Iterable[int], clip_length: int = 3, interval: int = 5) -> list[Clip]:
    """Every window of ``clip_length`` frames spaced ``interval`` frames apart; the middle
    frame (``clip_length // 2``) is the source."""
    if clip_length < 1 or interval < 1:
        raise ValueError("clip_length and interval must be >= 1")
    span = (clip_length - 1) * interval
    return [
        Clip(seq, tuple(range(start, start + span + 1, interval)), clip_length // 2)
        for seq, length in enumerate(lengths)
        for start in range(length - span)
    ]


def pose_clips(
    lengths: Iterable[int],
    clip_length: int = 30,
    max_sequences: int | None = None,
    max_per_sequence: int | None = None,
) -> list[Clip]:
    """Non-overlapping windows of ``clip_length`` consecutive frames (source = first frame).

    Sequences shorter than one window are passed over; ``max_sequences`` keeps the first
    sequences that have a window, ``max_per_sequence`` the first windows of each.
    """
    if clip_length < 2:
        raise ValueError("pose clip_length must be >= 2")
    clips, used = [], 0
    for seq, length in enumerate(lengths):
        starts = range(0, length - clip_length + 1, clip_length)[:max_per_sequence]
        if not starts:
            continue
        if max_sequences is not None and used == max_sequences:
            break
        used += 1
        clips.extend(Clip(seq, tuple(range(start, start + clip_length)), 0) for start in starts)
    return clips


def nvs_pairs(lengths: Iterable[int], gap: int = 5, stride: int = 1) -> list[Clip]:
    """(source, target) pairs with the target ``gap`` frames after the source, a source every
    ``stride`` frames; source_index 0."""
    if gap < 1 or stride < 1:
        raise ValueError("nvs gap and stride must be >= 1")
    return [
        Clip(seq, (source, source + gap), 0)
        for seq, length in enumerate(lengths)
        for source in range(0, length - gap, stride)
    ]


def listed_pairs(
    pairs: Iterable[tuple[str, str, str]], frame_ids: Mapping[str, list[str]]
) -> tuple[list[Clip], int, int]:
    """Clips for (sequence name, source id, target id) triples, ``frame_ids`` mapping each
    sequence name (in split order) to its frame ids. Returns the clips, the number of triples
    whose sequence or frames are not present, and the number whose source is the target, which
    are left out (SynSin's list has 372 of 3 664: copying the source scores them as a perfect
    view, an infinite PSNR)."""
    positions = {
        name: (seq, {fid: i for i, fid in enumerate(ids)})
        for seq, (name, ids) in enumerate(frame_ids.items())
    }
    clips, unmatched, identical = [], 0, 0
    for name, source, target in pairs:
        seq, index = positions.get(name, (None, {}))
        if source not in index or target not in index:
            unmatched += 1
        elif source == target:
            identical += 1
        else:
            clips.append(Clip(seq, (index[source], index[target]), 0))
    return clips, unmatched, identical


def depth_frames(has_depth: Iterable[np.ndarray], stride: int = 1) -> list[Clip]:
    """Single-frame clips of every ``stride``-th frame that has GT depth."""
    if stride < 1:
        raise ValueError("depth stride must be >= 1")
    return [
        Clip(seq, (int(frame),), 0)
        for seq, mask in enumerate(has_depth)
        for frame in np.flatnonzero(mask)[::stride]
    ]
