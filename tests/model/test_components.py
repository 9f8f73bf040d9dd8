"""Model components against reference values computed independently of this code: monodepth2's pose
parameters, the disparity planes, the positional encoding, edge-aware smoothness, disp_to_depth,
inverse-depth consistency, the photometric error and the auto-mask."""

import torch
import torch.nn as nn
import torch.nn.functional as F
from kornia.geometry.linalg import inverse_transformation

from mononerf.geometry.planes import plane_disparities
from mononerf.geometry.poses import pose_from_axis_angle, relative_pose
from mononerf.losses.calibration import inverse_depth_consistency, min_reprojection
from mononerf.losses.distortion import weight_distortion
from mononerf.losses.smoothness import edge_aware_smoothness
from mononerf.models.depth_encoder import disparity_to_depth
from mononerf.models.layers import positional_encoding
from mononerf.models.mpi_decoder import PlaneConditionedConv


def test_axis_angle_pose_and_closed_form_inverse():
    T = pose_from_axis_angle(torch.tensor([[0.1, -0.2, 0.3]], dtype=torch.float64), torch.tensor([[0.5, -0.1, 0.2]], dtype=torch.float64))
    expected = torch.tensor(
        [[0.935755, -0.302933, -0.180540, 0.5], [0.283165, 0.950581, -0.127335, -0.1], [0.210192, 0.068031, 0.975290, 0.2], [0, 0, 0, 1]],
        dtype=torch.float64,
    )
    assert torch.allclose(T[0], expected, atol=1e-6)
    inverse = torch.tensor(
        [[0.935755, 0.283165, 0.210192, -0.481599], [-0.302933, 0.950581, 0.068031, 0.232918], [-0.180540, -0.127335, 0.975290, -0.117521], [0, 0, 0, 1]],
        dtype=torch.float64,
    )
    assert torch.allclose(inverse_transformation(T)[0], inverse, atol=1e-6)


def test_relative_pose_maps_source_points_to_target_points():
    c2w_s = pose_from_axis_angle(torch.tensor([[0.05, 0.2, -0.1]]), torch.tensor([[1.0, 2.0, 0.5]]))
    c2w_t = pose_from_axis_angle(torch.tensor([[-0.1, 0.1, 0.0]]), torch.tensor([[1.2, 1.9, 0.7]]))
    X_s = torch.tensor([0.3, -0.2, 2.0, 1.0])
    world = c2w_s[0] @ X_s
    X_t = inverse_transformation(c2w_t)[0] @ world
    assert torch.allclose(relative_pose(c2w_s, c2w_t)[0] @ X_s, X_t, atol=1e-5)


def test_plane_disparities():
    centres = plane_disparities(1, 32, near=0.2, far=20.0, stratified=False)[0]
    assert torch.allclose(centres[:3], torch.tensor([4.922656, 4.767969, 4.613281]), atol=1e-5)
    assert torch.allclose(centres[-1], torch.tensor(0.127344), atol=1e-5)
    torch.manual_seed(0)
    random = plane_disparities(4, 32, near=0.2, far=20.0, stratified=True)
    edges = torch.linspace(5.0, 0.05, 33)
    assert (random <= edges[:-1] + 1e-6).all() and (random >= edges[1:] - 1e-6).all()
    assert (random[:, 1:] < random[:, :-1]).all()  # near -> far


def test_positional_encoding():
    pe = positional_encoding(torch.tensor([0.5], dtype=torch.float64))[0]
    assert pe.shape == (21,)
    assert torch.allclose(pe[:7], torch.tensor([0.5, 0.479426, 0.877583, 0.841471, 0.540302, 0.909297, -0.416147], dtype=torch.float64), atol=1e-6)
    assert torch.allclose(pe[-2:], torch.tensor([-0.999208, -0.039791], dtype=torch.float64), atol=1e-6)


def test_edge_aware_smoothness():
    disp = torch.tensor([[1.0, 2, 3], [2, 4, 6], [3, 6, 9]]).view(1, 1, 3, 3)
    image = torch.zeros(1, 3, 3, 3)
    image[..., 2] = 1.0
    assert torch.allclose(edge_aware_smoothness(disp, image), torch.tensor(0.841970), atol=1e-5)


def test_disparity_to_depth():
    disp, depth = disparity_to_depth(torch.tensor(0.5), 0.1, 100.0)
    assert torch.allclose(disp, torch.tensor(5.005)) and torch.allclose(depth, torch.tensor(0.199800), atol=1e-6)
    disp, depth = disparity_to_depth(torch.tensor(0.5), 0.2, 20.0)
    assert torch.allclose(disp, torch.tensor(2.525)) and torch.allclose(depth, torch.tensor(0.396040), atol=1e-6)


def test_inverse_depth_consistency():
    value = inverse_depth_consistency(torch.tensor([1.0, 2.0, 4.0]), torch.tensor([1.1, 1.9, 4.4]))
    assert torch.allclose(value, torch.tensor(0.046651), atol=1e-6)


def test_normalised_inverse_depth_consistency_ignores_the_common_scale():
    mono, rendered = torch.rand(2, 1, 4, 5) + 0.5, torch.rand(2, 1, 4, 5) + 0.5
    value = inverse_depth_consistency(mono, rendered, normalise=True)
    per_image = (1 / mono - 1 / rendered).abs().mean((1, 2, 3)) / (1 / mono).mean((1, 2, 3))
    assert torch.allclose(value, per_image.mean())
    assert torch.allclose(inverse_depth_consistency(3 * mono, 3 * rendered, normalise=True), value)
    # the plain L1 shrinks with the scene's disparities: it rewards moving everything far away
    assert torch.allclose(inverse_depth_consistency(3 * mono, 3 * rendered), inverse_depth_consistency(mono, rendered) / 3)


def test_weight_distortion_is_the_pairwise_sum_and_smallest_on_one_plane():
    torch.manual_seed(0)
    D = 6
    w = torch.rand(2, D, 1, 3, 4, dtype=torch.float64)
    w = w / w.sum(1, keepdim=True)
    t = (torch.arange(D, dtype=torch.float64) + 0.5) / D
    pairs = (w[:, :, None] * w[:, None] * (t[:, None] - t[None]).abs().view(1, D, D, 1, 1, 1)).sum((1, 2))
    expected = (pairs + w.square().sum(1) / (3 * D)).mean()
    assert torch.allclose(weight_distortion(w), expected)
    one = torch.zeros(1, D, 1, 1, 1, dtype=torch.float64)
    one[0, 2] = 1.0
    neighbours, apart = torch.zeros_like(one), torch.zeros_like(one)
    neighbours[0, 2:4], apart[0, [0, 5]] = 0.5, 0.5
    assert torch.allclose(weight_distortion(one), torch.tensor(1 / (3 * D), dtype=torch.float64))
    assert weight_distortion(one) < weight_distortion(neighbours) < weight_distortion(apart)


def test_monodepth2_photometric_error():
    from mononerf.losses.photometric import dssim_map, photometric_error

    x = (torch.arange(16, dtype=torch.float64) / 15).reshape(1, 1, 4, 4)
    y = x**2
    assert torch.allclose(dssim_map(x, y, 3, box=True).mean(), torch.tensor(0.124581, dtype=torch.float64), atol=1e-6)
    assert torch.allclose(photometric_error(x, y).mean(), torch.tensor(0.129228, dtype=torch.float64), atol=1e-6)


def test_reprojection_ignores_targets_that_do_not_see_the_pixel():
    from mononerf.losses.calibration import reprojection

    B, H, W = 1, 32, 48
    source = torch.full((B, 3, H, W), 0.5)
    targets = torch.stack([source, torch.zeros_like(source)], 1)  # the same grey view, and a black one
    K = torch.tensor([[[40.0, 0, (W - 1) / 2], [0, 40.0, (H - 1) / 2], [0, 0, 1]]])
    depth = torch.full((B, 1, H, W), 2.0)
    T = torch.eye(4).repeat(B, 2, 1, 1)
    T[:, :, 0, 3] = 1.0  # both targets moved sideways: 20 of the 48 source columns fall outside them
    loss, selection = reprojection(source, targets, depth, T, K)
    seen = selection[0, 0]
    assert 0.5 < seen.mean() < 0.65
    # where seen, the grey target fits (the black one is seen too but never the minimum); pixels no
    # target sees are out of the mean: compared with the zeros sampled outside they would add ~0.5 each
    assert loss < 0.05
    black, _ = reprojection(source, targets[:, 1:], depth, T[:, 1:], K)
    assert 0.45 < black < 0.55  # a target that sees the pixels but does not fit counts in full


def test_automask_minimum():
    # rows: 2 pixels, columns: 2 targets -> (B=1, M=2, H=1, W=2)
    reproj = torch.tensor([[0.30, 0.20], [0.10, 0.50]]).t().reshape(1, 2, 1, 2)
    identity = torch.tensor([[0.25, 0.40], [0.05, 0.60]]).t().reshape(1, 2, 1, 2)
    best, selection = min_reprojection(reproj, identity)
    assert torch.allclose(best.flatten(), torch.tensor([0.20, 0.05]), atol=1e-4)
    assert selection.flatten().tolist() == [1.0, 0.0]
    assert torch.allclose(best.mean(), torch.tensor(0.125), atol=1e-4)


def test_plane_conditioned_conv_equals_concatenated_conv():
    torch.manual_seed(0)
    B, D, Cp, Cs, Cpe, h, w = 2, 3, 4, 5, 21, 6, 7
    layer = PlaneConditionedConv(Cp, Cs, Cpe, 8).double()
    x = torch.randn(B * D, Cp, h, w, dtype=torch.float64)
    shared = torch.randn(B, Cs, h, w, dtype=torch.float64)
    pe = torch.randn(B, D, Cpe, dtype=torch.float64)
    naive_in = torch.cat(
        [x, shared.repeat_interleave(D, 0), pe.reshape(B * D, Cpe, 1, 1).expand(-1, -1, h, w)], dim=1
    )
    naive = F.elu(layer.conv(naive_in))  # nn.Conv2d with padding_mode="reflect"
    assert isinstance(layer.conv, nn.Conv2d) and layer.conv.padding_mode == "reflect"
    padded = F.pad(x, (1, 1, 1, 1), mode="reflect")  # a layer without upsampling reads its input padded
    assert torch.allclose(layer(padded, shared, pe), naive, atol=1e-10)


def test_depth_encoder_batchnorm_uses_pytorch_momentum():
    """torchvision builds MnasNet with BatchNorm momentum 0.0003, which leaves the eval-mode
    statistics near their initial values for thousands of steps; the depth encoder resets it."""
    import torchvision

    from mononerf.models.depth_encoder import BN_MOMENTUM, DepthEncoder

    stock = [m.momentum for m in torchvision.models.mnasnet0_5().modules() if isinstance(m, torch.nn.BatchNorm2d)]
    assert stock and max(stock) < 1e-3  # what is being corrected
    ours = [m.momentum for m in DepthEncoder(width=0.5).modules() if isinstance(m, torch.nn.BatchNorm2d)]
    assert len(ours) > 40 and set(ours) == {BN_MOMENTUM} and BN_MOMENTUM == 0.1
    built = DepthEncoder(width=0.5)  # its constructor runs the backbone once to read the channels
    norms = [m for m in built.modules() if isinstance(m, torch.nn.BatchNorm2d)]
    assert built.training and all(m.num_batches_tracked == 0 and (m.running_var == 1).all() for m in norms)


def test_encoders_run_in_float32_and_the_mpi_decoder_in_bf16_under_autocast():
    """In bf16 the encoders' gradients were far from float32's (docs/benchmarks.md), so they opt out."""
    from mononerf.models.depth_encoder import MnasNetBackbone
    from mononerf.models.mpi_decoder import MPIDecoder
    from mononerf.models.pose_encoder import PoseEncoder

    torch.manual_seed(0)
    image, other = torch.rand(2, 3, 64, 64), torch.rand(2, 3, 64, 64)
    backbone, pose = MnasNetBackbone(width=0.5).eval(), PoseEncoder(depth=18).eval()
    decoder = MPIDecoder(backbone.channels, channels=(8, 8, 8, 8, 8), num_scales=1)
    with torch.no_grad():
        features, T = backbone(image), pose(image, other)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            features_bf16, T_bf16 = backbone(image), pose(image, other)
            mpi = decoder(features_bf16, torch.tensor([[2.0, 1.0, 0.5]]).expand(2, 3))[0]
    for ours, ref in zip(features_bf16, features):
        assert ours.dtype == torch.float32 and torch.equal(ours, ref)
    assert T_bf16.dtype == torch.float32 and torch.equal(T_bf16, T)
    assert mpi.rgb.dtype == torch.bfloat16


def test_the_monocular_disparity_and_depth_are_float32_under_autocast():
    from mononerf.models.depth_encoder import DepthEncoder

    encoder = DepthEncoder(width=0.5, num_scales=2).eval()
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        out = encoder(torch.rand(1, 3, 64, 64))
    assert {t.dtype for t in out["disp"] + out["depth"]} == {torch.float32}


def test_pose_encoder_sees_the_earlier_frame_first_with_time_order():
    from mononerf.models.pose_encoder import PoseEncoder

    torch.manual_seed(0)
    ordered = PoseEncoder(depth=18, output_scale=1.0, time_order=True).eval()
    a, b = torch.rand(2, 3, 64, 64), torch.rand(2, 3, 64, 64)
    with torch.no_grad():
        forward, backward = ordered.pose(a, b), ordered.pose(b, a)
        assert not torch.allclose(forward, inverse_transformation(backward), atol=1e-3)  # the network is not symmetric
        T = ordered(a, b, torch.tensor([False, True]))
        torch.testing.assert_close(T[0], forward[0])
        torch.testing.assert_close(T[1], inverse_transformation(backward)[1])  # pose of [b, a], inverted
        source_first = PoseEncoder(depth=18, output_scale=1.0, time_order=False).eval()
        source_first.load_state_dict(ordered.state_dict())
        torch.testing.assert_close(source_first(a, b, True), forward)  # the order is ignored


def test_automask_keeps_pixels_won_by_any_warped_target():
    # 4 pixels (B=1, M=2, H=1, W=4), won by warped target 0, warped target 1, identity 0, identity 1
    reproj = torch.tensor([[0.10, 0.40, 0.30, 0.50], [0.30, 0.20, 0.40, 0.60]]).reshape(1, 2, 1, 4)
    identity = torch.tensor([[0.20, 0.50, 0.05, 0.70], [0.25, 0.30, 0.60, 0.15]]).reshape(1, 2, 1, 4)
    torch.manual_seed(0)
    best, selection = min_reprojection(reproj, identity)
    assert torch.allclose(best.flatten(), torch.tensor([0.10, 0.20, 0.05, 0.15]), atol=1e-4)
    assert selection.flatten().tolist() == [1.0, 1.0, 0.0, 0.0]
    single, selection = min_reprojection(reproj[:, :1], identity[:, :1])  # one target: index 1 is the warped one
    assert torch.allclose(single.flatten(), torch.tensor([0.10, 0.40, 0.05, 0.50]), atol=1e-4)
    assert selection.flatten().tolist() == [1.0, 1.0, 0.0, 1.0]
