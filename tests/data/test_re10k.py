"""RealEstate10K camera files, sequences and pair lists, checked against real sample files."""

import json
import warnings

import cv2
import numpy as np
import pytest

from datamodules.errors import DatasetFormatError, DataWarning
from datamodules.re10k import (
    Re10kLayout,
    load_sequence,
    parse_camera_file,
    read_pair_list,
    w2c_to_c2w,
    write_camera_file,
)
from datamodules.sequence import SplitReport
from datamodules.transforms import crop_box, pixel_intrinsics

CAMERA_FILE = "re10k_cameras/test/0bf152ef84195293.txt"


def test_parse_genuine_camera_file(shared_data):
    cameras = parse_camera_file(shared_data / CAMERA_FILE)
    assert cameras.url == "https://www.youtube.com/watch?v=QShWPZxTDoE"
    assert cameras.timestamps_us.dtype == np.int64 and len(cameras.timestamps_us) == 16
    assert cameras.timestamps_us[0] == 158692025 and cameras.timestamps_us[1] == 158958959
    assert cameras.w2c.dtype == np.float64 and cameras.w2c.shape == (16, 3, 4)
    # line 2: 0.474812461 0.844111024 0.5 0.5 | R rows (0.780003667 0.059620168 -0.622928321),
    # (-0.062449891 0.997897983 0.017311305), (0.622651041 0.025398925 0.782087326),
    # t (0.726968666 0.217967188 -1.002211444)
    np.testing.assert_array_equal(cameras.intrinsics[0], [0.474812461, 0.844111024, 0.5, 0.5])
    np.testing.assert_array_equal(cameras.w2c[0, :, 3], [0.726968666, 0.217967188, -1.002211444])
    np.testing.assert_array_equal(cameras.w2c[0, 2, :3], [0.622651041, 0.025398925, 0.782087326])
    # K at 384x256 by hand: fx = 0.474812461*384, fy = 0.844111024*256, cx = 192, cy = 128
    K = pixel_intrinsics(
        cameras.intrinsics[0], (256, 384), crop_box(256, 384, (256, 384), "squash"), (256, 384)
    )
    np.testing.assert_allclose(
        K, [[182.327985024, 0, 192.0], [0, 216.092422144, 128.0], [0, 0, 1]], rtol=1e-12
    )
    # camera centre c = -R^T t, summed by hand from the numbers above
    c2w = w2c_to_c2w(cameras.w2c)
    np.testing.assert_allclose(c2w[0, :3, 3], [0.0706018008, -0.2353959180, 1.2328929424], atol=1e-9)
    np.testing.assert_allclose(c2w[:, :3, :3], np.swapaxes(cameras.w2c[:, :, :3], 1, 2))
    np.testing.assert_allclose(c2w[:, 3], np.tile([0, 0, 0, 1.0], (16, 1)))


def test_all_genuine_camera_files_parse(shared_data):
    for path in sorted((shared_data / "re10k_cameras" / "test").glob("*.txt")):
        cameras = parse_camera_file(path)
        rotations = cameras.w2c[:, :, :3]
        np.testing.assert_allclose(
            rotations @ np.swapaxes(rotations, 1, 2), np.tile(np.eye(3), (16, 1, 1)), atol=1e-6
        )


def test_write_then_parse_roundtrip(tmp_path):
    rng = np.random.default_rng(3)
    rotations = np.linalg.qr(rng.normal(size=(5, 3, 3)))[0]
    w2c = np.concatenate([rotations, rng.normal(size=(5, 3, 1))], axis=2)
    intrinsics = rng.uniform(0.3, 1.0, size=(5, 4))
    stamps = np.array([0, 33366, 66733, 100100, 133466])
    path = tmp_path / "nested" / "seq.txt"
    write_camera_file(path, "synthetic://seq", stamps, intrinsics, w2c)
    cameras = parse_camera_file(path)
    assert cameras.url == "synthetic://seq"
    np.testing.assert_array_equal(cameras.timestamps_us, stamps)
    np.testing.assert_allclose(cameras.intrinsics, intrinsics, atol=1e-9)
    np.testing.assert_allclose(cameras.w2c, w2c, atol=1e-9)


@pytest.mark.parametrize(
    "lines, line_number",
    [
        (["url", "100 0.5 0.5 0.5 0.5 0 0 1 0 0 0 0 1 0 0 0 0 1"], 2),  # 17 numbers
        (["url", "100" + " 0.5" * 18, "200 0.5 x" + " 0.5" * 16], 3),  # not a number
        (["url", "100" + " 0.5" * 18, "", "100" + " 0.5" * 18], 4),  # timestamp repeats
        (["100" + " 0.5" * 18], 1),  # URL line missing
    ],
)
def test_malformed_lines_name_file_and_line(tmp_path, lines, line_number):
    path = tmp_path / "bad.txt"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(DatasetFormatError, match=f"bad.txt:{line_number}: "):
        parse_camera_file(path)


def test_hololens_sequence_frames_cameras_depth(shared_data):
    root = shared_data / "hololens_re10k"
    report = SplitReport("test")
    with warnings.catch_warnings():
        warnings.simplefilter("error", DataWarning)
        sequence = load_sequence(Re10kLayout.from_root(root), "test", "hololens000", report)
    assert len(sequence) == 30 and sequence.frame_ids[0] == "300000" and sequence.has_depth.all()
    np.testing.assert_allclose(np.diff(sequence.timestamps), 0.1)
    # c2w must equal the source poses.txt rows (line k belongs to file 00003 + k); their rotations
    # are orthonormal only to ~1e-5, the closed-form w2c inverse assumes exact orthonormality
    poses = np.loadtxt(root / "original" / "poses.txt").reshape(-1, 4, 4)[:30]
    np.testing.assert_allclose(sequence.c2w, poses, atol=5e-5)  # poses.txt has 6 decimals
    image = sequence.read_image(0)
    assert image.shape == (360, 540, 3) and image.dtype == np.uint8
    bgr = cv2.imread(str(root / "frames" / "test" / "hololens000" / "300000.png"))
    np.testing.assert_array_equal(image, bgr[..., ::-1])
    depth = sequence.read_depth(0)
    raw = cv2.imread(str(root / "depth" / "test" / "hololens000" / "300000.png"), cv2.IMREAD_UNCHANGED)
    np.testing.assert_allclose(depth, raw / 1000.0, rtol=1e-6)
    # normalised intrinsics against the source K.txt at 540x360
    K = np.loadtxt(root / "original" / "K.txt")
    np.testing.assert_allclose(
        sequence.intrinsics[0], [K[0, 0] / 540, K[1, 1] / 360, K[0, 2] / 540, K[1, 2] / 360], atol=1e-9
    )


def test_missing_frame_skipped_with_one_warning(hololens_missing_frame):
    report = SplitReport("test")
    with pytest.warns(DataWarning) as caught:
        sequence = load_sequence(Re10kLayout.from_root(hololens_missing_frame), "test", "hololens000", report)
    assert len(caught) == 1 and "1 of 30 listed frames" in str(caught[0].message)
    assert len(sequence) == 29 and "1500000" not in sequence.frame_ids
    assert report.skipped_frames == {"listed but missing on disk": 1}


def test_sequence_without_frames_folder_is_skipped(tmp_path, shared_data):
    (tmp_path / "test").mkdir()
    (tmp_path / "test" / "seq.txt").write_text((shared_data / CAMERA_FILE).read_text())
    report = SplitReport("test")
    assert load_sequence(Re10kLayout.from_root(tmp_path), "test", "seq", report) is None
    assert report.skipped_sequences == {"without a frames folder": 1}


def test_custom_frame_and_camera_roots(tmp_path, shared_data):
    """VideoAE layout: RealEstate10K/<split>/<seq>.txt and dataset/<split>/<seq>/<ts>.jpg."""
    (tmp_path / "RealEstate10K" / "test").mkdir(parents=True)
    text = (shared_data / CAMERA_FILE).read_text()
    (tmp_path / "RealEstate10K" / "test" / "seq.txt").write_text(text)
    frames = tmp_path / "dataset" / "test" / "seq"
    frames.mkdir(parents=True)
    for stamp in (158692025, 158958959):
        cv2.imwrite(str(frames / f"{stamp}.jpg"), np.zeros((9, 16, 3), np.uint8))
    layout = Re10kLayout.from_root(
        tmp_path, frames_root=tmp_path / "dataset", cameras_root=tmp_path / "RealEstate10K"
    )
    with pytest.warns(DataWarning, match="14 of 16"):
        sequence = load_sequence(layout, "test", "seq", SplitReport("test"))
    assert sequence.frame_ids == ["158692025", "158958959"] and not sequence.has_depth.any()


def test_pair_lists(tmp_path):
    mine = tmp_path / "pairs.jsonl"
    entries = [
        {"sequence_id": "a", "src_img_obj": {"frame_ts": 100}, "tgt_img_obj_5_frames": {"frame_ts": 600}},
        {"sequence_id": "b", "src_img_obj": {"frame_ts": "7"}, "tgt_img_obj_5_frames": {"frame_ts": 9}},
    ]
    mine.write_text("".join(json.dumps(e) + "\n" for e in entries))
    assert read_pair_list(mine) == [("a", "100", "600"), ("b", "7", "9")]
    synsin = tmp_path / "pairs.txt"
    synsin.write_text("a 100 600 256 256 128 128\nb 7 9 1 2 3\n")
    assert read_pair_list(synsin) == [("a", "100", "600"), ("b", "7", "9")]
    (tmp_path / "bad.jsonl").write_text(
        json.dumps(entries[0]) + "\n" + json.dumps({"sequence_id": "c"}) + "\n"
    )
    with pytest.raises(DatasetFormatError, match="bad.jsonl:2: "):
        read_pair_list(tmp_path / "bad.jsonl")


def test_a_camera_file_that_is_not_text_is_a_format_error_and_hidden_files_are_no_sequences(tmp_path):
    (tmp_path / "test").mkdir()
    path = tmp_path / "test" / "seq.txt"
    path.write_text("url\n" + "100" + " 0.5" * 18 + "\n", encoding="utf-16")
    (tmp_path / "test" / "._seq.txt").write_bytes(b"\x00\x05\x16\x07Mac OS X\x0e\xb0")  # macOS metadata
    with pytest.raises(DatasetFormatError, match=f"^{path}: not a UTF-8 text file$"):
        parse_camera_file(path)
    assert Re10kLayout.from_root(tmp_path).sequence_names("test") == ["seq"]
