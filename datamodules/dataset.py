"""``ClipDataset``: clips of indexed sequences as sample dicts (docs/conventions.md)."""

from collections.abc import Sequence as SequenceOf

import numpy as np
import torch
from torch.utils.data import Dataset

from datamodules.clips import Clip
from datamodules.sequence import Sequence
from datamodules.transforms import DEPTH_SIZES, RESIZE_MODES, crop_box, fit_depth, fit_image, pixel_intrinsics


class ClipDataset(Dataset):
    """One sample per clip.

    Sample keys: ``images`` (N, 3, H, W) float32 in [0, 1]; ``K`` (N, 3, 3) float32 pixel
    intrinsics at (H, W); ``c2w`` (N, 4, 4) float32; ``timestamps`` (N,) float64 seconds;
    ``sequence`` str; ``frame_ids`` list[str]; ``source_index`` int; and, when ``load_depth``
    and every frame of the clip has GT depth, ``depth`` (N, 1, h, w) float32 metres (0 =
    invalid) at (H, W) for ``depth_size="working"`` or at the GT file resolution for "native".
    """

    def __init__(
        self,
        sequences: SequenceOf[Sequence],
        clips: SequenceOf[Clip],
        image_size: tuple[int, int],
        resize: str = "squash",
        depth_size: str = "working",
        load_depth: bool = True,
    ):
        if resize not in RESIZE_MODES:
            raise ValueError(f"resize must be one of {RESIZE_MODES}, got {resize!r}")
        if depth_size not in DEPTH_SIZES:
            raise ValueError(f"depth_size must be one of {DEPTH_SIZES}, got {depth_size!r}")
        self.sequences = list(sequences)
        self.clips = list(clips)
        self.image_size = (int(image_size[0]), int(image_size[1]))
        self.resize = resize
        self.depth_size = depth_size
        self.load_depth = load_depth

    def __len__(self) -> int:
        return len(self.clips)

    def __getitem__(self, index: int) -> dict:
        clip = self.clips[index]
        sequence = self.sequences[clip.sequence]
        frames = list(clip.frames)
        images, intrinsics = [], []
        for frame in frames:
            rgb = sequence.read_image(frame)
            box = crop_box(*rgb.shape[:2], self.image_size, self.resize)
            images.append(fit_image(rgb, box, self.image_size))
            intrinsics.append(
                pixel_intrinsics(sequence.intrinsics[frame], rgb.shape[:2], box, self.image_size)
            )
        sample = {
            "images": torch.stack(images),
            "K": torch.from_numpy(np.stack(intrinsics)).float(),
            "c2w": torch.from_numpy(sequence.c2w[frames]).float(),
            "timestamps": torch.from_numpy(sequence.timestamps[frames].astype(np.float64)),
            "sequence": sequence.name,
            "frame_ids": [sequence.frame_ids[frame] for frame in frames],
            "source_index": clip.source_index,
        }
        if self.load_depth and sequence.has_depth[frames].all():
            sample["depth"] = torch.stack(
                [
                    fit_depth(sequence.read_depth(frame), self.image_size, self.resize, self.depth_size)
                    for frame in frames
                ]
            )
        return sample


def collate_samples(samples: list[dict]) -> dict:
    """Batch sample dicts: tensors gain a leading batch dimension, ``sequence`` and ``frame_ids``
    become lists, ``source_index`` a (B,) int64 tensor. ``depth`` is kept only when every
    sample has it, stacked to (B, N, 1, h, w), or as a list when resolutions differ."""
    batch = {key: torch.stack([s[key] for s in samples]) for key in ("images", "K", "c2w", "timestamps")}
    batch["sequence"] = [s["sequence"] for s in samples]
    batch["frame_ids"] = [s["frame_ids"] for s in samples]
    batch["source_index"] = torch.tensor([s["source_index"] for s in samples], dtype=torch.int64)
    if all("depth" in s for s in samples):
        depths = [s["depth"] for s in samples]
        same_shape = all(d.shape == depths[0].shape for d in depths)
        batch["depth"] = torch.stack(depths) if same_shape else depths
    return batch
