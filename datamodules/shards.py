"""Training clips packed into LitData shards, and a DataModule that streams them.

``convert`` writes the ``train`` and ``val`` clips of a ``VideoDataModule`` (the same sequences,
splits, ratio and clip sampler as the folder reader) into ``<out>/<role>/``, LitData's chunked
format, one item per clip:

    image_<i>     frame i's encoded file, i < N (JPEG / PNG bytes as stored on disk)
    intrinsics    (N, 4) float64 normalised fx/W, fy/H, cx/W, cy/H
    c2w           (N, 4, 4) float64 camera-to-world, OpenCV axes
    timestamps    (N,) float64 seconds
    sequence, frame_ids (JSON list), source_index

Frames are stored once per clip that uses them (about ``clip_length`` times for the default
training clips), so any item can be read on its own. ``<out>/meta.json`` records the options the
clips were drawn with. Resizing happens when reading, so one conversion serves every
``image_size``.

``ShardDataModule`` streams them: ``StreamingDataset`` gives each rank and each worker its own
chunks, shuffles by ``seed`` and the epoch, and ``StreamingDataLoader.state_dict`` (kept in
Lightning checkpoints) resumes a run mid-epoch. Samples equal the folder reader's for the same
clip (``frames_sample`` builds both).
"""

import argparse
import json
import math
import warnings
from functools import partial
from pathlib import Path

import lightning as L
import numpy as np
from litdata import StreamingDataLoader, StreamingDataset, optimize

from datamodules.cli import count
from datamodules.dataset import ClipDataset, collate_samples, frames_sample
from datamodules.errors import DATA_ERRORS, DataConfigError, DataWarning, FrameReadError, format_error
from datamodules.image_io import decode_rgb
from datamodules.sequence import FileSequence
from datamodules.transforms import RESIZE_MODES, augment

FORMAT = "mononerf-clips-1"
ROLES = ("train", "val")


# ------------------------------------------------------------------------------- writing
def clip_record(dataset: ClipDataset, index: int) -> dict | None:
    """The shard item of clip ``index`` of ``dataset``; None (skipped, with a warning) when a frame is unreadable."""
    clip = dataset.clips[index]
    sequence = dataset.sequences[clip.sequence]
    if not isinstance(sequence, FileSequence):
        raise TypeError(f"sequence {sequence.name}: only file-based sequences (RealEstate10K, ScanNet) can be packed")
    frames = list(clip.frames)
    try:
        images = []
        for frame in frames:
            path = sequence.image_paths[frame]
            data = Path(path).read_bytes()
            decode_rgb(data, path)  # the folder reader's checks: unreadable, truncated JPEG
            images.append(data)
    except (FrameReadError, OSError) as err:
        warnings.warn(f"{err}; clip of {sequence.name} not packed", DataWarning, stacklevel=2)
        return None
    return {
        **{f"image_{i}": data for i, data in enumerate(images)},
        "intrinsics": sequence.intrinsics[frames].astype(np.float64),
        "c2w": sequence.c2w[frames].astype(np.float64),
        "timestamps": sequence.timestamps[frames].astype(np.float64),
        "sequence": sequence.name,
        "frame_ids": json.dumps([sequence.frame_ids[frame] for frame in frames]),
        "source_index": int(clip.source_index),
    }


def _record(index: int, dataset: ClipDataset):
    record = clip_record(dataset, index)
    if record is not None:
        yield record


def convert(datamodule, out: str | Path, chunk_bytes: int | str = "64MB", num_workers: int = 1) -> dict:
    """Pack the train and val clips of ``datamodule`` (a ``VideoDataModule``) into ``out``.

    Returns (and writes to ``<out>/meta.json``) the clip counts and the sampling options.
    """
    out = Path(out)
    if out.exists() and any(out.iterdir()) and not (out / "meta.json").is_file():
        raise FileExistsError(f"{out}: not empty and not a shard folder (no meta.json); choose another --to")
    datamodule.setup("fit")
    hp = datamodule.hparams
    meta = {
        "format": FORMAT,
        "complete": False,
        "source": {"kind": hp.kind, "root": str(hp.root)},
        "clips": {key: hp[key] for key in ("clip_length", "interval", "ratio", "seed", "val_fraction")},
        "counts": {},
        "chunks": {},
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / "meta.json").write_text(json.dumps(meta, indent=2) + "\n")  # marks the folder as ours
    for role in ROLES:
        dataset = datamodule.datasets[role]
        if len(dataset) == 0:
            meta["counts"][role] = meta["chunks"][role] = 0
            continue
        optimize(
            fn=partial(_record, dataset=dataset),
            inputs=list(range(len(dataset))),
            output_dir=str(out / role),
            chunk_bytes=chunk_bytes,
            num_workers=num_workers,
            mode="overwrite",
            verbose=False,
        )
        meta["counts"][role] = len(StreamingDataset(str(out / role)))
        meta["chunks"][role] = len(json.loads((out / role / "index.json").read_text())["chunks"])
    meta["complete"] = True
    (out / "meta.json").write_text(json.dumps(meta, indent=2) + "\n")
    return meta


# ------------------------------------------------------------------------------- reading
class ShardClips(StreamingDataset):
    """Clips from ``<shards>/<role>`` as sample dicts (the keys of ``ClipDataset`` without depth);
    with ``mirror``, each mirrored left to right with probability 1/2, with ``colour_jitter`` its
    ``network_images`` colour-jittered with probability 1/2 (``transforms.augment``)."""

    def __init__(
        self,
        input_dir: str | Path,
        image_size: tuple[int, int],
        resize: str = "squash",
        shuffle: bool = False,
        seed: int = 0,
        drop_last: bool | None = None,
        mirror: bool = False,
        colour_jitter: bool = False,
    ):
        if not (Path(input_dir) / "index.json").is_file():
            raise FileNotFoundError(f"{input_dir}: no LitData index.json (convert with `python -m datamodules.convert`)")
        super().__init__(str(input_dir), shuffle=shuffle, seed=seed, drop_last=drop_last)
        self.image_size = (int(image_size[0]), int(image_size[1]))
        self.resize = resize
        self.mirror = mirror
        self.colour_jitter = colour_jitter

    def __getitem__(self, index) -> dict:
        record = super().__getitem__(index)
        frame_ids = json.loads(record["frame_ids"])
        names = [f"{record['sequence']}/{frame} in {self.input_dir.path}" for frame in frame_ids]
        rgbs = [decode_rgb(record[f"image_{i}"], name) for i, name in enumerate(names)]
        sample = frames_sample(
            rgbs,
            record["intrinsics"],
            record["c2w"],
            record["timestamps"],
            record["sequence"],
            frame_ids,
            record["source_index"],
            self.image_size,
            self.resize,
        )
        return augment(sample, self.mirror, self.colour_jitter)


class ShardDataModule(L.LightningDataModule):
    """Train / val loaders over shards written by ``convert`` (``data=shards``).

    Args:
        root: the folder given to ``--to``.
        image_size: working (H, W); resize: "squash" or "crop".
        mirror: the train loader mirrors each clip left to right with probability 1/2 (the
            config sets it).
        colour_jitter: the train loader gives the encoders colour-jittered frames with probability
            1/2 (``transforms.COLOUR_JITTER``).
        batch_size: training batch; eval_batch_size: validation batch.
        num_workers: loader workers (each reads its own chunks). seed: shuffle order.

    Evaluation (``task=depth|pose|nvs``) reads the dataset folders: shards hold training clips only.
    """

    def __init__(
        self,
        root: str,
        image_size: tuple[int, int] = (256, 256),
        resize: str = "squash",
        mirror: bool = False,
        colour_jitter: bool = False,
        batch_size: int = 4,
        eval_batch_size: int = 1,
        num_workers: int = 4,
        seed: int = 0,
    ):
        super().__init__()
        if resize not in RESIZE_MODES:
            raise DataConfigError(f"resize must be one of {RESIZE_MODES}, got {resize!r}")
        meta_path = Path(root) / "meta.json"
        if not meta_path.is_file():
            raise FileNotFoundError(f"data.root={root}: no meta.json; write shards with `python -m datamodules.convert`")
        try:
            self.meta = json.loads(meta_path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError):
            problem = "not readable JSON (a conversion cut off while writing it?); run it again"
            raise format_error(meta_path, None, problem) from None
        if "format" not in self.meta:
            problem = "names no shard format: a dataset's folder, not shards? `python -m datamodules.convert` writes them"
            raise format_error(meta_path, None, problem)
        if self.meta.get("format") != FORMAT:
            raise format_error(meta_path, None, f"format {self.meta.get('format')!r}, this reader reads {FORMAT!r}")
        if not self.meta.get("complete"):
            raise format_error(meta_path, None, "the conversion did not finish; run it again")
        self.save_hyperparameters()
        self.root = Path(root)

    def _check_chunks(self, role: str) -> None:
        """``DatasetFormatError`` naming a chunk of ``role`` that its ``index.json`` lists but that is
        missing or of another size (a copy or a conversion cut off): LitData itself only times out
        waiting for it or fails decoding it, naming neither."""
        index = self.root / role / "index.json"
        try:
            chunks = json.loads(index.read_text())["chunks"]
        except (OSError, ValueError, KeyError, TypeError):
            raise format_error(index, None, "missing or not a LitData index; convert again") from None
        for chunk in chunks:
            path = self.root / role / chunk["filename"]
            size = path.stat().st_size if path.is_file() else None
            if size != chunk["chunk_bytes"]:
                found = "missing" if size is None else f"{size} bytes"
                raise format_error(path, None, f"{found}, index.json lists {chunk['chunk_bytes']} bytes "
                                               "(a copy or a conversion cut off?); copy or convert it again")

    def _loader(self, role: str, batch_size: int, shuffle: bool) -> StreamingDataLoader:
        hp = self.hparams
        train = role == "train"
        self._check_chunks(role)
        dataset = ShardClips(
            self.root / role, hp.image_size, hp.resize, shuffle=shuffle, seed=hp.seed,
            mirror=train and hp.mirror, colour_jitter=train and hp.colour_jitter,
        )
        return StreamingDataLoader(
            dataset, batch_size=batch_size, num_workers=hp.num_workers, collate_fn=collate_samples
        )

    def train_dataloader(self) -> StreamingDataLoader:
        return self._loader("train", self.hparams.batch_size, shuffle=True)

    def val_dataloader(self):
        if not self.meta["counts"].get("val"):
            return []
        return self._loader("val", self.hparams.eval_batch_size, shuffle=False)


# ------------------------------------------------------------------------------- command line
BYTE_UNITS = {"": 1, "b": 1, "k": 10**3, "kb": 10**3, "m": 10**6, "mb": 10**6,
              "g": 10**9, "gb": 10**9, "t": 10**12, "tb": 10**12}


def byte_size(text: str) -> int:
    """argparse type: ``64MB``, ``512k``, ``1.5GB`` or ``1000000`` as a positive number of bytes
    (decimal units, as LitData reads them; its own parser is private and fails only once
    conversion has started)."""
    number = text.strip().lower().rstrip("bkmgt")
    unit = text.strip().lower()[len(number):]
    try:
        value = float(number) * BYTE_UNITS[unit]
    except (ValueError, KeyError):
        value = math.nan
    if not (value >= 1 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"must be a size such as 64MB, 512KB or 1000000 (bytes), got {text!r}")
    return int(value)


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="python -m datamodules.convert",
        description="Pack the training and validation clips of a dataset into LitData shards (data=shards).",
    )
    parser.add_argument("--from", dest="kind", required=True, choices=("re10k", "scannet"), help="dataset layout")
    parser.add_argument("--root", required=True, help="dataset root (as data.root)")
    parser.add_argument("--to", dest="out", required=True, help="output folder of the shards")
    parser.add_argument("--clip-length", type=count(2), default=3, help="frames per clip (>= 2)")
    parser.add_argument("--interval", type=count(1), default=5, help="listed frames between clip frames (>= 1)")
    parser.add_argument("--ratio", type=float, default=1.0, help="fraction of training sequences kept")
    parser.add_argument("--val-fraction", type=float, default=0.05, help="held out as val without a val split")
    parser.add_argument("--split-file", action="append", default=[], metavar="ROLE=PATH", help="ScanNet scene lists")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--chunk-bytes", type=byte_size, default="64MB", help="target chunk size")
    parser.add_argument("--workers", type=count(1), default=1, help="conversion processes")
    return parser.parse_args(argv)


def main(argv=None) -> dict:
    from datamodules.datamodule import VideoDataModule

    args = parse_args(argv)
    split_files = {}
    for item in args.split_file:
        role, sep, path = item.partition("=")
        if not sep or role not in ("train", "val", "test"):
            raise SystemExit(f"--split-file must be ROLE=PATH with ROLE train, val or test; got {item!r}")
        if not Path(path).is_file():
            raise SystemExit(f"--split-file {item}: no such file")
        split_files[role] = path
    if Path(args.out).exists() and not Path(args.out).is_dir():
        raise SystemExit(f"--to {args.out}: exists and is not a folder")
    try:
        datamodule = VideoDataModule(
            kind=args.kind,
            root=args.root,
            split_files=split_files,
            val_fraction=args.val_fraction,
            clip_length=args.clip_length,
            interval=args.interval,
            ratio=args.ratio,
            load_depth=False,
            seed=args.seed,
            num_workers=0,
        )
        meta = convert(datamodule, args.out, args.chunk_bytes, args.workers)
    except (*DATA_ERRORS, FileExistsError) as err:  # they name the file or option: one line, not a traceback
        raise SystemExit(f"{type(err).__name__}: {err}") from None
    print(f"{args.out}: {meta['counts']} clips ({args.kind} at {args.root})")
    return meta
