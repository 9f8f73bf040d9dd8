"""``ClipDataset``: clips of indexed sequences as sample dicts (docs/conventions.md)."""

import warnings
from collections.abc import Sequence as SequenceOf

import numpy as np
import torch
from torch.utils.data import Dataset

from datamodules.clips import Clip
from datamodules.errors import DataWarning, FrameReadError
from datamodules.sequence import Sequence
from datamodules.transforms import DEPTH_SIZES, RESIZE_MODES, augment, crop_box, fit_depth, fit_image, pixel_intrinsics

DEPTH_ASPECT_TOLERANCE = 0.02  # ScanNet: depth 640x480 for colour 1296x968, 0.4% apart


class ClipDataset(Dataset):
    """One sample per clip.

    Sample keys: ``images`` (N, 3, H, W) float32 in [0, 1]; ``K`` (N, 3, 3) float32 pixel
    intrinsics at (H, W); ``c2w`` (N, 4, 4) float32; ``timestamps`` (N,) float64 seconds;
    ``sequence`` str; ``frame_ids`` list[str]; ``source_index`` int; and, when ``load_depth``
    and every frame of the clip has GT depth, ``depth`` (N, 1, h, w) float32 metres (0 =
    invalid) at (H, W) for ``depth_size="working"`` or at the GT file resolution for "native".
    ``mirror`` and ``colour_jitter`` augment the clips (``transforms.augment``); with
    ``colour_jitter`` a sample also has ``network_images`` (N, 3, H, W), the frames the encoders see.

    A frame that cannot be read (corrupt, truncated or missing image; depth map that is not 16-bit,
    or whose aspect ratio differs from its colour frame's) raises ``FrameReadError`` naming the
    file; with ``skip_unreadable`` the next readable clip is returned instead, with a
    ``DataWarning``, and ``FrameReadError`` is raised only when no clip can be read.
    """

    def __init__(
        self,
        sequences: SequenceOf[Sequence],
        clips: SequenceOf[Clip],
        image_size: tuple[int, int],
        resize: str = "squash",
        depth_size: str = "working",
        load_depth: bool = True,
        skip_unreadable: bool = False,
        mirror: bool = False,
        colour_jitter: bool = False,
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
        self.skip_unreadable = skip_unreadable
        self.mirror = mirror
        self.colour_jitter = colour_jitter

    def __len__(self) -> int:
        return len(self.clips)

    def __getitem__(self, index: int) -> dict:
        if not -len(self.clips) <= index < len(self.clips):
            raise IndexError(f"clip index {index} out of range for {len(self.clips)} clips")
        if not self.skip_unreadable:
            return self._sample(self.clips[index])
        for offset in range(len(self.clips)):
            clip = self.clips[(index + offset) % len(self.clips)]
            try:
                return self._sample(clip)
            except FrameReadError as err:
                name = self.sequences[clip.sequence].name
                warnings.warn(f"{err}; skipping a clip of {name}", DataWarning, stacklevel=2)
        raise FrameReadError(f"none of the {len(self.clips)} clips could be read (see the warnings above)")

    def _sample(self, clip: Clip) -> dict:
        sequence = self.sequences[clip.sequence]
        frames = list(clip.frames)
        rgbs = [sequence.read_image(frame) for frame in frames]
        sample = frames_sample(
            rgbs,
            sequence.intrinsics[frames],
            sequence.c2w[frames],
            sequence.timestamps[frames],
            sequence.name,
            [sequence.frame_ids[frame] for frame in frames],
            clip.source_index,
            self.image_size,
            self.resize,
        )
        sizes = [rgb.shape[:2] for rgb in rgbs]
        if self.load_depth and sequence.has_depth[frames].all():
            sample["depth"] = self._depths(sequence, frames, sizes)
        return augment(sample, self.mirror, self.colour_jitter)

    def _depths(self, sequence: Sequence, frames: list[int], image_sizes: list[tuple[int, int]]):
        """(N, 1, h, w) GT depth of a clip's frames. Each map must have its colour frame's aspect
        ratio (to ``DEPTH_ASPECT_TOLERANCE``); kept at native size, the maps of a clip must agree."""
        maps = [sequence.read_depth(frame) for frame in frames]
        for frame, depth, (height, width) in zip(frames, maps, image_sizes):
            name, (h, w) = sequence.depth_file(frame), depth.shape
            if abs(w * height / (h * width) - 1.0) > DEPTH_ASPECT_TOLERANCE:
                raise FrameReadError(f"{name}: depth map {h}x{w} does not match its {height}x{width} frame's aspect")
            if self.depth_size == "native" and depth.shape != maps[0].shape:
                raise FrameReadError(f"{name}: depth map {h}x{w} differs in size from the first of its clip")
        return torch.stack([fit_depth(depth, self.image_size, self.resize, self.depth_size) for depth in maps])


def frames_sample(
    rgbs: list[np.ndarray],
    intrinsics: np.ndarray,
    c2w: np.ndarray,
    timestamps: np.ndarray,
    sequence: str,
    frame_ids: list[str],
    source_index: int,
    image_size: tuple[int, int],
    resize: str,
) -> dict:
    """The sample dict of a clip (keys as in ``ClipDataset``, without depth) from its decoded frames.

    Args:
        rgbs: N (h, w, 3) uint8 frames at their native size; intrinsics: (N, 4) normalised;
        c2w: (N, 4, 4) camera-to-world, OpenCV axes; timestamps: (N,) seconds.
    """
    images, K = [], []
    for rgb, normalised in zip(rgbs, intrinsics):
        box = crop_box(*rgb.shape[:2], image_size, resize)
        images.append(fit_image(rgb, box, image_size))
        K.append(pixel_intrinsics(normalised, rgb.shape[:2], box, image_size))
    return {
        "images": torch.stack(images),
        "K": torch.from_numpy(np.stack(K)).float(),
        "c2w": torch.from_numpy(np.asarray(c2w)).float(),
        "timestamps": torch.from_numpy(np.asarray(timestamps).astype(np.float64)),
        "sequence": sequence,
        "frame_ids": list(frame_ids),
        "source_index": int(source_index),
    }


def collate_samples(samples: list[dict]) -> dict:
    """Batch sample dicts: tensors gain a leading batch dimension, ``sequence`` and ``frame_ids``
    become lists, ``source_index`` a (B,) int64 tensor. ``depth`` is kept only when every
    sample has it, stacked to (B, N, 1, h, w), or as a list when resolutions differ;
    ``network_images`` (training clips with colour jitter) when every sample has it."""
    keys = ["images", "K", "c2w", "timestamps"]
    if all("network_images" in s for s in samples):
        keys.append("network_images")
    batch = {key: torch.stack([s[key] for s in samples]) for key in keys}
    batch["sequence"] = [s["sequence"] for s in samples]
    batch["frame_ids"] = [s["frame_ids"] for s in samples]
    batch["source_index"] = torch.tensor([s["source_index"] for s in samples], dtype=torch.int64)
    if all("depth" in s for s in samples):
        depths = [s["depth"] for s in samples]
        same_shape = all(d.shape == depths[0].shape for d in depths)
        batch["depth"] = torch.stack(depths) if same_shape else depths
    return batch
