"""LitData shards: the converter keeps every clip of the folder reader, bit for bit, and the
streaming loader resumes mid-epoch."""

import argparse
import json

import pytest
import torch

from datamodules.datamodule import VideoDataModule
from datamodules.shards import ShardClips, ShardDataModule, main as convert_main, byte_size

SIZE = (32, 32)


def key(sample) -> tuple:
    return sample["sequence"], tuple(sample["frame_ids"])


@pytest.fixture(scope="module")
def shards(synthetic_root, tmp_path_factory):
    out = tmp_path_factory.mktemp("shards") / "synthetic"
    convert_main(["--from", "re10k", "--root", str(synthetic_root), "--to", str(out), "--chunk-bytes", "200KB"])
    return out


def folder_samples(root, role: str) -> dict:
    dm = VideoDataModule(kind="re10k", root=str(root), image_size=SIZE, load_depth=False, num_workers=0)
    dm.setup("fit")
    dataset = dm.datasets[role]
    return {key(s): s for s in (dataset[i] for i in range(len(dataset)))}


@pytest.mark.parametrize("role", ["train", "val"])
def test_shards_hold_the_same_clips_as_the_folders(shards, synthetic_root, role):
    expected = folder_samples(synthetic_root, role)
    got = {key(s): s for s in ShardClips(shards / role, SIZE)}
    assert expected and set(got) == set(expected)
    for name, sample in expected.items():
        for field in ("images", "K", "c2w", "timestamps"):
            assert torch.equal(got[name][field], sample[field]), (name, field)
        assert got[name]["source_index"] == sample["source_index"]
    meta = json.loads((shards / "meta.json").read_text())
    assert meta["complete"] and meta["counts"][role] == len(expected)
    assert meta["clips"]["interval"] == 5 and meta["chunks"]["train"] > 1  # several chunks to split between workers


def test_mirror_and_colour_jitter_apply_to_the_train_shards_only(shards):
    dm = ShardDataModule(str(shards), image_size=SIZE, mirror=True, colour_jitter=True, num_workers=0)
    train, val = dm.train_dataloader().dataset, dm.val_dataloader().dataset
    assert train.mirror and train.colour_jitter and not (val.mirror or val.colour_jitter)
    plain = {key(s): s for s in ShardClips(shards / "train", SIZE)}
    torch.manual_seed(0)
    flipped = jittered = 0
    for sample in (train[i] for i in range(len(train))):
        original = plain[key(sample)]
        same = torch.equal(sample["images"], original["images"])
        assert same or torch.equal(sample["images"], original["images"].flip(-1))
        flipped += not same
        jittered += not torch.equal(sample["network_images"], sample["images"])
    assert 0 < flipped < len(train) and 0 < jittered < len(train)


def batch_keys(batch) -> list:
    return [(s, tuple(ids)) for s, ids in zip(batch["sequence"], batch["frame_ids"])]


@pytest.mark.parametrize("workers", [0, 2])
def test_streaming_loader_resumes_mid_epoch(shards, workers):
    dm = ShardDataModule(str(shards), image_size=SIZE, batch_size=2, num_workers=workers, seed=5)
    full = [batch_keys(b) for b in dm.train_dataloader()]
    flat = [k for b in full for k in b]
    assert len(flat) == len(set(flat)) == len(ShardClips(shards / "train", SIZE))  # one pass, each clip once

    interrupted = dm.train_dataloader()
    seen = []
    for i, batch in enumerate(interrupted):
        seen.append(batch_keys(batch))
        if i == 2:
            state = interrupted.state_dict()
            break
    resumed = ShardDataModule(str(shards), image_size=SIZE, batch_size=2, num_workers=workers, seed=5).train_dataloader()
    resumed.load_state_dict(state)
    rest = [batch_keys(b) for b in resumed]
    assert seen + rest == full


def test_shuffle_depends_on_the_seed(shards):
    order = [
        [k for b in ShardDataModule(str(shards), image_size=SIZE, batch_size=2, num_workers=0, seed=s).train_dataloader()
         for k in batch_keys(b)]
        for s in (1, 2)
    ]
    assert sorted(order[0]) == sorted(order[1]) and order[0] != order[1]


def test_not_a_shard_folder_is_a_clear_error(tmp_path, synthetic_root):
    with pytest.raises(FileNotFoundError, match="no meta.json"):
        ShardDataModule(str(tmp_path))
    (tmp_path / "junk.txt").write_text("x")
    with pytest.raises(SystemExit, match="FileExistsError: .*not a shard folder"):
        convert_main(["--from", "re10k", "--root", str(synthetic_root), "--to", str(tmp_path)])
    (tmp_path / "meta.json").write_text(json.dumps({"format": "mononerf-clips-1", "complete": False}))
    with pytest.raises(ValueError, match="did not finish"):
        ShardDataModule(str(tmp_path))
    (tmp_path / "meta.json").write_text('{"format": "mononerf-clips-1", "comp')  # cut off while written
    with pytest.raises(ValueError, match="meta.json: not readable JSON"):
        ShardDataModule(str(tmp_path))
    with pytest.raises(ValueError, match="meta.json: names no shard format: a dataset's folder, not shards?"):
        ShardDataModule(str(synthetic_root))  # the synthetic generator's meta.json


def test_train_py_trains_from_shards(shards, tmp_path):
    from test_train import run_train

    run_train("debug=smoke", "trainer=cpu", "data=shards", f"data.root={shards}", f"paths.log_dir={tmp_path}",
              "run_name=shards", "eval_tasks=[]")
    checkpoint = torch.load(tmp_path / "train" / "shards" / "checkpoints" / "last.ckpt", weights_only=False)
    assert checkpoint["global_step"] == 2


def test_the_converter_stops_with_one_line_naming_the_problem(tmp_path, synthetic_root, capsys):
    out = ["--to", str(tmp_path / "out")]
    cases = [
        (["--root", str(tmp_path / "nowhere")], r"FileNotFoundError: RealEstate10K split folder not found: .*nowhere"),
        (["--root", str(synthetic_root), "--ratio", "2"], r"DataConfigError: ratio must be in \(0, 1\], got 2.0"),
        (["--root", str(synthetic_root), "--split-file", f"train={tmp_path / 'none.txt'}"], r"--split-file train=.*none.txt: no such file"),
    ]
    for args, message in cases:
        with pytest.raises(SystemExit, match=message):
            convert_main(["--from", "re10k", *args, *out])
    (tmp_path / "file").write_text("x")
    with pytest.raises(SystemExit, match="--to .*file: exists and is not a folder"):
        convert_main(["--from", "re10k", "--root", str(synthetic_root), "--to", str(tmp_path / "file")])
    for flag, value, least in (("--clip-length", "1", 2), ("--interval", "0", 1)):
        with pytest.raises(SystemExit):  # argparse: usage and the error, exit status 2
            convert_main(["--from", "re10k", "--root", str(synthetic_root), *out, flag, value])
        assert f"argument {flag}: must be a whole number of at least {least}, got '{value}'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        convert_main(["--from", "re10k", "--root", str(synthetic_root), *out, "--chunk-bytes", "lots"])
    assert "argument --chunk-bytes: must be a size such as 64MB, 512KB or 1000000 (bytes), got 'lots'" in capsys.readouterr().err


@pytest.mark.parametrize("text, expected", [("64MB", 64 * 10**6), ("512k", 512_000), ("1.5GB", 1_500_000_000),
                                            ("1000000", 10**6), ("64 mb", 64 * 10**6), ("lots", None), ("0", None),
                                            ("-5MB", None), ("MB", None), ("inf", None), ("2mbb", None)])
def test_chunk_sizes_are_read_as_litdata_reads_them(text, expected):
    if expected is None:
        with pytest.raises(argparse.ArgumentTypeError, match="must be a size such as 64MB"):
            byte_size(text)
    else:
        assert byte_size(text) == expected


def test_jpeg_frames_decode_from_shards(shared_data, tmp_path):
    """ScanNet and RealEstate10K frames are JPEGs, whose bytes LitData hands over as a memoryview."""
    split = tmp_path / "scene.txt"
    split.write_text("7scenes_redkitchen_scannet\n")
    splits = {"train": str(split), "val": str(split)}
    convert_main(["--from", "scannet", "--root", str(shared_data), "--to", str(tmp_path / "shards"),
                  *(f"--split-file={role}={path}" for role, path in splits.items())])
    folder = VideoDataModule(kind="scannet", root=str(shared_data), split_files=splits, image_size=SIZE, load_depth=False, num_workers=0)
    folder.setup("fit")
    expected = [folder.datasets["train"][i] for i in (0, 40)]
    got = {key(s): s for s in ShardClips(tmp_path / "shards" / "train", SIZE)}
    for sample in expected:
        assert torch.equal(got[key(sample)]["images"], sample["images"])


def test_a_cut_off_or_missing_chunk_is_named(shards, tmp_path):
    import shutil

    copy = tmp_path / "shards"
    shutil.copytree(shards, copy)
    chunk = sorted((copy / "train").glob("*.bin"))[0]
    size = chunk.stat().st_size
    chunk.write_bytes(chunk.read_bytes()[: size // 2])
    with pytest.raises(ValueError, match=f"^{chunk}: {size // 2} bytes, index.json lists {size} bytes"):
        ShardDataModule(str(copy)).train_dataloader()
    chunk.unlink()
    with pytest.raises(ValueError, match=f"^{chunk}: missing, index.json lists {size} bytes"):
        ShardDataModule(str(copy)).train_dataloader()
