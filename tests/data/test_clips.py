"""Clip samplers and sequence-level splits (pure index logic)."""

import numpy as np
import pytest

from datamodules.clips import Clip, depth_frames, listed_pairs, nvs_pairs, pose_clips, training_clips
from datamodules.splits import split_by_fraction, subset


def test_training_clips_interval_and_middle_source():
    clips = training_clips([12, 10, 11], clip_length=3, interval=5)
    assert clips == [Clip(0, (0, 5, 10), 1), Clip(0, (1, 6, 11), 1), Clip(2, (0, 5, 10), 1)]
    five = training_clips([9], clip_length=5, interval=2)
    assert five == [Clip(0, (0, 2, 4, 6, 8), 2)]
    assert len(training_clips([100], 3, 1)) == 98


def test_pose_clips_consecutive_non_overlapping():
    clips = pose_clips([95, 20, 60, 30], clip_length=30)
    assert [(c.sequence, c.frames[0]) for c in clips] == [(0, 0), (0, 30), (0, 60), (2, 0), (2, 30), (3, 0)]
    assert all(c.frames == tuple(range(c.frames[0], c.frames[0] + 30)) and c.source_index == 0 for c in clips)
    first = pose_clips([95, 20, 60, 30], clip_length=30, max_sequences=2, max_per_sequence=1)
    assert [(c.sequence, c.frames[0]) for c in first] == [(0, 0), (2, 0)]  # sequence 1 is too short


def test_nvs_pairs_gap_and_stride():
    assert nvs_pairs([8, 3], gap=5) == [Clip(0, (0, 5), 0), Clip(0, (1, 6), 0), Clip(0, (2, 7), 0)]
    assert nvs_pairs([20], gap=5, stride=7) == [Clip(0, (0, 5), 0), Clip(0, (7, 12), 0), Clip(0, (14, 19), 0)]


def test_listed_pairs_match_frame_ids():
    frame_ids = {"a": ["100", "200", "300"], "b": ["5", "6"]}
    clips, unmatched, identical = listed_pairs(
        [("b", "6", "5"), ("a", "100", "300"), ("a", "100", "999"), ("c", "1", "2"), ("a", "200", "200")], frame_ids
    )
    assert clips == [Clip(1, (1, 0), 0), Clip(0, (0, 2), 0)] and unmatched == 2 and identical == 1


def test_depth_frames_only_with_gt_and_stride():
    masks = [np.array([True, False, True, True, True]), np.array([False, False])]
    assert depth_frames(masks) == [Clip(0, (0,), 0), Clip(0, (2,), 0), Clip(0, (3,), 0), Clip(0, (4,), 0)]
    assert depth_frames(masks, stride=2) == [Clip(0, (0,), 0), Clip(0, (3,), 0)]


def test_ratio_deterministic_nested_at_least_one():
    names = [f"seq{i:03d}" for i in range(40)]
    half = subset(names, 0.5, seed=1)
    assert len(half) == 20 and half == subset(list(reversed(names)), 0.5, seed=1)
    assert set(subset(names, 0.25, seed=1)) <= set(half)
    assert half != subset(names, 0.5, seed=2)
    assert len(subset(names, 0.001, seed=1)) == 1 and subset(names, 1.0, seed=1) == names
    with pytest.raises(ValueError):
        subset(names, 0.0, seed=1)


def test_splits_disjoint_and_deterministic():
    names = [f"scene{i:04d}_00" for i in range(50)]
    parts = split_by_fraction(names, {"val": 0.1, "test": 0.2}, seed=0)
    assert [len(parts[k]) for k in ("val", "test", "train")] == [5, 10, 35]
    assert sorted(sum(parts.values(), [])) == names
    assert parts == split_by_fraction(names[::-1], {"val": 0.1, "test": 0.2}, seed=0)
    tiny = split_by_fraction(["a", "b"], {"val": 0.05}, seed=0)
    assert len(tiny["val"]) == 1 and len(tiny["train"]) == 1
    assert split_by_fraction(["a"], {"val": 0.5}, seed=0) == {"val": [], "train": ["a"]}
