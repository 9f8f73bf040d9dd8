"""Multiplane NeRF decoder: encoder features + PE(plane disparity) → RGB and density per plane.

The decoder is the disparity-conditioned U-Net of MINE: at the bottleneck and at every skip the
encoder features are concatenated with the positional encoding of the plane's disparity, and the
whole decoder runs once per plane (all planes batched). Because PE(d) is constant over the image
and the convolutions pad by reflection, a convolution over ``[per-plane x, shared skip, PE(d)]``
equals ``conv_x(x) + conv_skip(skip) + bias(d)`` exactly. ``PlaneConditionedConv`` evaluates it
that way, so the shared encoder features are convolved once per image instead of once per plane,
and it folds the nearest ×2 upsampling in front of it into the per-plane convolution
(``upsample_conv3x3``), which returns its output already reflect-padded for the two layers that
read it (the next convolution and the head).

Speed and memory options (none changes the function computed): ``channels_last`` runs the
convolutions in NHWC layout; ``plane_chunk`` decodes that many planes at a time and, with
``checkpoint``, recomputes each chunk's activations in the backward pass instead of storing them.
"""

import torch
import torch.nn as nn
import torch.nn.functional as F
from torch.utils.checkpoint import checkpoint as checkpointed

from mononerf.models.layers import elu_, pad1, positional_encoding, upsample_conv3x3
from mononerf.rendering.mpi import MPI


class PlaneConditionedConv(nn.Module):
    """3×3 reflect-padded convolution over ``cat([x (B·D), shared (B), PE (B·D, broadcast)])`` + ELU.

    The weights are those of one ``nn.Conv2d`` over the concatenated channels; the forward pass
    splits them by input group. ``upsample=True``: ``x`` is nearest-upsampled ×2 first, and the
    output is returned reflect-padded by one pixel, as the next layer and the head read it; a
    layer without upsampling reads ``x`` padded that way.
    """

    def __init__(self, plane_channels: int, shared_channels: int, pe_channels: int, out_channels: int, upsample: bool = False):
        super().__init__()
        self.splits = (plane_channels, shared_channels, pe_channels)
        self.upsample = upsample
        self.conv = nn.Conv2d(sum(self.splits), out_channels, 3, padding=1, padding_mode="reflect")

    def forward(self, x: torch.Tensor | None, shared: torch.Tensor | None, pe: torch.Tensor) -> torch.Tensor:
        """pe: (B, D, Cpe); shared: (B, Cs, h, w) or None. Without upsampling: x (B·D, Cp, h+2, w+2)
        (padded) or None → (B·D, Cout, h, w). With: x (B·D, Cp, h/2, w/2) → (B·D, Cout, h+2, w+2)."""
        B, D, _ = pe.shape
        w_plane, w_shared, w_pe = torch.split(self.conv.weight, self.splits, dim=1)
        if w_pe.shape[1]:
            bias = pe.reshape(B * D, -1) @ w_pe.sum(dim=(2, 3)).t() + self.conv.bias  # (B·D, Cout)
        else:
            bias = self.conv.bias  # (Cout,), the same for every plane: the convolution adds it
        s = None if shared is None else F.conv2d(pad1(shared), w_shared)
        if self.upsample:
            return elu_(upsample_conv3x3(x, w_plane, bias, None if s is None else pad1(s)))
        if x is None:
            out = (bias.to(s.dtype).expand(B * D, -1).view(B, D, -1, 1, 1) + s[:, None]).flatten(0, 1)
            return elu_(out)
        out = F.conv2d(x, w_plane, bias if bias.dim() == 1 else None)
        if bias.dim() == 2:
            out.add_(bias.to(out.dtype)[:, :, None, None])
        if s is not None:
            out.view(B, D, *out.shape[1:]).add_(s[:, None])
        return elu_(out)


class MPIDecoder(nn.Module):
    """Decode an MPI at ``num_scales`` scales from depth-encoder features.

    ``forward(features, disparity (B,D))`` returns a list of ``MPI`` (scale s has stride 2^s).
    RGB = sigmoid, σ = softplus (≥ 0).
    """

    def __init__(
        self,
        encoder_channels: list[int],
        channels: tuple[int, ...] = (16, 32, 64, 128, 256),
        num_scales: int = 4,
        pe_freqs: int = 10,
        sigma_bias: float = 0.0,
        channels_last: bool = False,
        plane_chunk: int | None = None,
        checkpoint: bool = False,
    ):
        super().__init__()
        self.num_scales, self.pe_freqs = num_scales, pe_freqs
        self.channels_last, self.plane_chunk, self.checkpoint = channels_last, plane_chunk, checkpoint
        pe = 1 + 2 * pe_freqs
        self.up0 = nn.ModuleList()
        self.up1 = nn.ModuleList()
        for i in range(4, -1, -1):
            if i == 4:
                self.up0.append(PlaneConditionedConv(0, encoder_channels[4], pe, channels[4]))
            else:
                self.up0.append(PlaneConditionedConv(channels[i + 1], 0, 0, channels[i]))
            skip = encoder_channels[i - 1] if i > 0 else 0
            self.up1.append(PlaneConditionedConv(channels[i], skip, pe if i > 0 else 0, channels[i], upsample=True))
        self.heads = nn.ModuleList(
            nn.Conv2d(channels[s], 4, 3, padding=1, padding_mode="reflect") for s in range(num_scales)
        )
        for head in self.heads:
            nn.init.constant_(head.bias[3:], sigma_bias)

    def forward(self, features: list[torch.Tensor], disparity: torch.Tensor) -> list[MPI]:
        if self.channels_last:
            features = [f.contiguous(memory_format=torch.channels_last) for f in features]
        chunks = [self._decode_chunk(features, d) for d in disparity.split(self.plane_chunk or disparity.shape[1], dim=1)]
        mpis = []
        for raw in zip(*chunks):
            out = raw[0] if len(raw) == 1 else torch.cat(raw, dim=1)
            mpis.append(MPI(rgb=torch.sigmoid(out[:, :, :3]), sigma=F.softplus(out[:, :, 3:]), disparity=disparity))
        return mpis

    def _decode_chunk(self, features: list[torch.Tensor], disparity: torch.Tensor) -> list[torch.Tensor]:
        if self.checkpoint and torch.is_grad_enabled():
            return checkpointed(self._decode, disparity, *features, use_reentrant=False)
        return self._decode(disparity, *features)

    def _decode(self, disparity: torch.Tensor, *features: torch.Tensor) -> list[torch.Tensor]:
        """Raw head outputs (B, D, 4, h, w) per scale for planes at ``disparity`` (B, D)."""
        B, D = disparity.shape
        pe = positional_encoding(disparity, self.pe_freqs)  # (B, D, 21)
        no_pe = pe[..., :0]
        x = None
        raw = [None] * self.num_scales
        for k, i in enumerate(range(4, -1, -1)):
            x = self.up0[k](x, features[4] if i == 4 else None, pe if i == 4 else no_pe)
            x = self.up1[k](x, features[i - 1] if i > 0 else None, pe if i > 0 else no_pe)
            if i < self.num_scales:
                head = self.heads[i]
                out = F.conv2d(x, head.weight, head.bias).contiguous()  # x is padded
                raw[i] = out.view(B, D, 4, *out.shape[-2:])
        return raw
