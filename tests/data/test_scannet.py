"""ScanNet SensReader layout, read from a real 7-Scenes capture exported in that layout."""

import shutil

import cv2
import numpy as np
import pytest
import torch

from datamodules.clips import Clip
from datamodules.dataset import ClipDataset
from datamodules.errors import DatasetFormatError, DataWarning, FrameReadError
from datamodules.scannet import find_scenes, load_scene, read_matrix
from datamodules.sequence import SplitReport

SCENE = "7scenes_redkitchen_scannet"


def test_find_scenes_ignores_other_folders(shared_data):
    assert find_scenes(shared_data) == [SCENE]


def test_scene_frames_poses_intrinsics_depth(shared_data):
    scene = shared_data / SCENE
    sequence = load_scene(scene, SplitReport("test"))
    assert len(sequence) == 100
    assert sequence.frame_ids[:4] == ["0", "2", "4", "6"] and sequence.frame_ids[-1] == "198"  # numeric order
    np.testing.assert_allclose(sequence.timestamps[:3], [0.0, 2 / 30, 4 / 30])
    np.testing.assert_array_equal(sequence.c2w[5], np.loadtxt(scene / "pose" / "10.txt"))
    # colour 640x480, fx = fy = 585, cx = 320, cy = 240 (intrinsic_color.txt)
    np.testing.assert_allclose(sequence.intrinsics[0], [585 / 640, 585 / 480, 0.5, 0.5])

    dataset = ClipDataset([sequence], [Clip(0, (5,), 0)], (256, 256), depth_size="native")
    sample = dataset[0]
    # squash 640x480 -> 256x256: sx = 0.4, sy = 256/480
    np.testing.assert_allclose(sample["K"][0], [[234.0, 0, 128.0], [0, 312.0, 128.0], [0, 0, 1]], rtol=1e-6)
    raw = cv2.imread(str(scene / "depth" / "10.png"), cv2.IMREAD_UNCHANGED)
    assert sample["depth"].shape == (1, 1, 480, 640)
    np.testing.assert_allclose(sample["depth"][0, 0].numpy(), raw / 1000.0, rtol=1e-6)
    assert sample["frame_ids"] == ["10"] and sample["sequence"] == SCENE
    torch.testing.assert_close(
        sample["c2w"][0], torch.from_numpy(np.loadtxt(scene / "pose" / "10.txt")).float()
    )

    working = ClipDataset([sequence], [Clip(0, (5,), 0)], (120, 160))[0]["depth"][0, 0].numpy()
    np.testing.assert_allclose(working, raw[2::4, 2::4] / 1000.0, rtol=1e-6)  # nearest = pixel-centre samples


@pytest.fixture
def scene_copy(shared_data, tmp_path):
    """The real scene with linked images and a private copy of pose/ and intrinsic/."""
    source, scene = shared_data / SCENE, tmp_path / "scene0000_00"
    scene.mkdir()
    for folder in ("color", "depth"):
        (scene / folder).symlink_to(source / folder)
    for folder in ("pose", "intrinsic"):
        shutil.copytree(source / folder, scene / folder)
    return scene


def test_non_finite_pose_dropped_with_warning(scene_copy):
    text = (scene_copy / "pose" / "4.txt").read_text().splitlines()
    text[0] = "nan nan nan nan"
    (scene_copy / "pose" / "4.txt").write_text("\n".join(text))
    (scene_copy / "pose" / "8.txt").write_text("-inf -inf -inf -inf\n" * 4)
    report = SplitReport("test")
    with pytest.warns(DataWarning, match="dropping 2 frames with a non-finite pose") as caught:
        sequence = load_scene(scene_copy, report)
    assert len(caught) == 1
    assert len(sequence) == 98 and "4" not in sequence.frame_ids and "8" not in sequence.frame_ids
    assert report.skipped_frames == {"with a non-finite pose": 2}


def test_malformed_pose_file_dropped_naming_file(scene_copy):
    (scene_copy / "pose" / "6.txt").write_text("1 0 0\n0 1 0\n")
    report = SplitReport("test")
    with pytest.warns(DataWarning, match=r"dropping 1 frames with a malformed pose file \(pose/6.txt\)"):
        sequence = load_scene(scene_copy, report)
    assert len(sequence) == 99 and "6" not in sequence.frame_ids
    assert report.skipped_frames == {"with a malformed pose file": 1}
    with pytest.raises(DatasetFormatError, match="6.txt"):
        read_matrix(scene_copy / "pose" / "6.txt")


def test_poses_without_a_colour_frame_are_reported(scene_copy):
    for index in (200, 201):  # exported frames whose colour file is missing on disk
        shutil.copy(scene_copy / "pose" / "0.txt", scene_copy / "pose" / f"{index}.txt")
    report = SplitReport("test")
    with pytest.warns(DataWarning, match=r"dropping 2 frames without a colour frame \(pose/200.txt, pose/201.txt\)"):
        sequence = load_scene(scene_copy, report)
    assert len(sequence) == 100 and report.skipped_frames == {"without a colour frame": 2}


@pytest.mark.parametrize(
    "intrinsics, problem",
    [
        ("585 0 nan 0\n0 585 240 0\n0 0 1 0\n0 0 0 1\n", "non-finite values in the intrinsics"),
        ("-585 0 320 0\n0 585 240 0\n0 0 1 0\n0 0 0 1\n", "focal lengths must be positive"),
        ("1161.75 0 658.0 0\n0 1169.1 486.5 0\n0 0 1 0\n0 0 0 1\n",  # ScanNet's 1296x968 K with the 640x480 frames
         r"fx=1161.75 fy=1169.1 cx=658 cy=486.5 px for the 640x480 colour frames: principal point outside them"),
        ("0.91 0 0.5 0\n0 1.22 0.5 0\n0 0 1 0\n0 0 0 1\n", r".* or a field of view outside 1..170 deg"),  # normalised
        (None, "no such file"),
    ],
)
def test_unusable_intrinsics_skip_the_scene_naming_the_file(scene_copy, intrinsics, problem):
    path = scene_copy / "intrinsic" / "intrinsic_color.txt"
    if intrinsics is None:
        path.unlink()
    else:
        path.write_text(intrinsics)
    report = SplitReport("test")
    with pytest.warns(DataWarning, match=rf"skipping scene scene0000_00: .*intrinsic_color.txt: {problem}"):
        assert load_scene(scene_copy, report) is None
    assert report.skipped_sequences == {"with an unreadable camera or first frames": 1}


def write_scene(scene, frames: int, colour_hw=(97, 130)):
    """A ScanNet-layout scene of ``frames`` grey colour frames, identity poses and K = 117 px."""
    for folder in ("color", "pose", "intrinsic"):
        (scene / folder).mkdir(parents=True)
    for index in range(frames):
        cv2.imwrite(str(scene / "color" / f"{index}.jpg"), np.full((*colour_hw, 3), 128, np.uint8))
        np.savetxt(scene / "pose" / f"{index}.txt", np.eye(4))
    np.savetxt(scene / "intrinsic" / "intrinsic_color.txt", [[117.0, 0, 64.8, 0], [0, 117.0, 48.4, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    return scene


def test_colour_and_depth_resolutions_differ(tmp_path):
    """Like real ScanNet (colour 1296x968, depth 640x480): K follows the colour resolution."""
    scene = write_scene(tmp_path / "scene", 1, colour_hw=(97, 130))
    (scene / "depth").mkdir()
    cv2.imwrite(str(scene / "depth" / "0.png"), np.full((48, 64), 1234, np.uint16))
    np.savetxt(
        scene / "intrinsic" / "intrinsic_depth.txt",
        [[57.8, 0, 31.9, 0], [0, 57.8, 24.0, 0], [0, 0, 1, 0], [0, 0, 0, 1]],
    )
    sequence = load_scene(scene, SplitReport("train"))
    sample = ClipDataset([sequence], [Clip(0, (0,), 0)], (48, 64))[0]
    sx, sy = 64 / 130, 48 / 97
    np.testing.assert_allclose(
        sample["K"][0], [[117 * sx, 0, 64.8 * sx], [0, 117 * sy, 48.4 * sy], [0, 0, 1]], rtol=1e-6
    )
    assert sample["images"].shape == (1, 3, 48, 64) and sample["depth"].shape == (1, 1, 48, 64)
    np.testing.assert_allclose(sample["depth"].numpy(), 1.234, rtol=1e-6)


def test_an_unreadable_first_frame_keeps_the_scene_and_only_that_frame_fails(tmp_path):
    scene = write_scene(tmp_path / "scene", 12)
    (scene / "color" / "0.jpg").write_bytes(b"not a jpeg")
    sequence = load_scene(scene, SplitReport("train"))
    assert len(sequence) == 12
    np.testing.assert_allclose(sequence.intrinsics[0], [117 / 130, 117 / 97, 64.8 / 130, 48.4 / 97])  # from frame 1
    dataset = ClipDataset([sequence], [Clip(0, (0,), 0), Clip(0, (1,), 0)], (48, 64))
    assert dataset[1]["images"].shape == (1, 3, 48, 64)
    with pytest.raises(FrameReadError, match=r"0\.jpg"):
        dataset[0]


def test_a_scene_whose_first_frames_are_all_unreadable_is_skipped(tmp_path):
    scene = write_scene(tmp_path / "scene", 12)
    for index in range(10):
        (scene / "color" / f"{index}.jpg").write_bytes(b"")
    report = SplitReport("train")
    with pytest.warns(DataWarning, match=r"skipping scene scene: none of its first 10 colour frames can be read \(.*9\.jpg"):
        assert load_scene(scene, report) is None
    assert report.skipped_sequences == {"with an unreadable camera or first frames": 1}
