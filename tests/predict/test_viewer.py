"""The multiplane export: layers reproduce the source render; the HTML viewer moves the camera."""

import shutil
import subprocess

import imageio.v3 as iio
import numpy as np
import pytest
import torch

from mononerf.predict.checkpoint import load_checkpoint
from mononerf.predict.viewer import export_viewer, layer_rgba
from mononerf.rendering.mpi import MPI, render_source


def over(layers: torch.Tensor) -> torch.Tensor:
    """Back-to-front "over" compositing of (D, 4, H, W) near → far layers onto black."""
    out = torch.zeros_like(layers[0, :3])
    for layer in layers.flip(0):
        out = layer[3:] * layer[:3] + (1 - layer[3:]) * out
    return out


def test_layers_composite_to_the_source_render(tiny_checkpoint, scene_frames):
    model = load_checkpoint(tiny_checkpoint, torch.device("cpu")).module.model
    image = torch.from_numpy(scene_frames[5]).permute(2, 0, 1).float()[None] / 255
    K = torch.tensor([[50.0, 0, 31.5], [0, 70.0, 30.0], [0, 0, 1]])
    with torch.no_grad():
        mpi = model.build_mpi(image)
        expected = render_source(mpi, K[None])["rgb"][0].double()
    assert torch.allclose(over(layer_rgba(mpi, K)), expected, atol=1e-5)


@pytest.fixture(scope="session")
def chromium() -> str:
    """Headless Chromium (``.ci/run`` installs it where apt-get can); without it the test is skipped."""
    if shutil.which("chromium") is None:
        pytest.skip("headless Chromium is not installed (apt-get install chromium)")
    return shutil.which("chromium")


def screenshot(chromium: str, page, hash_: str, out, profile) -> np.ndarray:
    command = [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
               "--disable-component-update", "--no-first-run", f"--user-data-dir={profile}", "--hide-scrollbars",
               "--window-size=400,400", f"--screenshot={out}", f"{page.as_uri()}#{hash_}"]
    subprocess.run(command, capture_output=True, timeout=120, check=True)
    return iio.imread(out)[..., :3].astype(np.float64)


def square_centre(shot: np.ndarray) -> np.ndarray:
    """(x, y) centroid of the white pixels (the grey help text stays below the threshold)."""
    ys, xs = np.nonzero(shot.min(-1) > 230)
    return np.array([xs.mean(), ys.mean()])


def square_width(shot: np.ndarray) -> int:
    columns = np.nonzero((shot.min(-1) > 230).any(0))[0]
    return columns.max() - columns.min() + 1


def test_viewer_moves_the_camera(chromium, tmp_path):
    """A white square on a plane at depth 1 in front of a grey wall at depth 10: moving the camera by
    (x, y) shifts the square by -(fx x, fy y) pixels of the MPI, the wall by a tenth of that; moving
    it forward by 0.5 doubles the square's size."""
    size, fx, fy = 64, 40.0, 60.0
    rgb = torch.full((1, 2, 3, size, size), 0.3)
    rgb[0, 0] = 1.0
    sigma = torch.zeros(1, 2, 1, size, size)
    sigma[0, 0, :, 24:40, 24:40] = 100.0
    sigma[0, 1] = 100.0
    mpi = MPI(rgb=rgb, sigma=sigma, disparity=torch.tensor([[1.0, 0.1]]))
    K = torch.tensor([[fx, 0, 31.5], [0, fy, 31.5], [0, 0, 1]])
    export_viewer(tmp_path / "viewer", mpi, K, motion_range=0.1)
    page = tmp_path / "viewer" / "index.html"
    rest = screenshot(chromium, page, "x=0&y=0&z=0", tmp_path / "rest.png", tmp_path / "profile")
    moved = screenshot(chromium, page, "x=0.1&y=0.05&z=0", tmp_path / "moved.png", tmp_path / "profile")
    assert np.abs(rest - moved).mean() > 1.0  # the two views differ
    scale = 0.95 * 400 / size  # screen pixels per MPI pixel
    assert np.allclose(square_centre(rest), [200, 200], atol=scale)
    shift = (square_centre(moved) - square_centre(rest)) / scale
    assert np.allclose(shift, [-fx * 0.1, -fy * 0.05], atol=0.5)
    closer = screenshot(chromium, page, "z=0.5", tmp_path / "closer.png", tmp_path / "profile")
    assert square_width(closer) / square_width(rest) == pytest.approx(2.0, rel=0.05)  # depth 1 -> 0.5
