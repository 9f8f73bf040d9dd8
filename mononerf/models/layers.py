"""Small building blocks shared by the decoders."""

import torch
import torch.nn as nn
import torch.nn.functional as F

from mononerf import native


class ConvBlock(nn.Module):
    """3×3 convolution with reflection padding followed by ELU."""

    def __init__(self, in_channels: int, out_channels: int):
        super().__init__()
        self.conv = nn.Conv2d(in_channels, out_channels, 3, padding=1, padding_mode="reflect")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return elu_(conv3x3(x, self.conv.weight, self.conv.bias))


class _NativeELU(torch.autograd.Function):
    """In-place ELU through ``mononerf_nn::elu_``; the gradient from the output, as ATen's elu_."""

    @staticmethod
    def forward(ctx, x):
        torch.ops.mononerf_nn.elu_(x)
        ctx.mark_dirty(x)
        ctx.save_for_backward(x)
        return x

    @staticmethod
    def backward(ctx, grad):
        (y,) = ctx.saved_tensors
        return torch.ops.aten.elu_backward(grad, 1.0, 1.0, 1.0, True, y)


NATIVE_ELU_DTYPES = (torch.float32, torch.bfloat16)


def elu_(x: torch.Tensor) -> torch.Tensor:
    """``F.elu(x, inplace=True)``. Contiguous or channels-last float32 or bfloat16 (bf16 autocast)
    CPU tensors go through mononerf/native/elu.cpp (with ATen's expm1 the ELUs were about 40 % of the
    decoder's forward pass on an AVX-512 AMD Zen 4 CPU, two thirds of it in bf16 on a Zen 5); every
    other tensor, or without the native build, through ATen."""
    dense = x.is_contiguous() or x.is_contiguous(memory_format=torch.channels_last)
    if x.device.type == "cpu" and x.dtype in NATIVE_ELU_DTYPES and dense and native.load():
        return _NativeELU.apply(x) if x.requires_grad and torch.is_grad_enabled() else torch.ops.mononerf_nn.elu_(x)
    return F.elu(x, inplace=True)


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


def _pixel_view(image: torch.Tensor) -> torch.Tensor:
    """(N, C, 2P, 2Q) → (N, C, P, 2, Q, 2): pixel (2k+a, 2l+b) at ``[:, :, k, a, l, b]``."""
    P, Q = image.shape[-2] // 2, image.shape[-1] // 2
    return image.unflatten(2, (P, 2)).unflatten(4, (Q, 2))


def _phase_view(phases: torch.Tensor) -> torch.Tensor:
    """Phase-major (N, 4C, P, Q) → (N, C, P, 2, Q, 2), indexed like ``_pixel_view``: phase (a, b) at (k, l)."""
    return phases.unflatten(1, (2, 2, -1)).permute(0, 3, 4, 1, 5, 2)


def _memory_format(x: torch.Tensor) -> torch.memory_format:
    channels_last = x.is_contiguous(memory_format=torch.channels_last) and not x.is_contiguous()
    return torch.channels_last if channels_last else torch.contiguous_format


def _sum_over_planes(x: torch.Tensor, images: int) -> torch.Tensor:
    """(images·D, C, H, W) → (images, C, H, W), summing each image's D planes.

    Reduced in the memory order: summing the outer dimension of a channels-last tensor as laid
    out logically is 20× slower on the CPU.
    """
    if _memory_format(x) is torch.channels_last:
        return x.permute(0, 2, 3, 1).unflatten(0, (images, -1)).sum(1).permute(0, 3, 1, 2)
    return x.unflatten(0, (images, -1)).sum(1)


class _InterleavePhases(torch.autograd.Function):
    """Phase-major 2×2-convolution outputs (N, 4C, P, Q), plus ``bias`` (N, C) and ``shared``
    (B, C, 2P, 2Q) (one term per image, added to each of its N/B planes), either None → the
    upsampled image, reflect-padded by one pixel, (N, C, 2P, 2Q).

    Padded pixel (2k+a, 2l+b) is phase (a, b) at (k, l): the interleave is one strided copy, in
    the input's memory format. The padding is where the image reads no phase (row 0 of phases
    (0, ·), row P−1 of phases (1, ·), likewise the columns); it is overwritten with its
    reflection. A pixel shuffle and a pad after it would cost two more passes each way, and an
    in-place skip add outside an autograd Function a copy of the whole gradient.
    """

    @staticmethod
    def forward(ctx, phases: torch.Tensor, bias: torch.Tensor | None, shared: torch.Tensor | None) -> torch.Tensor:
        N, C4, P, Q = phases.shape
        ctx.memory_format, ctx.images = _memory_format(phases), None if shared is None else shared.shape[0]
        image = torch.empty(
            N, C4 // 4, 2 * P, 2 * Q, dtype=phases.dtype, device=phases.device, memory_format=ctx.memory_format
        )
        _pixel_view(image).copy_(_phase_view(phases))
        if bias is not None:
            image.add_(bias[:, :, None, None])
        if shared is not None:
            image.unflatten(0, (ctx.images, -1)).add_(shared[:, None])
        image[..., 0, :], image[..., -1, :] = image[..., 2, :], image[..., -3, :]
        image[..., :, 0], image[..., :, -1] = image[..., :, 2], image[..., :, -3]
        return image

    @staticmethod
    def backward(ctx, grad_image: torch.Tensor):
        N, C, H, W = grad_image.shape
        grad_bias = grad_image.sum((2, 3)) if ctx.needs_input_grad[1] else None
        grad_shared = _sum_over_planes(grad_image, ctx.images) if ctx.needs_input_grad[2] else None
        grad = torch.empty(
            N, 4 * C, H // 2, W // 2, dtype=grad_image.dtype, device=grad_image.device, memory_format=ctx.memory_format
        )
        _phase_view(grad).copy_(_pixel_view(grad_image))
        phases = grad.unflatten(1, (2, 2, -1))  # (N, row phase, column phase, C, P, Q)
        for border, reflection, phase in ((0, 1, 0), (-1, -2, 1)):  # padded row 0 is row 2, row −1 is row −3
            phases[:, phase, :, :, reflection].add_(phases[:, phase, :, :, border])
            phases[:, phase, :, :, border] = 0
            phases[:, :, phase, ..., reflection].add_(phases[:, :, phase, ..., border])
            phases[:, :, phase, ..., border] = 0
        return grad, grad_bias, grad_shared


class _Conv2x2(torch.autograd.Function):
    """``F.conv2d(x, weight, bias)`` of a channels-last CPU ``x`` with 2×2 kernels, its weight
    gradient one matrix product (``weight_grad_2x2``); the input gradient is oneDNN's."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None) -> torch.Tensor:
        ctx.save_for_backward(x, weight)
        return F.conv2d(x, weight, bias)

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        x, weight = ctx.saved_tensors
        grad = grad.contiguous(memory_format=torch.channels_last)
        need_x, need_weight, need_bias = ctx.needs_input_grad
        grad_x = None
        if need_x:
            output_mask = [True, False, False]
            grad_x = torch.ops.aten.convolution_backward(grad, x, weight, None, [1, 1], [0, 0], [1, 1], False, [0, 0], 1, output_mask)[0]
        grad_weight = weight_grad_2x2(x, grad) if need_weight else None
        grad_bias = grad.sum((0, 2, 3)) if need_bias else None  # False where bias is None
        return grad_x, grad_weight, grad_bias


def weight_grad_2x2(x: torch.Tensor, grad: torch.Tensor, chunk_bytes: int = 2**24) -> torch.Tensor:
    """Weight gradient (O, I, 2, 2) of an unpadded 2×2 convolution of channels-last ``x`` (N, I, H, W)
    with output gradient ``grad`` (N, O, H−1, W−1).

    The four shifted windows of ``x``, concatenated along the channels, are a (pixels, 4·I) matrix
    whose product with the (pixels, O) gradient is the weight gradient; it is formed for as many
    images at a time as fit in ``chunk_bytes``. oneDNN computes this gradient for the decoder's
    phase convolutions (4–256 input channels over 64 planes) 1.4–2× slower on the 2-core AMD
    benchmark CPU (docs/benchmarks.md).
    """
    N, in_channels = x.shape[:2]
    out_channels, rows, cols = grad.shape[1:]
    pixels, taps = x.permute(0, 2, 3, 1), grad.permute(0, 2, 3, 1)  # (N, H, W, I), (N, H−1, W−1, O)
    step = max(1, chunk_bytes // (rows * cols * 4 * in_channels * x.element_size()))
    out = None
    for start in range(0, N, step):
        window = pixels[start : start + step]
        shifted = torch.cat([window[:, i : i + rows, j : j + cols] for i in (0, 1) for j in (0, 1)], dim=3)
        product = taps[start : start + step].reshape(-1, out_channels).t() @ shifted.view(-1, 4 * in_channels)
        out = product if out is None else out.add_(product)  # not addmm_, which the FLOP counter misses
    return out.view(out_channels, 2, 2, in_channels).permute(0, 3, 1, 2).contiguous()


def conv2x2(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None = None) -> torch.Tensor:
    """``F.conv2d(x, weight, bias)`` for 2×2 kernels: through ``_Conv2x2`` where ``x`` is a
    channels-last float32 / float64 CPU tensor of ``weight``'s dtype and autocast is off, else as it is."""
    fast = (
        x.device.type == "cpu"
        and x.dtype in (torch.float32, torch.float64)
        and x.dtype == weight.dtype
        and _memory_format(x) is torch.channels_last
        and not torch.is_autocast_enabled("cpu")
    )
    return _Conv2x2.apply(x, weight, bias) if fast else F.conv2d(x, weight, bias)


def upsample_conv3x3(
    x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None = None, shared: torch.Tensor | None = None
) -> torch.Tensor:
    """``pad1(conv3x3(upsample(x), weight) + bias + shared)`` without forming the upsampled tensor.

    x: (N, I, h, w); weight: (O, I, 3, 3); bias: (O,) (the same for every plane), (N, O) or
    None; shared: (B, O, 2h+2, 2w+2), reflect-padded, added to each of the N/B planes of an
    image, or None. Returns the reflect-padded (N, O, 2h+2, 2w+2).

    Reflection padding of a nearest-upsampled image is replicate padding of the image, so every
    output pixel is a 2×2 convolution of the replicate-padded input with one of four phase
    kernels: one convolution with the four kernels and an interleave give the result with 4/9
    of the multiply-adds.
    """
    out_channels, in_channels = weight.shape[:2]
    rows = _phase_taps(weight, 2, 0)  # (row phase, O, I, 2, 3)
    kernels = _phase_taps(rows, 4, 1).reshape(4 * out_channels, in_channels, 2, 2)  # phase-major
    per_plane = bias is not None and bias.dim() == 2
    phases = conv2x2(pad1(x, "replicate"), kernels, None if bias is None or per_plane else bias.repeat(4))
    plane_bias = bias.to(phases.dtype) if per_plane else None
    shared = shared.to(phases.dtype) if shared is not None else None
    return _InterleavePhases.apply(phases, plane_bias, shared)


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
