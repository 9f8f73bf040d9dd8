"""``VideoDataModule``: RealEstate10K-layout, ScanNet and NYU data as Lightning loaders.

Roles and samplers:

* ``train``: training clips (``clip_length`` frames, ``interval`` listed frames apart, middle
  frame = source) from a seeded fraction ``ratio`` of the training sequences; shuffled.
* ``val``: clips of the validation sequences for ``val_task``; in order.
* ``test``: samples for ``task``: ``train`` clips, ``depth`` single frames with GT depth,
  ``pose`` windows of ``pose_clip_length`` consecutive frames, ``nvs`` (source, target) pairs;
  in order.

Splits are by sequence. RealEstate10K uses its split folders; without a ``val_split`` folder a
seeded ``val_fraction`` of the usable training sequences is held out. ScanNet uses one scene
list per split from ``split_files`` or, for splits without a file, a seeded split of the other
scene folders by ``val_fraction`` / ``test_fraction``. NYU is test-only (``split_files.test`` =
``splits.mat``).

A clip with an unreadable frame is replaced by the next readable one in the train and val loaders
(``DataWarning``); the test loader stops with ``FrameReadError``, so that an evaluation never
silently changes its sample set. The training order is a function of ``seed`` and the epoch, and
a run resumed from a mid-epoch checkpoint continues with the batches it had not seen.
"""

import copy
import logging
import warnings
from collections.abc import Mapping
from pathlib import Path

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader

from datamodules import nyu, re10k, scannet
from datamodules.clips import Clip, depth_frames, listed_pairs, nvs_pairs, pose_clips, training_clips
from datamodules.dataset import ClipDataset, collate_samples
from datamodules.errors import DataConfigError, DataWarning
from datamodules.loaders import EpochShuffleSampler, ResumableLoader
from datamodules.sequence import Sequence, SplitReport, first_labels
from datamodules.splits import split_by_fraction, subset
from datamodules.transforms import DEPTH_SIZES, RESIZE_MODES

log = logging.getLogger(__name__)

KINDS = ("re10k", "scannet", "nyu")
TASKS = ("train", "depth", "pose", "nvs")
ROLES = ("train", "val", "test")
STAGE_ROLES = {"fit": ("train", "val"), "validate": ("val",), "test": ("test",), "predict": ("test",)}


class VideoDataModule(L.LightningDataModule):
    """Sequence index, clip sampling and loaders for one dataset (see module docstring).

    Args:
        kind: "re10k" (also the synthetic data), "scannet" or "nyu".
        root: dataset root (NYU: the labeled ``.mat`` or a folder of PNG pairs).
        frames_root, cameras_root, depth_root: RealEstate10K roots (defaults
            ``<root>/frames``, ``<root>``, ``<root>/depth``).
        train_split, val_split, test_split: split folder names (RealEstate10K) / NYU split names.
        split_files: per role ("train", "val", "test"), a scene list (ScanNet) or splits.mat (NYU).
        val_fraction, test_fraction: seeded held-out fractions when a split has no folder / file.
        image_size: working (H, W). resize: "squash" or "crop" (centre crop to W/H, then resize).
        depth_size: "working" (nearest-resized to (H, W)) or "native" (GT file resolution).
        load_depth: add GT depth to samples whose frames all have it.
        clip_length, interval: training clips. ratio: fraction (0, 1] of training sequences kept.
        mirror: the train loader mirrors each clip left to right with probability 1/2
            (``transforms.mirror_clip``: images, depth, intrinsics and poses together); the
            configs set it, the default ``False`` reads a dataset as it is.
        colour_jitter: the train loader's clips also carry ``network_images``, what the encoders
            see: with probability 1/2 their frames with one random colour change, monodepth2's
            (``transforms.COLOUR_JITTER``); the losses compare with ``images``.
        task: sampler of the test loader; val_task: sampler of the val loader.
        pose_clip_length, pose_max_sequences, pose_clips_per_sequence: pose-evaluation windows.
        nvs_gap, nvs_stride: target offset and source step of NVS pairs; nvs_pair_list: a
            MINE JSON-lines or SynSin text pair list used instead; nvs_target_key: its JSON key.
        depth_stride: keep every n-th frame with GT depth for the depth task.
        depth_units: value per metre of the GT depth PNGs (RealEstate10K layout, ScanNet, NYU PNG
            folder; the NYU ``.mat`` holds metres). fps: frame rate of ScanNet / NYU frame indices
            for timestamps (RealEstate10K timestamps come from its camera files).
        batch_size: training batch; eval_batch_size: val / test batch.
        num_workers: DataLoader workers. seed: splits, ratio and training shuffle order.
    """

    def __init__(
        self,
        kind: str,
        root: str,
        frames_root: str | None = None,
        cameras_root: str | None = None,
        depth_root: str | None = None,
        train_split: str = "train",
        val_split: str = "val",
        test_split: str = "test",
        split_files: Mapping[str, str | None] | None = None,
        val_fraction: float = 0.05,
        test_fraction: float = 0.0,
        image_size: tuple[int, int] = (256, 256),
        resize: str = "squash",
        depth_size: str = "working",
        load_depth: bool = True,
        clip_length: int = 3,
        interval: int = 5,
        ratio: float = 1.0,
        mirror: bool = False,
        colour_jitter: bool = False,
        task: str = "train",
        val_task: str = "train",
        pose_clip_length: int = 30,
        pose_max_sequences: int | None = None,
        pose_clips_per_sequence: int | None = None,
        nvs_gap: int = 5,
        nvs_stride: int = 1,
        nvs_pair_list: str | None = None,
        nvs_target_key: str = "tgt_img_obj_5_frames",
        depth_stride: int = 1,
        depth_units: float = 1000.0,
        fps: float = 30.0,
        batch_size: int = 4,
        eval_batch_size: int = 1,
        num_workers: int = 4,
        seed: int = 0,
    ):
        super().__init__()
        for name, value, allowed in (
            ("kind", kind, KINDS),
            ("task", task, TASKS),
            ("val_task", val_task, TASKS),
            ("resize", resize, RESIZE_MODES),
            ("depth_size", depth_size, DEPTH_SIZES),
        ):
            if value not in allowed:
                raise DataConfigError(f"{name} must be one of {allowed}, got {value!r}")
        if not 0.0 < ratio <= 1.0:
            raise DataConfigError(f"ratio must be in (0, 1], got {ratio}")
        self.save_hyperparameters()
        self.kind = kind
        self.root = Path(root)
        self.split_names = {"train": train_split, "val": val_split, "test": test_split}
        self.split_files = {role: path for role, path in dict(split_files or {}).items() if path}
        self.image_size = (int(image_size[0]), int(image_size[1]))
        self.layout = re10k.Re10kLayout.from_root(root, frames_root, cameras_root, depth_root)
        self.tasks = {"train": "train", "val": val_task, "test": task}
        self.datasets: dict[str, ClipDataset] = {}
        self.reports: dict[str, SplitReport] = {}
        self._folders: dict[str, tuple[list[Sequence], SplitReport]] = {}
        self._split_contents: dict[str, scannet.SplitFile] = {}

    # ----------------------------------------------------------------- indexing
    def _re10k_folder(self, folder: str) -> tuple[list[Sequence], SplitReport]:
        if folder not in self._folders:
            report = SplitReport(folder)
            names = self.layout.sequence_names(folder)
            sequences = re10k.load_sequences(self.layout, folder, names, report, self.hparams.depth_units)
            self._folders[folder] = sequences, report
        sequences, report = self._folders[folder]
        return sequences, copy.deepcopy(report)

    def _re10k_sequences(self, role: str) -> tuple[list[Sequence], SplitReport]:
        if role == "test" or self.layout.has_split(self.split_names["val"]):
            return self._re10k_folder(self.split_names[role])
        train_folder = self.split_names["train"]
        sequences, folder_report = self._re10k_folder(train_folder)
        names = [s.name for s in sequences]
        held = split_by_fraction(names, {"val": self.hparams.val_fraction}, self.hparams.seed)
        if role == "train":
            report = folder_report
            report.notes.append(f"{len(held['val'])} sequences held out as val")
        else:
            report = SplitReport(f"held out of {train_folder}")
        keep = set(held[role])
        return [s for s in sequences if s.name in keep], report

    def _scannet_sequences(self, role: str) -> tuple[list[Sequence], SplitReport]:
        hp = self.hparams
        if role in self.split_files:
            names = self._split_file(role).scenes
            report = SplitReport(str(self.split_files[role]))
        else:
            listed = {name for listing in self.split_files for name in self._split_file(listing).scenes}
            others = [name for name in scannet.find_scenes(self.root) if name not in listed]
            fractions = {r: hp[f"{r}_fraction"] for r in ("val", "test") if r not in self.split_files}
            names = split_by_fraction(others, fractions, hp.seed)[role]
            report = SplitReport(f"seeded split of {len(others)} scenes")
        sequences = scannet.load_scenes(self.root, names, report, hp.depth_units, hp.fps)
        return sequences, report

    def _nyu_sequences(self, role: str) -> tuple[list[Sequence], SplitReport]:
        hp = self.hparams
        if role != "test":
            raise DataConfigError("NYU Depth v2 is evaluation-only: use task=depth with the test loader")
        if self.root.is_dir():
            splits = self.split_files.get("test")
            if splits is not None and Path(splits).is_file():  # conf/data/nyu.yaml names one by default
                raise DataConfigError(
                    f"split_files.test={splits}: a splits.mat selects frames of the labeled .mat, but root={self.root} "
                    "is a folder of PNG pairs, which is evaluated whole; set split_files.test=null or point root at the .mat"
                )
            sequence = nyu.load_png_folder(self.root, hp.depth_units, hp.fps)
            return [sequence], SplitReport(self.root.name)
        split = self.split_names["test"]
        sequence = nyu.load_mat(self.root, self.split_files.get("test"), split, hp.fps)
        return [sequence], SplitReport(split)

    def _split_file(self, role: str) -> scannet.SplitFile:
        """``role``'s ScanNet split file, read once."""
        if role not in self._split_contents:
            self._split_contents[role] = scannet.read_split_file(self.split_files[role])
        return self._split_contents[role]

    def _listed_frames(self, role: str) -> dict[str, set[str]] | None:
        """scene → frame ids of ``role``'s ScanNet split file when it lists frames, else None."""
        if self.kind != "scannet" or role not in self.split_files:
            return None
        return self._split_file(role).frames

    def _clips(self, sequences: list[Sequence], role: str, report: SplitReport) -> list[Clip]:
        hp, task, listed = self.hparams, self.tasks[role], self._listed_frames(role)
        if listed is not None and task != "depth":
            report.notes.append(f"the frames listed in {self.split_files[role]} select their scenes, used whole")
        lengths = [len(s) for s in sequences]
        if task == "train":
            return training_clips(lengths, hp.clip_length, hp.interval)
        if task == "pose":
            return pose_clips(lengths, hp.pose_clip_length, hp.pose_max_sequences, hp.pose_clips_per_sequence)
        if task == "depth":
            chosen = [np.ones(len(s), dtype=bool) for s in sequences]
            if listed is not None:
                chosen = self._listed_masks(sequences, listed, self.split_files[role], report)
            self._report_frames_without_depth(sequences, chosen, report)
            return depth_frames([np.asarray(s.has_depth) & mask for s, mask in zip(sequences, chosen)], hp.depth_stride)
        if hp.nvs_pair_list is None:
            return nvs_pairs(lengths, hp.nvs_gap, hp.nvs_stride)
        pairs = re10k.read_pair_list(hp.nvs_pair_list, hp.nvs_target_key)
        clips, unmatched, identical = listed_pairs(pairs, {s.name: s.frame_ids for s in sequences})
        if unmatched:
            warnings.warn(
                f"{unmatched} of {len(pairs)} pairs of {hp.nvs_pair_list} name frames not in the "
                f"{report.split}; skipping them",
                DataWarning,
                stacklevel=2,
            )
            report.notes.append(f"{unmatched} listed pairs not found")
        if identical:
            log.info("%d of the %d pairs of %s have the target as source; left out", identical, len(pairs), hp.nvs_pair_list)
            report.notes.append(f"{identical} listed pairs with the target as source left out")
        return clips

    @staticmethod
    def _listed_masks(
        sequences: list[Sequence], listed: dict[str, set[str]], path: str, report: SplitReport
    ) -> list[np.ndarray]:
        """Per sequence, a (frames,) bool mask of the frames ``listed`` names; a warning (and a note
        in ``report``) for listed frames that are not frames of their scene."""
        masks = [np.isin(s.frame_ids, sorted(listed.get(s.name, ()))) for s in sequences]
        found = {(s.name, s.frame_ids[i]) for s, mask in zip(sequences, masks) for i in np.flatnonzero(mask)}
        absent = sorted(f"{scene}/{frame}" for scene, frames in listed.items() for frame in frames if (scene, frame) not in found)
        if absent:
            total = sum(map(len, listed.values()))
            warnings.warn(
                f"{len(absent)} of the {total} frames listed in {path} are not frames of their scene "
                f"(no colour frame, or no valid pose); skipping them ({first_labels(absent)})",
                DataWarning,
                stacklevel=3,
            )
            report.notes.append(f"{len(absent)} listed frames not found")
        return masks

    @staticmethod
    def _report_frames_without_depth(sequences: list[Sequence], chosen: list[np.ndarray], report: SplitReport) -> None:
        """Warn about (and count in ``report``) the ``chosen`` frames the depth task cannot score: no GT depth file."""
        missing = [
            f"{s.name}/{s.frame_ids[i]}"
            for s, mask in zip(sequences, chosen)
            for i in np.flatnonzero(mask & ~np.asarray(s.has_depth))
        ]
        if missing:
            warnings.warn(
                f"depth task: {len(missing)} frames of the {report.split} have no GT depth file and are not scored ({first_labels(missing)})",
                DataWarning,
                stacklevel=3,
            )
            report.skipped_frames["without a GT depth file"] += len(missing)

    def _build(self, role: str) -> ClipDataset:
        hp = self.hparams
        load = {
            "re10k": self._re10k_sequences,
            "scannet": self._scannet_sequences,
            "nyu": self._nyu_sequences,
        }
        sequences, report = load[self.kind](role)
        if role == "train" and hp.ratio < 1.0:
            kept = set(subset([s.name for s in sequences], hp.ratio, hp.seed))
            report.notes.append(f"ratio {hp.ratio}: {len(kept)} of {len(sequences)} sequences kept")
            sequences = [s for s in sequences if s.name in kept]
        clips = self._clips(sequences, role, report)
        used = len({clip.sequence for clip in clips})
        if used < len(sequences):
            report.skipped_sequences[f"yielding no {self.tasks[role]} sample"] += len(sequences) - used
        report.sequences, report.frames, report.samples = used, sum(map(len, sequences)), len(clips)
        self.reports[role] = report
        if not clips and role != "val":
            hint = self._span_hint(self.tasks[role], sequences) or self._split_hint(role, sequences)
            raise DataConfigError(f"no {self.tasks[role]} samples for the {role} loader{hint}.\n{self.summary()}")
        skip = role != "test"
        train = role == "train"
        return ClipDataset(
            sequences, clips, self.image_size, hp.resize, hp.depth_size, hp.load_depth, skip,
            mirror=train and hp.mirror, colour_jitter=train and hp.colour_jitter,
        )

    def _span_hint(self, task: str, sequences: list[Sequence]) -> str:
        """Why no sequence holds a ``task`` sample, when their length is the reason ("" otherwise)."""
        hp = self.hparams
        spans = {
            "train": ((hp.clip_length - 1) * hp.interval + 1, f"clip_length={hp.clip_length}, interval={hp.interval}"),
            "pose": (hp.pose_clip_length, f"pose_clip_length={hp.pose_clip_length}"),
            "nvs": (hp.nvs_gap + 1, f"nvs_gap={hp.nvs_gap}"),
        }
        if task not in spans or not sequences or (task == "nvs" and hp.nvs_pair_list):
            return ""
        (span, keys), longest = spans[task], max(map(len, sequences))
        if longest >= span:
            return ""
        count = len(sequences)
        return f": a sample spans {span} listed frames (data {keys}), the longest of {count} sequences has {longest}"

    def _split_hint(self, role: str, sequences: list[Sequence]) -> str:
        """Why a ScanNet split has no scene, when its split file is empty or its seeded split left
        none ("" otherwise)."""
        if self.kind != "scannet" or sequences:
            return ""
        if role in self.split_files:
            path = self.split_files[role]
            return "" if self._split_file(role).scenes else f": its split file {path} lists no scene"
        return f": the seeded split left no scene for it; list the scenes in a file and pass data.split_files.{role}=<file>"

    # ---------------------------------------------------------------- lightning
    def setup(self, stage: str | None = None) -> None:
        roles = STAGE_ROLES.get(stage, ("test",) if self.kind == "nyu" else ROLES)
        built = [role for role in roles if role not in self.datasets]
        for role in built:
            self.datasets[role] = self._build(role)
        if built:
            log.info("%s", self.summary())

    def summary(self) -> str:
        """Per-split sequences, frames and samples found, and what was skipped and why."""
        (height, width), hp = self.image_size, self.hparams
        lines = [f"{self.kind} data at {self.root}: {height}x{width} ({hp.resize}), depth {hp.depth_size}"]
        for role, report in self.reports.items():
            lines.append(f"  {role} ({report.split}; {self.tasks[role]} samples): {report}")
        return "\n".join(lines)

    def _loader(self, role: str, batch_size: int, shuffle: bool) -> DataLoader:
        """Loader of ``role``; shuffled ones resume mid-epoch. Every loader has its own generator,
        so creating its iterator never draws from the global RNG."""
        if role not in self.datasets:
            self.setup({"train": "fit", "val": "validate", "test": "test"}[role])
        dataset, workers, seed = self.datasets[role], self.hparams.num_workers, self.hparams.seed
        options = dict(
            batch_size=batch_size,
            num_workers=workers,
            collate_fn=collate_samples,
            pin_memory=torch.cuda.is_available(),
            persistent_workers=workers > 0,
            generator=torch.Generator().manual_seed(seed),
        )
        if shuffle:
            return ResumableLoader(dataset, sampler=EpochShuffleSampler(dataset, seed), **options)
        return DataLoader(dataset, **options)

    def train_dataloader(self) -> DataLoader:
        return self._loader("train", self.hparams.batch_size, shuffle=True)

    def val_dataloader(self) -> DataLoader:
        return self._loader("val", self.hparams.eval_batch_size, shuffle=False)

    def test_dataloader(self) -> DataLoader:
        return self._loader("test", self.hparams.eval_batch_size, shuffle=False)
