"""Plane homography and ray–plane geometry against an independently computed
reference (and the two common wrong formulas)."""

import math

import pytest
import torch
from kornia.geometry.linalg import inverse_transformation

from mononerf.geometry.homography import plane_homography_t2s, target_ray_plane_factors
from mononerf.geometry.intrinsics import grid_sample_normalisation, invert_intrinsics

K = torch.tensor([[192.0, 0, 192], [0, 192, 128], [0, 0, 1]], dtype=torch.float64)


def _reference_pose() -> torch.Tensor:
    a = math.radians(5.0)
    T = torch.eye(4, dtype=torch.float64)
    T[:3, :3] = torch.tensor([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
    T[:3, 3] = torch.tensor([0.1, -0.05, 0.2])
    return T


def _apply(H: torch.Tensor, xy) -> torch.Tensor:
    p = H @ torch.tensor([xy[0], xy[1], 1.0], dtype=H.dtype)
    return p[:2] / p[2]


def test_reference_target_pixel_maps_to_source_pixel():
    H = plane_homography_t2s(K[None], K[None], _reference_pose()[None], torch.tensor([[0.5]], dtype=torch.float64))[0, 0]
    assert torch.allclose(_apply(H, (100.0, 80.0)), torch.tensor([58.744054, 77.279149], dtype=torch.float64), atol=1e-5)
    H_norm = H / H[2, 2]
    expected = torch.tensor([[1.30176, 0, -68.4985], [0.066315, 1.214444, -22.648882], [0.000499, 0, 1]], dtype=torch.float64)
    assert torch.allclose(H_norm, expected, rtol=1e-4, atol=1e-5)


def test_reference_grid_sample_coordinates():
    xy = torch.tensor([58.744054, 77.279149, 1.0], dtype=torch.float64)
    grid = (grid_sample_normalisation(256, 384, xy) @ xy)[:2]
    assert torch.allclose(grid, torch.tensor([-0.691437, -0.392350], dtype=torch.float64), atol=1e-6)


def test_renderer_samples_the_source_where_the_reference_says():
    """The renderer's own sampling coordinates (not the homography matrices): target pixel
    (100, 80) of plane d = 0.5 samples the 256 x 384 source at grid (−0.691437, −0.392350)."""
    from mononerf.rendering.mpi import source_grid_parts

    d = torch.tensor([[0.5]], dtype=torch.float64)
    _, denom, _ = target_ray_plane_factors(K[None], _reference_pose()[None], d, 256, 384)
    u, v = source_grid_parts(K[None], K[None], _reference_pose()[None], denom, 256, 384)
    pixel = 80 * 384 + 100
    grid = u[0, pixel] + 0.5 * v[0, pixel]
    assert torch.allclose(grid, torch.tensor([-0.691437, -0.392350], dtype=torch.float64), atol=1e-6)


def test_reference_rejects_the_two_wrong_formulas():
    T_t2s = inverse_transformation(_reference_pose())
    R, t = T_t2s[:3, :3], T_t2s[:3, 3:]
    n = torch.tensor([[0.0, 0.0, 1.0]], dtype=torch.float64)
    wrong_fronto_target = K @ (R + t @ n * 0.5) @ invert_intrinsics(K)
    wrong_sign = K @ (R - t @ n * 0.5) @ invert_intrinsics(K)
    ours = plane_homography_t2s(K[None], K[None], _reference_pose()[None], torch.tensor([[0.5]], dtype=torch.float64))[0, 0]
    assert torch.allclose(_apply(wrong_fronto_target, (100.0, 80.0)), torch.tensor([55.28042, 77.20368], dtype=torch.float64), atol=1e-4)
    assert torch.allclose(_apply(wrong_sign, (100.0, 80.0)), torch.tensor([97.052152, 78.113842], dtype=torch.float64), atol=1e-4)
    for wrong in (wrong_fronto_target, wrong_sign):
        assert (_apply(wrong, (100.0, 80.0)) - _apply(ours, (100.0, 80.0))).norm() > 1.0


def test_ray_plane_intersection_matches_the_reference_point():
    """The reference target pixel meets the plane at X_s = (−1.388083, −0.528342, 2.0)."""
    T = _reference_pose()
    numer, denom, ray_norm = target_ray_plane_factors(K[None], T[None], torch.tensor([[0.5]], dtype=torch.float64), 256, 384)
    zt = numer[0, 0] / denom[0, 80 * 384 + 100]
    X_t = zt * (invert_intrinsics(K) @ torch.tensor([100.0, 80.0, 1.0], dtype=torch.float64))
    X_s = inverse_transformation(T)[:3, :3] @ X_t + inverse_transformation(T)[:3, 3]
    assert torch.allclose(X_s, torch.tensor([-1.388083, -0.528342, 2.0], dtype=torch.float64), atol=1e-5)
    assert ray_norm.shape == (1, 256 * 384)


@pytest.mark.parametrize("batch,planes", [(1, 1), (3, 5)])
def test_identity_pose_gives_identity_homography(batch, planes):
    Kb = K[None].expand(batch, 3, 3)
    T = torch.eye(4, dtype=torch.float64)[None].expand(batch, 4, 4)
    H = plane_homography_t2s(Kb, Kb, T, torch.rand(batch, planes, dtype=torch.float64) + 0.1)
    assert H.shape == (batch, planes, 3, 3)
    assert torch.allclose(H, torch.eye(3, dtype=torch.float64).expand_as(H), atol=1e-12)


def test_homography_gradcheck():
    T = _reference_pose()[None].requires_grad_(True)
    d = torch.tensor([[0.5, 0.25]], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda T, d: plane_homography_t2s(K[None], K[None], T, d), (T, d))
