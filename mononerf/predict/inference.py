"""The model on the kept frames: depth maps, the chained trajectory, clips and their photometric error.

Every function takes frames on the CPU, runs the network in batches on the model's device and
returns CPU tensors. ``track(iterable, description, total)`` wraps the loops (a progress bar).
"""

from collections.abc import Callable, Iterable

import torch

from mononerf.losses.photometric import l1_map, masked_mean
from mononerf.metrics.trajectory import chain_relative_poses
from mononerf.rendering.mpi import MPI

Track = Callable[[Iterable, str, int | None], Iterable]


def no_bar(iterable: Iterable, description: str, total: int | None) -> Iterable:
    return iterable


def batches(count: int, size: int) -> list[slice]:
    return [slice(i, min(i + size, count)) for i in range(0, count, size)]


def device_of(model: torch.nn.Module) -> torch.device:
    return next(model.parameters()).device


@torch.no_grad()
def depth_maps(
    model, images: torch.Tensor, K: torch.Tensor, batch_size: int, source: str = "rendered", track: Track = no_bar
) -> torch.Tensor:
    """(N, 1, H, W) depth in model units: the rendered MPI depth D̂_s, or the ``monocular`` head D_s."""
    device, out = device_of(model), []
    parts = batches(len(images), batch_size)
    for part in track(parts, "depth maps", len(parts)):
        image = images[part].to(device)
        if source == "monocular":
            out.append(model.predict_depth(image).cpu())
        else:
            mpi = model.build_mpi(image)
            out.append(model.render_source(mpi, K.to(device).expand(len(image), 3, 3))["depth"].cpu())
    return torch.cat(out)


@torch.no_grad()
def trajectory(model, images: torch.Tensor, batch_size: int, track: Track = no_bar) -> torch.Tensor:
    """(N, 4, 4) camera-to-world poses, first camera = world, chaining ``predict_pose(I_i, I_i+1)``."""
    device, steps = device_of(model), []
    parts = batches(len(images) - 1, batch_size)
    for part in track(parts, "camera poses", len(parts)):
        source = images[part].to(device)
        target = images[part.start + 1 : part.stop + 1].to(device)
        steps.append(model.predict_pose(source, target).double().cpu())
    return chain_relative_poses(torch.cat(steps))


@torch.no_grad()
def mpi_of(model, image: torch.Tensor) -> MPI:
    """Full-resolution MPI of one (3, H, W) frame, on the model's device."""
    return model.build_mpi(image[None].to(device_of(model)))


@torch.no_grad()
def render_views(
    model, mpi: MPI, K: torch.Tensor, T_s2t: torch.Tensor, batch_size: int, track: Track = no_bar
) -> torch.Tensor:
    """(M, 3, H, W) renders of a one-image MPI into the cameras ``T_s2t`` (M, 4, 4)."""
    device, out, mpi = device_of(model), [], mpi.for_viewing()
    parts = batches(len(T_s2t), batch_size)
    for part in track(parts, "novel views", len(parts)):
        T = T_s2t[part].to(device=device, dtype=torch.float32)
        b = len(T)
        repeated = mpi.repeat_interleave(b)
        Kb = K.to(device).expand(b, 3, 3)
        out.append(model.render(repeated, Kb, Kb, T)["rgb"].clamp(0, 1).cpu())
    return torch.cat(out)


def clip_indices(count: int, gap: int) -> list[tuple[int, int, int]]:
    """3-frame clips ``(i − gap, i, i + gap)`` of the kept frames; the middle one is the source."""
    return [(i - gap, i, i + gap) for i in range(gap, count - gap)]


def clip_batch(images: torch.Tensor, K: torch.Tensor, clips: list[tuple[int, int, int]], device) -> dict:
    """A training batch of clips: ``images`` (B, 3, 3, H, W), ``K`` (B, 3, 3, 3), ``source_index`` 1."""
    index = torch.tensor(clips, device=images.device)
    return {
        "images": images[index].to(device),
        "K": K.to(device).expand(len(clips), 3, 3, 3),
        "source_index": 1,
    }


@torch.no_grad()
def photometric_error(model, images: torch.Tensor, K: torch.Tensor, clips: list, batch_size: int) -> float:
    """Mean over clips of the L1 error of the rendered targets, over valid pixels, in [0, 1] units."""
    device, total = device_of(model), 0.0
    for part in batches(len(clips), batch_size):
        batch = clip_batch(images, K, clips[part], device)
        out = model(batch)
        rendered = out["target"][0]
        targets = batch["images"][:, out["target_index"]].flatten(0, 1)
        for rgb, target, mask in zip(rendered["rgb"], targets, rendered["mask"]):
            total += masked_mean(l1_map(rgb[None], target[None]), mask[None]).item()
    return total / (2 * len(clips))


def frame_difference(images: torch.Tensor) -> float:
    """Median over consecutive frames of the mean absolute colour difference (0 for a still video)."""
    return (images[1:] - images[:-1]).abs().mean(dim=(1, 2, 3)).median().item()
