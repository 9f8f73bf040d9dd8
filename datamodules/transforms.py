"""Bringing frames, intrinsics and depth maps to the working resolution; the training clips'
augmentations (``augment``: mirroring, colour jitter).

``resize="squash"`` resizes the full frame to (H, W); ``resize="crop"`` first centre-crops it to
the aspect ratio W/H, then resizes. Intrinsics follow docs/conventions.md: pixel centres at
integer coordinates, a crop subtracts its offset from (cx, cy), a resize by (sx, sy) scales
row 0 of K by sx and row 1 by sy.
"""

import cv2
import numpy as np
import torch
from kornia.augmentation import ColorJitter

RESIZE_MODES = ("squash", "crop")
DEPTH_SIZES = ("working", "native")

Box = tuple[int, int, int, int]  # top, left, height, width in source pixels


def crop_box(height: int, width: int, out_hw: tuple[int, int], mode: str) -> Box:
    """Region of a (height, width) frame kept before resizing to ``out_hw``."""
    if mode == "squash":
        return 0, 0, height, width
    if mode != "crop":
        raise ValueError(f"resize must be one of {RESIZE_MODES}, got {mode!r}")
    aspect = out_hw[1] / out_hw[0]
    if width / height > aspect:
        crop_w = min(width, round(height * aspect))
        return 0, (width - crop_w) // 2, height, crop_w
    crop_h = min(height, round(width / aspect))
    return (height - crop_h) // 2, 0, crop_h, width


def pixel_intrinsics(
    intrinsics: np.ndarray, image_hw: tuple[int, int], box: Box, out_hw: tuple[int, int]
) -> np.ndarray:
    """(3, 3) float64 pixel K at ``out_hw`` from normalised (fx/W, fy/H, cx/W, cy/H)."""
    fx, fy, cx, cy = np.asarray(intrinsics, dtype=np.float64)
    height, width = image_hw
    top, left, crop_h, crop_w = box
    sx, sy = out_hw[1] / crop_w, out_hw[0] / crop_h
    return np.array(
        [
            [fx * width * sx, 0.0, (cx * width - left) * sx],
            [0.0, fy * height * sy, (cy * height - top) * sy],
            [0.0, 0.0, 1.0],
        ]
    )


def fit_image(image: np.ndarray, box: Box, out_hw: tuple[int, int]) -> torch.Tensor:
    """Crop ``box`` of an (h, w, 3) uint8 image and resize it: (3, H, W) float32 in [0, 1]."""
    top, left, crop_h, crop_w = box
    region = image[top : top + crop_h, left : left + crop_w]
    shrinking = out_hw[0] * out_hw[1] < crop_h * crop_w
    interpolation = cv2.INTER_AREA if shrinking else cv2.INTER_LINEAR
    if region.shape[:2] != tuple(out_hw):
        region = cv2.resize(region, (out_hw[1], out_hw[0]), interpolation=interpolation)
    return torch.from_numpy(np.ascontiguousarray(region)).permute(2, 0, 1).float().div_(255.0)


def fit_depth(depth: np.ndarray, out_hw: tuple[int, int], resize: str, depth_size: str) -> torch.Tensor:
    """Depth map (h, w) metres to (1, h', w') float32, cropped like the colour frame.

    The depth map is assumed to cover the colour frame's field of view. ``depth_size="working"``
    nearest-resizes it to ``out_hw`` (pixel-centre aligned, no mixing of valid and invalid
    depths); ``"native"`` keeps the file's resolution (only the crop is applied).
    """
    if depth_size not in DEPTH_SIZES:
        raise ValueError(f"depth_size must be one of {DEPTH_SIZES}, got {depth_size!r}")
    top, left, crop_h, crop_w = crop_box(*depth.shape, out_hw, resize)
    region = depth[top : top + crop_h, left : left + crop_w]
    if depth_size == "working" and region.shape != tuple(out_hw):
        region = cv2.resize(region, (out_hw[1], out_hw[0]), interpolation=cv2.INTER_NEAREST_EXACT)
    return torch.from_numpy(np.ascontiguousarray(region, dtype=np.float32)).unsqueeze(0)


MIRROR_X = torch.diag(torch.tensor([-1.0, 1.0, 1.0, 1.0]))  # x → −x, in the world and in every camera


def mirror_clip(sample: dict) -> dict:
    """The clip mirrored left to right, as if the world were: images and depth maps flipped along
    their width, ``cx`` → ``W − 1 − cx`` (pixel centres at integers), ``c2w`` → ``M c2w M`` with
    ``M = diag(−1, 1, 1, 1)`` (so every relative pose ``T`` becomes ``M T M``). The mirrored clip is
    what a camera with mirrored intrinsics would film moving through a mirrored room: the losses'
    geometry holds for it unchanged. Returns a new dict; the other keys are shared."""
    images = sample["images"].flip(-1)
    K = sample["K"].clone()
    K[:, 0, 2] = images.shape[-1] - 1 - K[:, 0, 2]
    mirror = MIRROR_X.to(sample["c2w"])
    out = {**sample, "images": images, "K": K, "c2w": mirror @ sample["c2w"] @ mirror}
    if "depth" in sample:
        out["depth"] = sample["depth"].flip(-1)
    return out


def random_mirror(sample: dict) -> dict:
    """``mirror_clip(sample)`` with probability 1/2, drawn from torch's generator; else ``sample``."""
    return mirror_clip(sample) if bool(torch.rand(()) < 0.5) else sample


# monodepth2's colour augmentation, one draw per clip (same_on_batch over its frames): with
# probability 1/2, brightness, contrast and saturation factors in [0.8, 1.2], then the hue turned by up
# to ±0.1 of a turn, in that order, with torchvision's formulas
COLOUR_JITTER = ColorJitter(0.2, 0.2, 0.2, 0.1, p=0.5, same_on_batch=True, order=(0, 1, 2, 3))


def random_colour_jitter(sample: dict) -> dict:
    """``sample`` with ``network_images``, the frames the encoders see: ``COLOUR_JITTER`` of its
    images (torch's generator). The losses compare renders with ``images``, which stay as they are
    (monodepth2's augmentation)."""
    return {**sample, "network_images": COLOUR_JITTER(sample["images"])}


def augment(sample: dict, mirror: bool, colour_jitter: bool) -> dict:
    """A training clip through the augmentations switched on: ``random_mirror``, then
    ``random_colour_jitter`` (of the mirrored frames)."""
    if mirror:
        sample = random_mirror(sample)
    return random_colour_jitter(sample) if colour_jitter else sample
