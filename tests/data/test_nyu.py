"""NYU Depth v2: the real PNG samples and a small fake labeled .mat in the h5py (transposed) layout."""

import cv2
import h5py
import numpy as np
import pytest

from datamodules.clips import Clip
from datamodules.dataset import ClipDataset
from datamodules.nyu import NYU_PIXEL_INTRINSICS, load_mat, load_png_folder, read_split_indices


def test_png_samples_depth_in_metres(shared_data):
    root = shared_data / "nyu_samples" / "metric3d_nyu_demo"
    sequence = load_png_folder(root)
    assert sequence.frame_ids == ["00000", "00050", "00100"] and sequence.has_depth.all()
    np.testing.assert_array_equal(sequence.c2w, np.tile(np.eye(4), (3, 1, 1)))
    raw = cv2.imread(str(root / "depth" / "sync_depth_00050.png"), cv2.IMREAD_UNCHANGED)
    depth = sequence.read_depth(1)
    np.testing.assert_allclose(depth, raw / 1000.0, rtol=1e-6)
    assert 0.1 < np.median(depth[depth > 0]) < 10.0  # indoor metres, zeros kept invalid
    assert (depth == 0).mean() > 0.2

    sample = ClipDataset([sequence], [Clip(0, (1,), 0)], (256, 256), depth_size="native")[0]
    fx, fy, cx, cy = 518.8579, 519.46961, 325.58245, 253.73617  # test_annotations.json, at 640x480
    np.testing.assert_allclose(
        sample["K"][0], [[fx * 0.4, 0, cx * 0.4], [0, fy * 256 / 480, cy * 256 / 480], [0, 0, 1]], rtol=1e-6
    )
    assert sample["depth"].shape == (1, 1, 480, 640) and sample["images"].shape == (1, 3, 256, 256)


@pytest.fixture
def fake_mat(tmp_path):
    """4 frames in the h5py view of the labeled .mat: images (4, 3, 640, 480), depths (4, 640, 480)."""
    images = np.fromfunction(lambda i, c, x, y: (x + 7 * i + c) % 256, (4, 3, 640, 480)).astype(np.uint8)
    depths = np.fromfunction(lambda i, x, y: 1.0 + i + 0.001 * y, (4, 640, 480)).astype(np.float32)
    path = tmp_path / "nyu_depth_v2_labeled.mat"
    with h5py.File(path, "w") as mat:
        mat["images"] = images
        mat["depths"] = depths
    splits = tmp_path / "splits.mat"
    with h5py.File(splits, "w") as mat:
        mat["testNdxs"] = np.array([[2.0, 4.0]])  # 1-based, as in the official file
        mat["trainNdxs"] = np.array([[1.0], [3.0]])
    return path, splits


def test_fake_mat_transposed_layout(fake_mat):
    path, splits = fake_mat
    np.testing.assert_array_equal(read_split_indices(splits, "train"), [0, 2])
    sequence = load_mat(path, splits, "test")
    assert sequence.frame_ids == ["0002", "0004"] and len(sequence) == 2
    image, depth = sequence.read_image(0), sequence.read_depth(0)  # file row 1
    assert image.shape == (480, 640, 3) and depth.shape == (480, 640)
    assert image[10, 20, 2] == (20 + 7 + 2) % 256  # column x = 20, channel 2
    np.testing.assert_allclose(depth[:, 5], 2.0 + 0.001 * np.arange(480), rtol=1e-6)  # row y varies down
    fx, fy, cx, cy = NYU_PIXEL_INTRINSICS
    np.testing.assert_allclose(sequence.intrinsics[1], [fx / 640, fy / 480, cx / 640, cy / 480])
    assert len(load_mat(path, None, "test")) == 4


def test_missing_or_unreadable_mat_files_are_named(tmp_path, fake_mat):
    from datamodules.errors import DatasetFormatError

    path, splits = fake_mat
    garbage = tmp_path / "garbage.mat"
    garbage.write_text("not a MATLAB file")
    with pytest.raises(FileNotFoundError, match="missing.mat: no such file"):
        load_mat(tmp_path / "missing.mat", splits, "test")
    with pytest.raises(DatasetFormatError, match="garbage.mat: not an HDF5 file"):
        load_mat(garbage, splits, "test")
    with pytest.raises(FileNotFoundError, match="missing_splits.mat: no such file"):
        load_mat(path, tmp_path / "missing_splits.mat", "test")
    pytest.importorskip("scipy.io")
    with pytest.raises(DatasetFormatError, match="garbage.mat: not a MATLAB v5 or HDF5 file"):
        read_split_indices(garbage, "test")


def test_matlab_v5_splits(tmp_path):
    scipy_io = pytest.importorskip("scipy.io")
    path = tmp_path / "splits.mat"
    scipy_io.savemat(path, {"testNdxs": np.array([[1], [654]], dtype=np.float64)})
    np.testing.assert_array_equal(read_split_indices(path, "test"), [0, 653])


@pytest.mark.parametrize("entry", ['{"rgb": "rgb/rgb_00000.jpg"}', '{"rgb": "rgb/rgb_00000.jpg", "cam_in": [518.8, 519.5]}'])
def test_png_folder_with_a_bad_annotation_names_the_file(shared_data, tmp_path, entry):
    from datamodules.errors import DatasetFormatError

    root = shared_data / "nyu_samples" / "metric3d_nyu_demo"
    for folder in ("rgb", "depth"):
        (tmp_path / folder).symlink_to(root / folder)
    (tmp_path / "test_annotations.json").write_text('{"files": [' + entry + "]}")
    with pytest.raises(DatasetFormatError, match=r"test_annotations.json: expected \{'files'"):
        load_png_folder(tmp_path)


def test_a_depth_scale_in_the_annotations_must_match_depth_units(shared_data, tmp_path):
    from datamodules.errors import DataConfigError

    root = shared_data / "nyu_samples" / "metric3d_nyu_demo"  # its annotations give depth_scale 1000
    assert load_png_folder(root, depth_units=1000.0).depth_units == 1000.0
    with pytest.raises(DataConfigError) as error:
        load_png_folder(root, depth_units=5000.0)
    assert str(error.value) == (f"{root / 'test_annotations.json'} gives depth_scale 1000 per metre for its depth PNGs, "
                                "data.depth_units is 5000: set data.depth_units to the file's")
