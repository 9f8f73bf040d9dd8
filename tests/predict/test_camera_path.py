"""Novel-view camera paths and the depth PNG encoding."""

import imageio.v3 as iio
import pytest
import torch

from mononerf.geometry.poses import pose_from_axis_angle
from mononerf.metrics.trajectory import chain_relative_poses
from mononerf.predict.camera_path import camera_path
from mononerf.predict.outputs import write_depth_png


def test_zoom_moves_along_the_optical_axis():
    T = camera_path("zoom", 8, amplitude=0.5, focus=2.0)
    assert T.shape == (8, 4, 4) and torch.allclose(T[:, :3, :3], torch.eye(3, dtype=torch.float64).expand(8, 3, 3))
    assert torch.allclose(T[:, :2, 3], torch.zeros(8, 2, dtype=torch.float64))
    assert T[2, 2, 3] == pytest.approx(-0.5)  # a quarter turn: the camera is 0.5 forward


def test_swing_keeps_looking_at_the_focus():
    T = camera_path("swing", 8, amplitude=0.3, focus=2.0)
    focus = T @ torch.tensor([0.0, 0.0, 2.0, 1.0], dtype=torch.float64)
    assert torch.allclose(focus[:, :2], torch.zeros(8, 2, dtype=torch.float64), atol=1e-12)
    centres = torch.linalg.inv(T)[:, :3, 3]
    assert centres[:, 0].abs().max() == pytest.approx(0.3)
    assert torch.allclose(centres[:, 1:], torch.zeros(8, 2, dtype=torch.float64))


def test_trajectory_path_is_identity_at_the_chosen_frame():
    steps = pose_from_axis_angle(torch.randn(4, 3, dtype=torch.float64) * 0.1, torch.randn(4, 3, dtype=torch.float64))
    c2w = chain_relative_poses(steps)
    T = camera_path("trajectory", 0, 0.0, 1.0, c2w, frame=2)
    assert torch.allclose(T[2], torch.eye(4, dtype=torch.float64), atol=1e-12)
    assert torch.allclose(T[3], steps[2], atol=1e-12)  # frame 2 -> frame 3 is the predicted step


def test_depth_png_holds_millimetres(tmp_path):
    depth = torch.tensor([[0.2, 1.2341], [20.0, 3.0]])
    write_depth_png(tmp_path / "d.png", depth[None])
    assert iio.imread(tmp_path / "d.png").tolist() == [[200, 1234], [20000, 3000]]
