"""Synthetic test batches in the sample-dict layout (docs/conventions.md) and a stub model."""

import torch
from kornia.geometry.conversions import axis_angle_to_rotation_matrix
from torch import nn

H, W = 16, 20


def trajectory(n: int, seed: int) -> torch.Tensor:
    """(n, 4, 4) float32 c2w poses of a smooth random walk."""
    g = torch.Generator().manual_seed(seed)
    c2w = torch.eye(4).repeat(n, 1, 1)
    c2w[:, :3, :3] = axis_angle_to_rotation_matrix(torch.cumsum(torch.randn(n, 3, generator=g) * 0.05, 0))
    c2w[:, :3, 3] = torch.cumsum(torch.randn(n, 3, generator=g) * 0.1, 0)
    return c2w


def quantised(*shape, generator) -> torch.Tensor:
    """Random images in [0, 1] on the 8-bit grid (so PNG round trips are exact)."""
    return torch.randint(0, 256, shape, generator=generator).float() / 255


def make_batch(sequences: list[str], frames: int, seed: int = 0, depth_hw=(24, 30), first: int = 0) -> dict:
    """A collated batch of ``frames``-frame clips, one per name in ``sequences``."""
    g = torch.Generator().manual_seed(seed)
    B = len(sequences)
    K = torch.tensor([[18.0, 0, W / 2], [0, 18.0, H / 2], [0, 0, 1]])
    depth = 0.5 + 8 * torch.rand(B, frames, 1, *depth_hw, generator=g)
    depth[..., :2, :] = 0  # invalid rows
    return {
        "images": quantised(B, frames, 3, H, W, generator=g),
        "K": K.expand(B, frames, 3, 3).clone(),
        "c2w": torch.stack([trajectory(frames, seed + b) for b in range(B)]),
        "depth": depth,
        "timestamps": (torch.arange(frames, dtype=torch.float64) + first)[None].repeat(B, 1) / 30 + 100.0,
        "sequence": list(sequences),
        "frame_ids": [[f"{first + i:06d}" for i in range(frames)] for _ in sequences],
        "source_index": torch.zeros(B, dtype=torch.int64),
    }


class StubModel(nn.Module):
    """The evaluation interface of MonoNeRF with trivial outputs: constant depth, identity (or a set
    translation) poses, and renders that copy the source image. Records the poses it renders with."""

    def __init__(self, depth: float = 2.0, translation=None):
        super().__init__()
        self.depth, self.translation, self.rendered_poses = depth, translation, []

    def predict_depth(self, image):
        return torch.full_like(image[:, :1], self.depth)

    def predict_pose(self, source, target, target_first=False):
        T = torch.eye(4, device=source.device).repeat(source.shape[0], 1, 1)
        if self.translation is not None:
            T[:, :3, 3] = torch.as_tensor(self.translation, dtype=T.dtype)
        return T

    def build_mpi(self, image):
        return image

    def render(self, mpi, K_src, K_tgt, T_s2t):
        self.rendered_poses.append(T_s2t)
        return {"rgb": mpi, "depth": torch.full_like(mpi[:, :1], self.depth)}

    def render_source(self, mpi, K):
        depth = torch.full_like(mpi[:, :1], self.depth)
        return {"depth": depth, "weights": torch.ones_like(depth)[:, None]}  # one plane
