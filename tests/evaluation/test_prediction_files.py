"""Saved predictions that cannot be scored stop with ``PredictionError`` naming the file."""

import numpy as np
import pytest
import torch
import imageio.v3 as iio

from mononerf.evaluation import io


@pytest.mark.parametrize(
    "array, message",
    [
        (np.full((12, 18), np.nan, np.float32), "216 of 216 depths are negative or not finite"),
        (np.concatenate([np.ones((6, 18)), -np.ones((6, 18))]).astype(np.float32), "108 of 216 depths are negative"),
        (np.zeros((12, 18), np.float32), "no depth is positive"),
        (np.ones((2, 12, 18), np.float32), r"expected a 2-D array of depths \(H, W\), got float32 \(2, 12, 18\)"),
        (np.ones((18, 12), np.float32), "prediction is 18x12, GT 12x18: another aspect ratio"),
    ],
)
def test_bad_depth_predictions(tmp_path, array, message):
    path = io.depth_path(tmp_path, "seq", "000")
    path.parent.mkdir()
    np.save(path, array)
    with pytest.raises(io.PredictionError, match=rf"seq/000.npy: {message}"):
        io.load_depth(tmp_path, "seq", "000", (12, 18))


def test_depth_predictions_that_are_fine(tmp_path):
    io.save_depth(tmp_path, "seq", "000", torch.full((1, 1, 6, 9), 2.0))  # half the GT size, same aspect
    assert io.load_depth(tmp_path, "seq", "000", (12, 18)).shape == (1, 1, 6, 9)
    io.depth_path(tmp_path, "seq", "001").write_bytes(b"garbage")
    with pytest.raises(io.PredictionError, match="001.npy: not a readable .npy array"):
        io.load_depth(tmp_path, "seq", "001")


@pytest.mark.parametrize(
    "line",
    ["0.1 0 0 nan 0 0 0 1", "0.1 0 0 0 0 0 1", "0.1 a b", "0.1 0 0 0 0 0 0 0"],
)
def test_bad_trajectory_lines_name_file_and_line(tmp_path, line):
    path = tmp_path / "seq.txt"
    path.write_text("# timestamp tx ty tz qx qy qz qw\n0.0 0 0 0 0 0 0 1\n" + line + "\n")
    with pytest.raises(io.PredictionError, match=r"seq.txt:3: expected 'timestamp tx ty tz qx qy qz qw'"):
        io.read_tum(path)
    with pytest.raises(io.PredictionError, match="no trajectory prediction: .*other.txt"):
        io.read_tum(tmp_path / "other.txt")


def test_bad_rendered_views(tmp_path):
    good = np.zeros((16, 20, 3), np.uint8)
    iio.imwrite(tmp_path / "good.png", good)
    assert io.load_image(tmp_path / "good.png", (16, 20)).shape == (3, 16, 20)
    with pytest.raises(io.PredictionError, match=r"good.png: view is 16x20, the target 32x20 .* data.image_size=\[16,20\]"):
        io.load_image(tmp_path / "good.png", (32, 20))
    iio.imwrite(tmp_path / "grey.png", good[..., 0])
    with pytest.raises(io.PredictionError, match=r"grey.png: expected an 8-bit RGB image, got uint8 \(16, 20\)"):
        io.load_image(tmp_path / "grey.png")
    (tmp_path / "junk.png").write_bytes(b"not a png")
    with pytest.raises(io.PredictionError, match="junk.png: not a readable image"):
        io.load_image(tmp_path / "junk.png")
