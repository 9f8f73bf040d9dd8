"""The optimised decoder, renderer and loss paths against straightforward references (float64)."""

import pytest
import torch
import torch.nn.functional as F

from mononerf.models.layers import conv2x2, upsample, upsample_conv3x3, weight_grad_2x2
from mononerf.models.mpi_decoder import MPIDecoder, PlaneConditionedConv

ENCODER_CHANNELS = [16, 24, 40, 96, 320]


def _reference_conv(layer: PlaneConditionedConv, x, shared, pe) -> torch.Tensor:
    """ELU of the layer's ``nn.Conv2d`` over the explicit concatenation of its inputs."""
    B, D, Cpe = pe.shape
    parts = []
    if x is not None:
        parts.append(upsample(x) if layer.upsample else x)
    size = parts[0].shape[-2:] if parts else shared.shape[-2:]
    if shared is not None:
        parts.append(shared.repeat_interleave(D, 0))
    parts.append(pe.reshape(B * D, Cpe, 1, 1).expand(-1, -1, *size))
    return F.elu(layer.conv(torch.cat(parts, dim=1)))


def _reference_decode(decoder: MPIDecoder, features, disparity) -> list[torch.Tensor]:
    """Raw head outputs (B, D, 4, h, w) per scale, layer by layer with explicit upsampling."""
    from mononerf.models.layers import positional_encoding

    B, D = disparity.shape
    pe = positional_encoding(disparity, decoder.pe_freqs)
    no_pe = pe[..., :0]
    x, raw = None, []
    for k, i in enumerate(range(4, -1, -1)):
        x = _reference_conv(decoder.up0[k], x, features[4] if i == 4 else None, pe if i == 4 else no_pe)
        x = _reference_conv(decoder.up1[k], x, features[i - 1] if i > 0 else None, pe if i > 0 else no_pe)
        if i < decoder.num_scales:
            raw.insert(0, decoder.heads[i](x).view(B, D, 4, *x.shape[-2:]))
    return raw


@pytest.mark.parametrize("channels_last", [False, True])
@pytest.mark.parametrize("size", [(1, 1), (2, 3), (5, 4)])
def test_upsample_conv_equals_padded_conv_of_upsampled(size, channels_last):
    torch.manual_seed(0)
    B, D = 2, 3
    x = torch.randn(B * D, 3, *size, dtype=torch.float64, requires_grad=True)
    weight = torch.randn(5, 3, 3, 3, dtype=torch.float64, requires_grad=True)
    bias = torch.randn(B * D, 5, dtype=torch.float64, requires_grad=True)
    shared = torch.randn(B, 5, 2 * size[0], 2 * size[1], dtype=torch.float64, requires_grad=True)
    inputs = (x, weight, bias, shared)

    def reference(x, weight, bias, shared):
        out = F.conv2d(F.pad(upsample(x), (1, 1, 1, 1), mode="reflect"), weight)
        out = out + bias[:, :, None, None] + shared.repeat_interleave(D, 0)
        return F.pad(out, (1, 1, 1, 1), mode="reflect")

    def fast(x, weight, bias, shared):
        if channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        return upsample_conv3x3(x, weight, bias, F.pad(shared, (1, 1, 1, 1), mode="reflect"))

    got = fast(*inputs)
    if min(size) > 1:  # a 1×1 input is contiguous in both layouts
        assert got.is_contiguous(memory_format=torch.channels_last if channels_last else torch.contiguous_format)
    assert torch.allclose(got, reference(*inputs), atol=1e-12)
    grad_out = torch.randn_like(got)
    expected = torch.autograd.grad(reference(*inputs), inputs, grad_out)
    for g, e in zip(torch.autograd.grad(got, inputs, grad_out), expected):
        assert torch.allclose(g, e, atol=1e-10)


@pytest.mark.parametrize("chunk_bytes", [1, 2**13, 2**24])  # 1, 2 (and a last 1), all 5 images at a time
def test_weight_grad_2x2_equals_convolution_backward(chunk_bytes):
    torch.manual_seed(0)
    x = torch.randn(5, 3, 7, 6, dtype=torch.float64).contiguous(memory_format=torch.channels_last)
    weight = torch.randn(4, 3, 2, 2, dtype=torch.float64)
    grad = torch.randn(5, 4, 6, 5, dtype=torch.float64).contiguous(memory_format=torch.channels_last)
    mask = [False, True, False]
    expected = torch.ops.aten.convolution_backward(grad, x, weight, None, [1, 1], [0, 0], [1, 1], False, [0, 0], 1, mask)[1]
    assert torch.allclose(weight_grad_2x2(x, grad, chunk_bytes), expected, atol=1e-12)


@pytest.mark.parametrize("bias", [True, False])
def test_conv2x2_values_and_gradients_equal_conv2d(bias):
    torch.manual_seed(0)
    x = torch.randn(3, 4, 6, 5, dtype=torch.float64).contiguous(memory_format=torch.channels_last).requires_grad_()
    weight = torch.randn(8, 4, 2, 2, dtype=torch.float64, requires_grad=True)
    bias = torch.randn(8, dtype=torch.float64, requires_grad=True) if bias else None
    got, expected = conv2x2(x, weight, bias), F.conv2d(x, weight, bias)
    assert type(got.grad_fn).__name__ == "_Conv2x2Backward"  # the matrix-product weight gradient
    assert type(conv2x2(x.contiguous(), weight, bias).grad_fn).__name__ == "ConvolutionBackward0"  # NCHW: F.conv2d
    assert torch.allclose(got, expected, atol=1e-12)
    inputs = (x, weight) if bias is None else (x, weight, bias)
    grad_out = torch.randn_like(expected)
    for g, e in zip(torch.autograd.grad(got, inputs, grad_out), torch.autograd.grad(expected, inputs, grad_out)):
        assert torch.allclose(g, e, atol=1e-11)
    assert torch.autograd.gradcheck(conv2x2, (x, weight, bias))


def _features(batch: int, height: int, width: int) -> list[torch.Tensor]:
    return [
        torch.randn(batch, c, height // 2 ** (s + 1), width // 2 ** (s + 1), dtype=torch.float64, requires_grad=True)
        for s, c in enumerate(ENCODER_CHANNELS)
    ]


@pytest.mark.parametrize(
    "options",
    [{}, {"channels_last": True}, {"plane_chunk": 2}, {"plane_chunk": 2, "checkpoint": True}, {"plane_chunk": 3, "channels_last": True, "checkpoint": True}],
)
def test_decoder_matches_reference_values_and_gradients(options):
    torch.manual_seed(0)
    decoder = MPIDecoder(ENCODER_CHANNELS, channels=(4, 6, 8, 10, 12), num_scales=4, **options).double()
    features = _features(2, 64, 96)
    disparity = torch.sort(torch.rand(2, 5, dtype=torch.float64) * 5, dim=1, descending=True).values
    mpis = decoder(features, disparity)
    reference = _reference_decode(decoder, features, disparity)
    grads_out = [torch.randn_like(r) for r in reference]
    outputs = []
    for mpi, ref in zip(mpis, reference):
        assert torch.allclose(mpi.rgb, torch.sigmoid(ref[:, :, :3]), atol=1e-10)
        assert torch.allclose(mpi.sigma, F.softplus(ref[:, :, 3:]), atol=1e-10)
        outputs.append(torch.cat([mpi.rgb, mpi.sigma], dim=2))
    params = [*features, *decoder.parameters()]
    got = torch.autograd.grad(outputs, params, grads_out)
    expected_outputs = [torch.cat([torch.sigmoid(r[:, :, :3]), F.softplus(r[:, :, 3:])], dim=2) for r in reference]
    expected = torch.autograd.grad(expected_outputs, params, grads_out)
    for g, e in zip(got, expected):
        assert torch.allclose(g, e, atol=1e-9)


@pytest.mark.parametrize("window", [3, 7])
def test_dssim_map_equals_kornia_ssim_loss(window):
    from kornia.losses import ssim_loss

    from mononerf.losses.photometric import dssim_map

    torch.manual_seed(0)
    pred, target = (torch.rand(3, 3, 20, 27, dtype=torch.float64, requires_grad=True) for _ in range(2))
    reference = ssim_loss(pred, target, window_size=window, reduction="none").mean(1, keepdim=True)
    got = dssim_map(pred, target, window)
    assert got.shape == (3, 1, 20, 27) and torch.allclose(got, reference, atol=1e-12)
    grad_out = torch.randn_like(reference)
    expected = torch.autograd.grad(reference, (pred, target), grad_out)
    for g, e in zip(torch.autograd.grad(got, (pred, target), grad_out), expected):
        assert torch.allclose(g, e, atol=1e-12)
