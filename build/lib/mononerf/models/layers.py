"""Small building blocks shared by the decoders."""

import torch
import torch.nn as nn
import torch.nn.functional as F


class ConvBlock(nn.Module):
    """3×3 convolution with reflection padding followed by ELU."""

    def __init__(self, in_channels: int, out_channels: int):
        super().__init__()
        self.conv = nn.Conv2d(in_channels, out_channels, 3, padding=1, padding_mode="reflect")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.elu(conv3x3(x, self.conv.weight, self.conv.bias), inplace=True)


def pad1(x: torch.Tensor, mode: str = "reflect") -> torch.Tensor:
    """One-pixel border padding in ``x``'s dtype (autocast would pad in float32)."""
    with torch.autocast(x.device.type, enabled=False):
        return F.pad(x, (1, 1, 1, 1), mode=mode)


def conv3x3(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None = None) -> torch.Tensor:
    """3×3 convolution with reflection padding (``nn.Conv2d(padding_mode="reflect")``)."""
    return F.conv2d(pad1(x), weight, bias)


def _phase_taps(w: torch.Tensor, dim: int, phase_dim: int) -> torch.Tensor:
    """Fold the 3 taps along ``dim`` into the 2-tap kernels of the odd and the even upsampled phase,
    stacked along a new ``phase_dim``.

    After nearest ×2 upsampling, output row 2i+1 sees input rows (i, i, i+1) and row 2i sees
    (i−1, i, i): taps (w0+w1, w2) and (w0, w1+w2) on two adjacent input rows.
    """
    t0, t1, t2 = w.unbind(dim)
    odd, even = torch.stack([t0 + t1, t2], dim), torch.stack([t0, t1 + t2], dim)
    return torch.stack([odd, even], phase_dim)


def _phase_pairs(phases: torch.Tensor, image: torch.Tensor):
    """Matching views of the phase-major maps (N, 4C, P, Q) and the image (N, C, 2P−2, 2Q−2).

    Image pixel (2i+a, 2j+b) is phase (1−a, 1−b) at position (i+a, j+b). Yields
    ``(phase map, used part of it, image part)`` per phase.
    """
    P, Q = phases.shape[-2:]
    grouped = phases.unflatten(1, (2, 2, -1))  # (N, row phase, column phase, C, P, Q)
    pixels = image.unflatten(2, (P - 1, 2)).unflatten(4, (Q - 1, 2))  # (N, C, i, a, j, b)
    for a in (0, 1):
        for b in (0, 1):
            phase = grouped[:, 1 - a, 1 - b]
            yield phase, phase[..., a : a + P - 1, b : b + Q - 1], pixels[:, :, :, a, :, b]


def _memory_format(x: torch.Tensor) -> torch.memory_format:
    channels_last = x.is_contiguous(memory_format=torch.channels_last) and not x.is_contiguous()
    return torch.channels_last if channels_last else torch.contiguous_format


class _InterleavePhases(torch.autograd.Function):
    """Phase-major 2×2-convolution outputs (N, 4C, P, Q) → upsampled image (N, C, 2P−2, 2Q−2).

    One strided copy each way, in the input's memory format (a pixel shuffle and a crop would
    cost three passes in the backward and return NCHW gradients to channels-last convolutions).
    """

    @staticmethod
    def forward(ctx, phases: torch.Tensor) -> torch.Tensor:
        N, C4, P, Q = phases.shape
        ctx.memory_format = _memory_format(phases)
        image = torch.empty(
            N, C4 // 4, 2 * P - 2, 2 * Q - 2, dtype=phases.dtype, device=phases.device, memory_format=ctx.memory_format
        )
        for _, used, pixels in _phase_pairs(phases, image):
            pixels.copy_(used)
        return image

    @staticmethod
    def backward(ctx, grad_image: torch.Tensor) -> torch.Tensor:
        N, C, H, W = grad_image.shape
        grad = torch.empty(
            N, 4 * C, H // 2 + 1, W // 2 + 1, dtype=grad_image.dtype, device=grad_image.device, memory_format=ctx.memory_format
        )
        P, Q = grad.shape[-2:]
        for k, (phase, used, pixels) in enumerate(_phase_pairs(grad, grad_image)):
            a, b = divmod(k, 2)
            used.copy_(pixels)
            phase[..., (1 - a) * (P - 1), :] = 0  # the row and column that no image pixel reads
            phase[..., :, (1 - b) * (Q - 1)] = 0
        return grad


def upsample_conv3x3(x: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """``conv3x3(upsample(x), weight)`` without forming the upsampled tensor.

    Reflection padding of a nearest-upsampled image is replicate padding of the image, so every
    output pixel is a 2×2 convolution of the replicate-padded input with one of four phase
    kernels: one convolution with the four kernels and an interleave give the result with 4/9
    of the multiply-adds.
    """
    out_channels, in_channels = weight.shape[:2]
    rows = _phase_taps(weight, 2, 0)  # (row phase, O, I, 2, 3)
    kernels = _phase_taps(rows, 4, 1).reshape(4 * out_channels, in_channels, 2, 2)  # phase-major
    return _InterleavePhases.apply(F.conv2d(pad1(x, "replicate"), kernels))


def upsample(x: torch.Tensor) -> torch.Tensor:
    """Nearest-neighbour ×2 upsampling."""
    return F.interpolate(x, scale_factor=2, mode="nearest")


def positional_encoding(x: torch.Tensor, num_freqs: int = 10) -> torch.Tensor:
    """NeRF encoding ``[x, sin(x), cos(x), sin(2x), cos(2x), …, sin(2^{L−1}x), cos(2^{L−1}x)]``.

    Args:
        x: (…,) scalars (plane disparities).
    Returns:
        (…, 1 + 2L).
    """
    freqs = 2.0 ** torch.arange(num_freqs, device=x.device, dtype=x.dtype)
    angles = x[..., None] * freqs
    pairs = torch.stack([torch.sin(angles), torch.cos(angles)], dim=-1).flatten(-2)
    return torch.cat([x[..., None], pairs], dim=-1)
