"""Squash / crop resizing and the matching intrinsics."""

import numpy as np
import pytest
import torch
from kornia.geometry.camera import project_points, unproject_points

from datamodules.transforms import COLOUR_JITTER, crop_box, fit_depth, fit_image, mirror_clip, pixel_intrinsics
from mononerf.geometry.poses import relative_pose


def test_crop_box_landscape_and_portrait():
    assert crop_box(360, 540, (256, 256), "crop") == (0, 90, 360, 360)
    assert crop_box(30, 20, (16, 16), "crop") == (5, 0, 20, 20)
    assert crop_box(360, 540, (256, 384), "crop") == (0, 0, 360, 540)
    assert crop_box(360, 540, (256, 256), "squash") == (0, 0, 360, 540)
    with pytest.raises(ValueError):
        crop_box(360, 540, (256, 256), "pad")


def test_crop_intrinsics_by_hand():
    """HoloLens K (fx 495.5678, fy 495.4820, cx 269.5029, cy 169.1941 at 540x360), cropped to
    360x360 at x offset 90 and resized by 256/360."""
    normalised = [495.5677570 / 540, 495.4819626 / 360, 269.5028972 / 540, 169.1941121 / 360]
    K = pixel_intrinsics(normalised, (360, 540), crop_box(360, 540, (256, 256), "crop"), (256, 256))
    s = 256 / 360
    np.testing.assert_allclose(
        K, [[495.5677570 * s, 0, 179.5028972 * s], [0, 495.4819626 * s, 169.1941121 * s], [0, 0, 1]]
    )


@pytest.mark.parametrize("mode", ["squash", "crop"])
def test_resized_marker_lands_where_K_projects(mode):
    """A bright pixel on the ray of a 3D point appears where the working K projects that point."""
    image = np.zeros((360, 540, 3), np.uint8)
    normalised = np.array([0.9, 1.3, 0.5, 0.47])
    K_native = pixel_intrinsics(normalised, (360, 540), (0, 0, 360, 540), (360, 540))
    point = np.array([0.25, 0.1, 2.0])
    u, v, _ = K_native @ point / point[2]
    image[round(v) - 2 : round(v) + 3, round(u) - 2 : round(u) + 3] = 255
    box = crop_box(360, 540, (128, 128), mode)
    resized = fit_image(image, box, (128, 128))
    assert resized.shape == (3, 128, 128) and resized.dtype == torch.float32 and resized.max() <= 1.0
    weights = resized[0].numpy()
    ys, xs = np.mgrid[:128, :128]
    centre = np.array([(xs * weights).sum(), (ys * weights).sum()]) / weights.sum()
    K = pixel_intrinsics(normalised, (360, 540), box, (128, 128))
    expected = (K @ point / point[2])[:2]
    np.testing.assert_allclose(centre, expected, atol=0.6)  # half-pixel resampling offsets only


def test_depth_working_and_native():
    depth = np.zeros((360, 540), np.float32)
    depth[:, 270:] = 3.0
    native = fit_depth(depth, (256, 256), "crop", "native")
    assert native.shape == (1, 360, 360) and native.dtype == torch.float32
    working = fit_depth(depth, (256, 256), "crop", "working")
    assert working.shape == (1, 256, 256)
    assert set(np.unique(working.numpy())) == {0.0, 3.0}  # nearest: no blended depths
    with pytest.raises(ValueError):
        fit_depth(depth, (256, 256), "crop", "half")


def _project(K: torch.Tensor, T: torch.Tensor, pixels: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
    """(N, 2) pixels of one camera, at their depths (N,), seen from another through T and K."""
    points = unproject_points(pixels, depth[:, None], K)  # z-depth along the pixel's ray
    return project_points(points @ T[:3, :3].T + T[:3, 3], K)


def test_a_mirrored_clip_has_the_mirrored_geometry(clip_batch):
    """A source pixel and its GT depth land on the target pixel (u, v) in the clip and on
    (W − 1 − u, v) in the mirrored clip: intrinsics and poses are mirrored with the images."""
    sample = {key: value[0] for key, value in clip_batch.items() if key in ("images", "K", "c2w", "depth")}
    mirrored = mirror_clip(sample)
    H, W = sample["images"].shape[-2:]
    assert torch.equal(mirrored["images"], sample["images"].flip(-1)) and torch.equal(mirrored["depth"], sample["depth"].flip(-1))
    generator = torch.Generator().manual_seed(0)
    pixels = torch.stack([torch.randint(0, W, (50,), generator=generator), torch.randint(0, H, (50,), generator=generator)], 1)
    s, t = 1, 2
    landed = {}
    for name, clip, columns in (("clip", sample, pixels[:, 0]), ("mirrored", mirrored, W - 1 - pixels[:, 0])):
        c2w, K = clip["c2w"].double(), clip["K"].double()
        depth = clip["depth"][s, 0, pixels[:, 1], columns].double()
        at = torch.stack([columns, pixels[:, 1]], 1).double()
        landed[name] = _project(K[s], relative_pose(c2w[s], c2w[t]), at, depth)
    assert (sample["depth"][s, 0, pixels[:, 1], pixels[:, 0]] > 0).all()
    torch.testing.assert_close(landed["mirrored"][:, 0], W - 1 - landed["clip"][:, 0], atol=1e-4, rtol=0)
    torch.testing.assert_close(landed["mirrored"][:, 1], landed["clip"][:, 1], atol=1e-4, rtol=0)
    assert landed["clip"][:, 0].sub(pixels[:, 0]).abs().max() > 0.5  # the camera moved: not a trivial check


def test_the_reprojection_loss_of_a_mirrored_clip_is_unchanged(clip_batch):
    """With GT depth and poses, the photometric reprojection of the targets into the source costs
    the same in the mirrored clip (the mirror is a symmetry of the losses' geometry)."""
    from mononerf.losses.calibration import reprojection

    losses = []
    for mirror in (False, True):
        items = [{key: clip_batch[key][b] for key in ("images", "K", "c2w", "depth")} for b in range(len(clip_batch["images"]))]
        items = [mirror_clip(item) if mirror else item for item in items]
        images, K, c2w, depth = (torch.stack([item[key] for item in items]) for key in ("images", "K", "c2w", "depth"))
        T_s2t = torch.stack([relative_pose(c2w[:, 1], c2w[:, t]) for t in (0, 2)], 1)
        loss, _ = reprojection(images[:, 1], images[:, [0, 2]], depth[:, 1], T_s2t, K[:, 1])
        losses.append(loss)
    torch.testing.assert_close(losses[1], losses[0], atol=2e-5, rtol=0)


def test_colour_jitter_is_torchvision_colour_jitter_in_its_order():
    """``COLOUR_JITTER`` (kornia) equals torchvision's brightness, contrast, saturation and hue
    adjustments applied in that order, hue in turns, with one draw for all frames of a clip; unit
    factors leave the frames as they are."""
    import torchvision.transforms.functional as TF

    frames = torch.rand(3, 3, 20, 24, generator=torch.Generator().manual_seed(0))
    params = COLOUR_JITTER.forward_parameters(frames.shape)
    params["batch_prob"] = torch.ones(3)
    for name in ("brightness", "contrast", "saturation"):
        assert torch.all(params[f"{name}_factor"] == params[f"{name}_factor"][0])  # one draw per clip
        params[f"{name}_factor"] = torch.ones(3)
    params["hue_factor"] = torch.zeros(3)
    torch.testing.assert_close(COLOUR_JITTER(frames, params=params), frames, atol=1e-5, rtol=0)
    factors = {"brightness_factor": 1.15, "contrast_factor": 0.85, "saturation_factor": 1.2, "hue_factor": -0.07}
    params.update({name: torch.full((3,), value) for name, value in factors.items()})
    expected = TF.adjust_hue(
        TF.adjust_saturation(TF.adjust_contrast(TF.adjust_brightness(frames, 1.15), 0.85), 1.2), -0.07
    )
    torch.testing.assert_close(COLOUR_JITTER(frames, params=params), expected, atol=2e-3, rtol=0)
