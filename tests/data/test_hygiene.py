"""Dirty data: each defect gets its documented policy (skip with a warning naming the file, or a
clear error), whether it is met while indexing or while a loader reads a sample."""

import shutil
import warnings

import cv2
import numpy as np
import torch
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from datamodules.datamodule import VideoDataModule
from datamodules.errors import DatasetFormatError, DataWarning, FrameReadError
from datamodules.image_io import decode_rgb, read_depth, read_rgb
from datamodules.re10k import Re10kLayout, load_sequence, parse_camera_file
from datamodules.sequence import SplitReport, keep_valid_cameras

HEIGHT, WIDTH = 24, 36  # frames of the re10k_factory fixture


def make(root, **overrides) -> VideoDataModule:
    options = dict(kind="re10k", root=str(root), image_size=(16, 24), batch_size=2, eval_batch_size=2, num_workers=0)
    return VideoDataModule(**(options | overrides))


def frame_paths(root, split: str, name: str) -> list:
    return sorted((root / "frames" / split / name).iterdir())


def camera_lines(root, split: str, name: str) -> list[str]:
    return (root / split / f"{name}.txt").read_text().splitlines()


def write_lines(root, split: str, name: str, lines: list[str]) -> None:
    (root / split / f"{name}.txt").write_text("\n".join(lines) + "\n")


# ------------------------------------------------------------------------------------ frames
def test_truncated_jpeg_is_an_error_naming_the_file(tmp_path, capfd):
    path = tmp_path / "frame.jpg"
    image = np.random.default_rng(0).integers(0, 256, (64, 64, 3), np.uint8)
    cv2.imwrite(str(path), image)
    assert read_rgb(path).shape == (64, 64, 3)
    assert np.array_equal(decode_rgb(memoryview(path.read_bytes()), "shard/frame.jpg"), read_rgb(path))
    data = path.read_bytes()[: path.stat().st_size // 2]
    path.write_bytes(data)  # OpenCV would decode it with grey
    capfd.readouterr()
    with pytest.raises(FrameReadError, match=r"frame.jpg: truncated JPEG"):
        read_rgb(path)
    for held in (data, memoryview(data)):  # bytes, or the memoryview a LitData shard gives
        with pytest.raises(FrameReadError, match=r"shard/frame.jpg: truncated JPEG"):
            decode_rgb(held, "shard/frame.jpg")
    assert capfd.readouterr().err == ""  # refused before decoding: no libjpeg warning besides the error


def test_a_root_without_the_split_folder_names_it_and_the_layout(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"split folder not found: .*/train \(the layout: <root>/<split>/"):
        Re10kLayout.from_root(tmp_path).sequence_names("train")


def test_corrupt_image_and_8_bit_depth_are_errors_naming_the_file(tmp_path):
    garbage = tmp_path / "frame.png"
    garbage.write_bytes(b"not an image at all")
    with pytest.raises(FrameReadError, match="frame.png"):
        read_rgb(garbage)
    depth = tmp_path / "depth.png"
    cv2.imwrite(str(depth), np.full((8, 8), 200, np.uint8))
    with pytest.raises(FrameReadError, match=r"depth.png: expected a single-channel 16-bit depth image"):
        read_depth(depth, 1000.0)


def test_unreadable_frame_skips_its_clip_in_training_and_stops_evaluation(re10k_factory):
    root = re10k_factory({"train": [12, 12, 12], "test": [31]})
    bad = frame_paths(root, "train", "train_0")[5]
    bad.write_bytes(b"\x89PNG broken")
    dm = make(root)
    dm.setup("fit")
    train = dm.datasets["train"]
    with pytest.warns(DataWarning, match=rf"{bad.name}.*skipping a clip of train_0"):
        samples = [train[i] for i in range(len(train))]
    assert all(sample["images"].shape == (3, 3, 16, 24) for sample in samples)

    bad_test = frame_paths(root, "test", "test_0")[3]
    bad_test.write_bytes(b"")
    dm.setup("test")
    with pytest.raises(FrameReadError, match=bad_test.name):
        for _ in dm.test_dataloader():
            pass


def test_depth_of_the_wrong_aspect_is_an_error_naming_the_file(re10k_factory):
    root = re10k_factory({"train": [12], "test": [31]})
    depth = sorted((root / "depth" / "test" / "test_0").iterdir())[0]
    cv2.imwrite(str(depth), np.full((HEIGHT, 2 * WIDTH), 2500, np.uint16))
    dm = make(root, task="depth", eval_batch_size=1)
    dm.setup("test")
    with pytest.raises(FrameReadError, match=rf"{depth.name}: depth map {HEIGHT}x{2 * WIDTH} does not match"):
        for _ in dm.test_dataloader():
            pass


def test_every_clip_unreadable_is_an_error(re10k_factory):
    root = re10k_factory({"train": [12], "test": [31]})
    for path in frame_paths(root, "train", "train_0"):
        path.write_bytes(b"")
    dm = make(root, val_fraction=0.0)
    dm.setup("fit")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DataWarning)
        with pytest.raises(FrameReadError, match="none of the 2 clips could be read"):
            dm.datasets["train"][0]


# ------------------------------------------------------------------------------------ cameras
def test_bad_camera_lines_drop_their_frames_naming_file_and_line(re10k_factory):
    root = re10k_factory({"train": [12]})
    lines = camera_lines(root, "train", "train_0")
    fields = lines[3].split()
    fields[1] = "0"  # fx = 0 on file line 4
    lines[3] = " ".join(fields)
    fields = lines[6].split()
    fields[7] = "2.0"  # rotation entry scaled: not orthonormal, file line 7
    lines[6] = " ".join(fields)
    fields = lines[8].split()
    fields[10] = "nan"  # file line 9
    lines[8] = " ".join(fields)
    fields = lines[10].split()
    fields[1:5] = [str(float(v) * 128) for v in fields[1:5]]  # file line 11: pixel intrinsics of a 128-pixel frame
    lines[10] = " ".join(fields)
    write_lines(root, "train", "train_0", lines)
    report = SplitReport("train")
    with pytest.warns(DataWarning) as caught:
        sequence = load_sequence(Re10kLayout.from_root(root), "train", "train_0", report)
    messages = " | ".join(str(w.message) for w in caught)
    assert "train_0.txt: dropping 1 frames with a non-positive focal length (line 4)" in messages
    assert "dropping 1 frames with a non-rigid pose (line 7)" in messages
    assert "dropping 1 frames with a non-finite pose (line 9)" in messages
    assert ("dropping 1 frames with implausible intrinsics (principal point outside the image, or field of view "
            "outside 1..170 deg) (line 11)") in messages
    assert len(sequence) == 8
    assert report.skipped_frames == {
        "with a non-positive focal length": 1,
        "with a non-rigid pose": 1,
        "with a non-finite pose": 1,
        "with implausible intrinsics (principal point outside the image, or field of view outside 1..170 deg)": 1,
    }


def test_malformed_camera_file_skips_the_sequence_and_the_summary_says_so(re10k_factory):
    root = re10k_factory({"train": [12, 12, 12, 12], "test": [31]})
    lines = camera_lines(root, "train", "train_1")
    lines[4] = lines[4].rsplit(" ", 2)[0]  # two numbers short
    write_lines(root, "train", "train_1", lines)
    dm = make(root)
    with pytest.warns(DataWarning, match=r"skipping sequence train/train_1: .*train_1.txt:5: expected 19 numbers, found 17"):
        dm.setup("fit")
    summary = dm.summary()
    assert "1 with a malformed camera file" in summary
    assert len(dm.datasets["train"].sequences) + len(dm.datasets["val"].sequences) == 3


def test_empty_and_too_short_sequences(re10k_factory):
    root = re10k_factory({"train": [12, 5], "test": [31]})
    for path in frame_paths(root, "train", "train_1"):
        path.unlink()  # camera file without a single frame on disk
    dm = make(root, val_fraction=0.0)
    with pytest.warns(DataWarning, match="train_1"):
        dm.setup("fit")
    assert "1 without a usable frame on disk" in dm.summary()

    short = make(root, val_fraction=0.0, interval=10)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DataWarning)
        with pytest.raises(ValueError, match=r"a sample spans 21 listed frames \(data clip_length=3, interval=10\), "
                                             r"the longest of 1 sequences has 12"):
            short.setup("fit")


# ------------------------------------------------------------------------------ property-based
NUMBER = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=32).map(repr),
    st.integers(-(10**20), 10**20).map(str),
    st.sampled_from(["", "x", "1e999", "-0", "0x10", "nan", "--1", "1,5"]),
)
LINE = st.one_of(
    st.lists(NUMBER, min_size=0, max_size=25).map(" ".join),
    st.text(max_size=60),
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(lines=st.lists(LINE, min_size=0, max_size=6), keep_url=st.booleans())
def test_random_camera_files_parse_or_raise_the_documented_error(tmp_path, lines, keep_url):
    path = tmp_path / "random.txt"
    path.write_text("\n".join((["https://youtu.be/x"] if keep_url else []) + lines) + "\n")
    try:
        cameras = parse_camera_file(path)
    except DatasetFormatError as err:
        assert "random.txt" in str(err)
        return
    count = len(cameras.timestamps_us)
    assert cameras.intrinsics.shape == (count, 4) and cameras.w2c.shape == (count, 3, 4)
    c2w = np.tile(np.eye(4), (count, 1, 1))
    c2w[:, :3] = cameras.w2c
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DataWarning)
        keep = keep_valid_cameras("random.txt", [f"line {n}" for n in cameras.lines], cameras.intrinsics, c2w,
                                  SplitReport("x"))
    assert keep.shape == (count,) and keep.dtype == bool


@settings(max_examples=200, deadline=None)
@given(
    matrices=st.lists(
        st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), min_size=16, max_size=16),
        min_size=1, max_size=5,
    )
)
def test_random_pose_matrices_are_kept_only_when_rigid(matrices):
    c2w = np.array(matrices, dtype=np.float64).reshape(-1, 4, 4)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DataWarning)
        keep = keep_valid_cameras("poses", [str(i) for i in range(len(c2w))], None, c2w, SplitReport("x"))
    for pose, kept in zip(c2w, keep):
        if kept:
            rotation = pose[:3, :3]
            assert np.isfinite(pose).all()
            assert np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-3) and np.linalg.det(rotation) > 0
            assert np.allclose(pose[3], [0, 0, 0, 1], atol=1e-3)


def test_rigid_poses_are_kept():
    angle = 0.3
    pose = np.eye(4)
    pose[:3, :3] = [[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]]
    pose[:3, 3] = [1.0, -2.0, 0.5]
    keep = keep_valid_cameras("poses", ["0"], np.array([[0.9, 1.2, 0.5, 0.5]]), pose[None], SplitReport("x"))
    assert keep.tolist() == [True]


def test_hololens_copy_with_a_truncated_frame(shared_data, tmp_path):
    """The real HoloLens sample: one PNG frame cut short is skipped in training, with a warning naming it."""
    source = shared_data / "hololens_re10k"
    root = tmp_path / "hololens"
    shutil.copytree(source, root, symlinks=False)
    frames = sorted((root / "frames" / "test" / "hololens000").iterdir())
    victim = frames[10]
    victim.write_bytes(victim.read_bytes()[:2000])
    dm = VideoDataModule(kind="re10k", root=str(root), image_size=(32, 32), batch_size=2, num_workers=0,
                         train_split="test", val_fraction=0.0)
    dm.setup("fit")
    train = dm.datasets["train"]
    with pytest.warns(DataWarning, match=victim.name):
        for i in range(len(train)):
            train[i]


def test_unreadable_frame_is_replaced_inside_a_loader_worker(re10k_factory):
    root = re10k_factory({"train": [12, 12, 12], "test": [31]})
    bad = frame_paths(root, "train", "train_0")[5]
    bad.write_bytes(b"\x89PNG broken")
    dm = make(root, num_workers=1, val_fraction=0.0)
    dm.setup("fit")
    train = dm.datasets["train"]
    names = [s.name for s in train.sequences]
    assert any(names[c.sequence] == "train_0" and 5 in c.frames for c in train.clips)  # a clip reads it
    batches = list(dm.train_dataloader())  # a FrameReadError in the worker would end the loop
    assert sum(len(b["sequence"]) for b in batches) == len(dm.datasets["train"])
    assert all(torch.isfinite(b["images"]).all() for b in batches)
