"""VideoDataModule: splits, samplers per task, batch layout, errors, Hydra configs."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from datamodules.datamodule import VideoDataModule
from datamodules.errors import DataConfigError, DatasetFormatError, DataWarning, FrameReadError

CONF = Path(__file__).resolve().parents[2] / "conf"


def make(root, **overrides) -> VideoDataModule:
    options = dict(
        kind="re10k", root=str(root), image_size=(16, 24), batch_size=2, eval_batch_size=2, num_workers=0
    )
    return VideoDataModule(**(options | overrides))


def test_fit_batches_shapes_dtypes_and_held_out_val(tiny_re10k):
    dm = make(tiny_re10k)
    dm.setup("fit")
    train, val = dm.datasets["train"], dm.datasets["val"]
    train_names = {s.name for s in train.sequences}
    assert len(train_names) == 3 and len(val.sequences) == 1 and not train_names & {val.sequences[0].name}
    assert len(train) == 3 * 2  # 12 frames, clips (0, 5, 10) and (1, 6, 11)
    batch = next(iter(dm.train_dataloader()))
    assert batch["images"].shape == (2, 3, 3, 16, 24) and batch["images"].dtype == torch.float32
    assert 0.0 <= batch["images"].min() and batch["images"].max() <= 1.0
    assert batch["K"].shape == (2, 3, 3, 3) and batch["K"].dtype == torch.float32
    assert batch["c2w"].shape == (2, 3, 4, 4) and batch["c2w"].dtype == torch.float32
    assert batch["depth"].shape == (2, 3, 1, 16, 24) and torch.allclose(batch["depth"], torch.tensor(2.5))
    assert batch["timestamps"].dtype == torch.float64 and batch["timestamps"].shape == (2, 3)
    np.testing.assert_allclose(np.diff(batch["timestamps"].numpy(), axis=1), 5 / 30, atol=1e-6)
    assert batch["source_index"].tolist() == [1, 1] and len(batch["sequence"]) == 2
    assert len(batch["frame_ids"]) == 2 and len(batch["frame_ids"][0]) == 3
    # K at 16x24 from normalised (0.9, 1.2, 0.5, 0.5); the camera moves +0.1 m along x a frame
    torch.testing.assert_close(batch["K"][0, 0], torch.tensor([[21.6, 0, 12.0], [0, 19.2, 8.0], [0, 0, 1]]))
    step = batch["c2w"][:, 1, 0, 3] - batch["c2w"][:, 0, 0, 3]
    torch.testing.assert_close(step, torch.full((2,), 0.5))
    assert "held out as val" in dm.summary() and "train (train; train samples): 3 sequences" in dm.summary()


def test_depth_units_scale_the_re10k_gt_depth(tiny_re10k):
    dm = make(tiny_re10k, depth_units=5000.0)  # TUM-style PNGs: 5000 per metre
    dm.setup("fit")
    assert torch.allclose(next(iter(dm.train_dataloader()))["depth"], torch.tensor(2.5 * 1000 / 5000))


def clip_keys(batches) -> list[tuple[str, str]]:
    """(sequence, first frame id) of every sample of the batches, in loader order."""
    return [(seq, ids[0]) for b in batches for seq, ids in zip(b["sequence"], b["frame_ids"], strict=True)]


def test_training_order_is_shuffled_and_seeded(tiny_re10k):
    dm = make(tiny_re10k, batch_size=6)
    shuffled = clip_keys([next(iter(dm.train_dataloader()))])
    assert shuffled == clip_keys([next(iter(make(tiny_re10k, batch_size=6).train_dataloader()))])
    assert shuffled != sorted(shuffled)
    val = dm.val_dataloader()
    in_order = [(sample["sequence"], sample["frame_ids"][0]) for sample in val.dataset]
    assert clip_keys(val) == clip_keys(val) == in_order


def test_mirror_flips_about_half_the_training_clips_and_no_val_clip(tiny_re10k):
    """The tiny set's camera moves +0.5 along x between clip frames: -0.5 in a mirrored clip."""
    dm = make(tiny_re10k, mirror=True)
    dm.setup("fit")
    plain = make(tiny_re10k)
    plain.setup("fit")
    train, reference = dm.datasets["train"], plain.datasets["train"]

    def draws(seed: int) -> list[bool]:
        torch.manual_seed(seed)
        mirrored = []
        for i in range(100):
            sample, original = train[i % len(train)], reference[i % len(train)]
            step = float(sample["c2w"][1, 0, 3] - sample["c2w"][0, 0, 3])
            assert step in (0.5, -0.5)
            flipped = step < 0
            expected = original["images"].flip(-1) if flipped else original["images"]
            assert torch.equal(sample["images"], expected) and torch.equal(sample["depth"], original["depth"])
            cx = sample["K"][:, 0, 2]
            W = sample["images"].shape[-1]
            torch.testing.assert_close(cx, W - 1 - original["K"][:, 0, 2] if flipped else original["K"][:, 0, 2])
            mirrored.append(flipped)
        return mirrored

    first = draws(0)
    assert 35 <= sum(first) <= 65 and draws(0) == first  # about half, the same for the same seed
    val = dm.datasets["val"]
    assert not val.mirror and all(float(v["c2w"][1, 0, 3] - v["c2w"][0, 0, 3]) == 0.5 for v in val)


def test_colour_jitter_gives_about_half_the_training_clips_other_network_images(tiny_re10k):
    """The jittered frames go to ``network_images``; ``images`` (what the losses compare with) and
    the val clips stay as read."""
    dm, plain = make(tiny_re10k, colour_jitter=True), make(tiny_re10k)
    dm.setup("fit")
    plain.setup("fit")
    train, reference = dm.datasets["train"], plain.datasets["train"]
    torch.manual_seed(0)
    changed = 0
    for i in range(100):
        sample, original = train[i % len(train)], reference[i % len(train)]
        assert torch.equal(sample["images"], original["images"])
        changed += not torch.equal(sample["network_images"], sample["images"])
    assert 35 <= changed <= 65
    assert "network_images" in next(iter(dm.train_dataloader()))
    assert all("network_images" not in v for v in dm.datasets["val"])


def test_ratio_keeps_seeded_training_sequences(tiny_re10k):
    dm = make(tiny_re10k, ratio=0.34)
    dm.setup("fit")
    kept = [s.name for s in dm.datasets["train"].sequences]
    assert len(kept) == 1 and kept[0] != dm.datasets["val"].sequences[0].name
    again = make(tiny_re10k, ratio=0.34)
    again.setup("fit")
    assert [s.name for s in again.datasets["train"].sequences] == kept
    assert "ratio 0.34: 1 of 3 sequences kept" in dm.summary()


@pytest.mark.parametrize(
    "task, count, frames",
    [("depth", 31, 1), ("pose", 1, 30), ("nvs", 26, 2), ("train", 21, 3)],
)
def test_test_loader_sampler_per_task(tiny_re10k, task, count, frames):
    dm = make(tiny_re10k, task=task)
    loader = dm.test_dataloader()
    assert len(dm.datasets["test"]) == count
    batch = next(iter(loader))
    assert batch["images"].shape[1] == frames
    assert (
        batch["source_index"].tolist() == [frames // 2 if task == "train" else 0] * batch["images"].shape[0]
    )
    if task == "nvs":
        ids = [int(i) for i in batch["frame_ids"][0]]
        assert ids[1] - ids[0] == round(5e6 / 30)


def test_nvs_pair_list_skips_unknown_pairs_with_one_warning(shared_data, tmp_path):
    pairs = tmp_path / "pairs.jsonl"
    entries = [("hololens000", 300000, 800000), ("hololens000", 300000, 99), ("unknown", 1, 2)]
    pairs.write_text(
        "".join(
            json.dumps(
                {"sequence_id": s, "src_img_obj": {"frame_ts": a}, "tgt_img_obj_5_frames": {"frame_ts": b}}
            )
            + "\n"
            for s, a, b in entries
        )
    )
    dm = make(shared_data / "hololens_re10k", task="nvs", nvs_pair_list=str(pairs))
    with pytest.warns(DataWarning, match="2 of 3 pairs") as caught:
        dm.setup("test")
    assert len(caught) == 1
    assert dm.datasets["test"][0]["frame_ids"] == ["300000", "800000"]


def test_a_synsin_pair_list_leaves_out_the_pairs_whose_source_is_the_target(shared_data, tmp_path):
    pairs = tmp_path / "realestate.txt"  # SynSin's columns after the two timestamps are not read
    pairs.write_text("hololens000 300000 300000 1 2 3\nhololens000 300000 900000 1 2 3\n")
    dm = make(shared_data / "hololens_re10k", task="nvs", nvs_pair_list=str(pairs))
    dm.setup("test")
    assert [dm.datasets["test"][i]["frame_ids"] for i in range(len(dm.datasets["test"]))] == [["300000", "900000"]]
    assert "1 listed pairs with the target as source left out" in dm.summary()


def test_a_frame_level_scannet_split_scores_the_listed_frames(shared_data, tmp_path):
    """P2Net's test list names frames (``scene/color/<i>.jpg``): those are scored, and their scene
    stays out of the seeded training split."""
    scene = "7scenes_redkitchen_scannet"
    (tmp_path / "test.txt").write_text(f"{scene}/color/20.jpg\n{scene}/color/4.jpg\n{scene}/color/3.jpg\n")
    dm = make(shared_data, kind="scannet", split_files={"test": str(tmp_path / "test.txt")}, task="depth", image_size=(48, 64))
    with pytest.warns(DataWarning, match=r"1 of the 3 frames listed in .*test.txt are not frames of their scene .*"
                                         r"\(7scenes_redkitchen_scannet/3\)"):  # the export keeps every second frame
        dm.setup("test")
    assert [dm.datasets["test"][i]["frame_ids"] for i in range(2)] == [["4"], ["20"]] and len(dm.datasets["test"]) == 2
    with pytest.raises(DataConfigError, match="no train samples"):  # the only scene is the test list's
        dm.setup("fit")


@pytest.mark.parametrize(
    "text, problem",
    [("scene0011_00/depth/1860.png\n", ":1: expected a scene name or <scene>/color/<index>.jpg, got 'scene0011_00/depth/1860.png'"),
     ("scene0011_00\nscene0011_00/color/1860.jpg\n", ":2: scene names and frame lines mixed in one split file")],
)
def test_a_malformed_scannet_split_line_is_named(shared_data, tmp_path, text, problem):
    split = tmp_path / "test.txt"
    split.write_text(text)
    dm = make(shared_data, kind="scannet", split_files={"test": str(split)}, task="depth", image_size=(48, 64))
    with pytest.raises(DatasetFormatError) as error:
        dm.setup("test")
    assert str(error.value) == f"{split}{problem}"


def test_hololens_depth_task_with_crop(shared_data):
    dm = make(
        shared_data / "hololens_re10k", task="depth", image_size=(64, 64), resize="crop", depth_stride=10
    )
    batch = next(iter(dm.test_dataloader()))
    assert len(dm.datasets["test"]) == 3 and batch["depth"].shape == (2, 1, 1, 64, 64)
    s = 64 / 360
    K = torch.tensor(
        [
            [0.917718069 * 540 * s, 0, (0.499079439 * 540 - 90) * s],
            [0, 1.376338785 * 360 * s, 0.469983645 * 360 * s],
            [0, 0, 1],
        ]
    )
    torch.testing.assert_close(batch["K"][0, 0], K)
    assert (batch["depth"] > 0).float().mean() > 0.5


def test_missing_frame_reported_in_summary(hololens_missing_frame):
    dm = make(hololens_missing_frame, task="pose", pose_clip_length=10)
    with pytest.warns(DataWarning):
        dm.setup("test")
    assert len(dm.datasets["test"]) == 2
    assert "29 frames, 2 samples; skipped frames: 1 listed but missing on disk" in dm.summary()


def test_scannet_split_file_pose_clips_native_depth(shared_data, tmp_path):
    (tmp_path / "test.txt").write_text("7scenes_redkitchen_scannet\n")
    dm = make(
        shared_data,
        kind="scannet",
        split_files={"test": str(tmp_path / "test.txt")},
        task="pose",
        depth_size="native",
        eval_batch_size=1,
        image_size=(48, 64),
    )
    dm.setup("test")
    assert len(dm.datasets["test"]) == 3  # 100 frames -> 3 windows of 30
    sample = dm.datasets["test"][1]
    assert sample["frame_ids"][0] == "60" and sample["images"].shape == (30, 3, 48, 64)
    assert sample["depth"].shape == (30, 1, 480, 640)


def test_an_empty_scannet_split_says_how_to_name_its_scenes(shared_data, tmp_path):
    dm = make(shared_data, kind="scannet", task="depth", image_size=(48, 64))  # one scene: the seeded split puts it in train
    with pytest.raises(DataConfigError, match=r"no depth samples for the test loader: the seeded split left no scene "
                                              r"for it; list the scenes in a file and pass data.split_files.test=<file>"):
        dm.setup("test")
    (tmp_path / "empty.txt").write_text("\n")
    dm = make(shared_data, kind="scannet", task="depth", image_size=(48, 64), split_files={"test": str(tmp_path / "empty.txt")})
    with pytest.raises(DataConfigError, match=r"no depth samples for the test loader: its split file .*empty.txt lists no scene"):
        dm.setup("test")


def test_nyu_png_folder_is_test_only(shared_data):
    dm = make(
        shared_data / "nyu_samples" / "metric3d_nyu_demo", kind="nyu", task="depth", depth_size="native"
    )
    batch = next(iter(dm.test_dataloader()))
    assert batch["depth"].shape == (2, 1, 1, 480, 640)
    torch.testing.assert_close(batch["c2w"], torch.eye(4).expand(2, 1, 4, 4))
    with pytest.raises(DataConfigError, match="evaluation-only"):
        dm.setup("fit")


def test_nyu_png_folder_refuses_a_splits_file(shared_data, tmp_path):
    """A splits.mat selects frames of the labeled .mat; a PNG folder is evaluated whole, so an
    existing splits file is refused instead of ignored. A missing one (conf/data/nyu.yaml's default
    path when only data.root is given) is not in the way."""
    root = shared_data / "nyu_samples" / "metric3d_nyu_demo"
    splits = tmp_path / "splits.mat"
    splits.write_bytes(b"")
    dm = make(root, kind="nyu", task="depth", depth_size="native", split_files={"test": str(splits)})
    with pytest.raises(DataConfigError, match=f"split_files.test={splits}: .* is a folder of PNG pairs"):
        dm.setup("test")
    dm = make(root, kind="nyu", task="depth", depth_size="native", split_files={"test": str(tmp_path / "none.mat")})
    dm.setup("test")
    assert len(dm.datasets["test"]) == 3


def test_corrupt_frame_error_names_file_from_worker(tiny_re10k):
    frames = sorted((tiny_re10k / "frames" / "test" / "test_0").iterdir())
    frames[3].write_bytes(b"not an image")
    dm = make(tiny_re10k, task="depth", num_workers=1, eval_batch_size=4)
    with pytest.raises(FrameReadError, match=frames[3].name):
        for _ in dm.test_dataloader():
            pass


def test_no_samples_is_an_error(tiny_re10k):
    with pytest.raises(ValueError, match="no train samples"):
        make(tiny_re10k, interval=6).setup("fit")


@pytest.mark.parametrize("name", ["re10k", "scannet", "nyu", "synthetic"])
def test_hydra_configs_instantiate(name, tmp_path):
    overrides = [f"+data={name}", f"+paths.root_dir={tmp_path}", f"+paths.data_dir={tmp_path}/data"]
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(overrides=overrides).data
    dm = instantiate(cfg)
    assert isinstance(dm, VideoDataModule) and dm.kind == cfg.kind
    expected = {"re10k": (256, 256), "scannet": (256, 256), "nyu": (256, 256), "synthetic": (128, 128)}[name]
    assert dm.image_size == expected
    if name == "synthetic":
        assert dm.root == tmp_path / "data" / "synthetic"


def test_synthetic_generator_output_reads_in_both_layouts(tmp_path):
    from datamodules.synthetic import generate

    generate(tmp_path, layout="both", num_train=1, num_val=1, num_test=1, frames=12, size=32, workers=1)
    re10k = make(tmp_path, task="depth", image_size=(32, 32))
    scannet = make(
        tmp_path / "scannet",
        kind="scannet",
        task="depth",
        image_size=(32, 32),
        split_files={"test": str(tmp_path / "scannet" / "test.txt")},
    )
    a, b = re10k.test_dataloader().dataset, scannet.test_dataloader().dataset
    first, second = a[4], b[4]
    torch.testing.assert_close(first["K"], second["K"])
    torch.testing.assert_close(first["c2w"], second["c2w"], atol=1e-6, rtol=0)
    torch.testing.assert_close(first["depth"], second["depth"])
    re10k.setup("fit")
    assert {s.name for s in re10k.datasets["val"].sequences} == {"val_000"}


def test_depth_frames_without_a_gt_file_are_reported(shared_data, tmp_path):
    source, scene = shared_data / "7scenes_redkitchen_scannet", tmp_path / "7scenes_redkitchen_scannet"
    scene.mkdir()
    for folder in ("color", "pose", "intrinsic"):
        (scene / folder).symlink_to(source / folder)
    (scene / "depth").mkdir()
    for path in (source / "depth").iterdir():
        if path.name not in ("10.png", "12.png"):
            (scene / "depth" / path.name).symlink_to(path)
    (tmp_path / "test.txt").write_text(scene.name + "\n")
    dm = make(tmp_path, kind="scannet", split_files={"test": str(tmp_path / "test.txt")}, task="depth", image_size=(48, 64))
    with pytest.warns(DataWarning, match=r"depth task: 2 frames of the .* have no GT depth file and are not scored "
                                         r"\(7scenes_redkitchen_scannet/10, 7scenes_redkitchen_scannet/12\)"):
        dm.setup("test")
    assert len(dm.datasets["test"]) == 98
    assert "skipped frames: 2 without a GT depth file" in dm.summary()
