"""The decoder's ELU (mononerf/native/elu.cpp through ``layers.elu_``) against ATen's."""

import pytest
import torch
import torch.nn.functional as F

from mononerf import native
from mononerf.models.layers import elu_

if not native.load():
    pytest.skip("the C++ CPU operators could not be built here", allow_module_level=True)

SPECIAL = [0.0, -0.0, 1e-30, -1e-30, 1e-8, -1e-8, -1e-4, -0.3465, -0.3466, -1.0, -86.9, -87.0, -87.1, -1e4]


def inputs() -> torch.Tensor:
    return torch.cat([torch.linspace(-100.0, 10.0, 1_000_003), -torch.logspace(-38, 1, 100_000), torch.tensor(SPECIAL)])


def test_native_elu_matches_aten_within_two_ulp():
    x = inputs()
    expected = F.elu(x.double()).float()  # expm1 in float64, rounded once
    got = torch.ops.mononerf_nn.elu_(x.clone())
    torch.testing.assert_close(got, expected, rtol=2.4e-7, atol=0.0)


def test_native_elu_of_bfloat16_rounds_as_aten():
    """bfloat16 is computed in float32 and rounded to nearest, as ATen does: the same bfloat16
    values, but where the two float32 results straddle a rounding boundary (1 ulp of bfloat16)."""
    x = inputs().bfloat16()
    got = torch.ops.mononerf_nn.elu_(x.clone())
    ulps = (got.view(torch.int16).int() - F.elu(x).view(torch.int16).int()).abs()
    assert ulps.max() <= 1 and (ulps > 0).float().mean() < 1e-4


@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
def test_native_elu_of_special_values(dtype):
    special = torch.tensor([float("nan"), float("inf"), -float("inf"), -0.0], dtype=dtype)
    out = torch.ops.mononerf_nn.elu_(special.clone())
    assert out[0].isnan() and out[1] == float("inf") and out[2] == -1.0
    assert torch.signbit(out[3])  # −0 stays −0, as in ATen


@pytest.mark.parametrize("grad_format", [torch.contiguous_format, torch.channels_last, "expanded"])
@pytest.mark.parametrize("memory_format", [torch.contiguous_format, torch.channels_last])
@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
def test_elu_in_place_with_its_gradient(memory_format, grad_format, dtype):
    """A 3×5×7×9 tensor (945 elements: not a whole number of vectors) in either layout, its
    gradient in either layout or expanded (a sum's)."""
    base = torch.randn(3, 5, 7, 9).mul(3).to(dtype=dtype, memory_format=memory_format).requires_grad_()
    if grad_format == "expanded":
        grad = torch.tensor(0.7, dtype=dtype).expand(3, 5, 7, 9)
    else:
        grad = torch.randn(3, 5, 7, 9).to(dtype).contiguous(memory_format=grad_format)
    ours_in = base * 1.0  # a non-leaf, as a convolution's output
    ours = elu_(ours_in)
    assert ours.data_ptr() == ours_in.data_ptr()  # in place
    (g_ours,) = torch.autograd.grad(ours, base, grad)
    reference = F.elu(base * 1.0, inplace=True)  # ATen's in-place ELU: its gradient from the output, too
    (g_ref,) = torch.autograd.grad(reference, base, grad)
    # float32: within 2 ulp; bfloat16: within its 1 ulp (8-bit significand) of ATen's
    tolerance = {"rtol": 2.4e-7, "atol": 1e-7} if dtype == torch.float32 else {"rtol": 7.9e-3, "atol": 1e-7}
    torch.testing.assert_close(ours, reference, **{**tolerance, "atol": 0.0})
    torch.testing.assert_close(g_ours, g_ref, **tolerance)


def test_elu_of_other_tensors_goes_through_aten():
    x = torch.randn(4, 6, 8)
    strided, expected = x.clone()[:, ::2], x.clone()[:, ::2]  # neither contiguous nor channels-last
    F.elu(expected, inplace=True)
    assert torch.equal(elu_(strided), expected) and torch.equal(strided, expected)
    half = x.half()  # float16: no native path
    assert torch.equal(elu_(half.clone()), F.elu(half))


def test_native_elu_rejects_other_tensors_with_a_clear_error():
    with pytest.raises(RuntimeError, match="expects a dense float32 or bfloat16 CPU tensor, got Double"):
        torch.ops.mononerf_nn.elu_(torch.zeros(3, dtype=torch.float64))
