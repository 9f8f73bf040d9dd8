"""Eigen depth metrics: reference values, protocol order, Metric state reduction."""

import pytest
import torch

from mononerf.metrics.depth import METRIC_NAMES, NYU_EIGEN_CROP, DepthMetrics, depth_errors, resize_to


def t(values):
    return torch.tensor(values, dtype=torch.float64)


def check(errors, expected):
    for name, value in expected.items():
        assert errors[name].item() == pytest.approx(value, rel=1e-5, abs=1e-6), name


GT = t([1, 2, 3, 4, 5])
PRED = t([1.1, 1.9, 3.3, 3.6, 5.5])


def test_unscaled_reference_values():
    errors = depth_errors(PRED, GT, median_scaling=False)
    check(errors, dict(abs_rel=0.09, sq_rel=0.027, rmse=0.322490, rmse_log=0.090536, log10=0.038442))
    check(errors, dict(a1=1.0, a2=1.0, a3=1.0, ratio=1.0))


@pytest.mark.parametrize("factor, ratio", [(1.0, 0.909091), (2.0, 0.454545)])
def test_median_scaling_reference_values_and_scale_invariance(factor, ratio):
    errors = depth_errors(PRED * factor, GT)
    check(errors, dict(ratio=ratio, abs_rel=0.063636, sq_rel=0.033884, rmse=0.347363))
    check(errors, dict(rmse_log=0.111141, log10=0.030164))


def test_delta_thresholds():
    errors = depth_errors(t([1.2, 1.3, 1.7, 2.5]), t([1, 1, 1, 1]), median_scaling=False)
    check(errors, dict(a1=0.25, a2=0.5, a3=0.75, abs_rel=0.675, sq_rel=0.7175, rmse=0.847054))
    check(errors, dict(rmse_log=0.552999, log10=0.205378))


def test_mask_is_applied_before_median_scaling():
    errors = depth_errors(t([0.6, 2.2, 8, 20]), t([0.5, 2, 9, 12]), min_depth=1e-3, max_depth=10)
    # median over the 3 valid pixels (2 / 2.2), not over all 4 ((2 + 9) / 2 / ((2.2 + 8) / 2)).
    check(errors, dict(ratio=2 / 2.2, abs_rel=0.094276, sq_rel=0.111876, rmse=0.997587))
    check(errors, dict(rmse_log=0.132891, log10=0.043445))


def test_prediction_is_clamped_after_scaling():
    errors = depth_errors(t([1, 2, 30]), t([1, 2, 3]), max_depth=10)  # ratio 1, 30 -> 10
    check(errors, dict(ratio=1.0, abs_rel=(7 / 3) / 3, rmse=(49 / 3) ** 0.5))


def test_eigen_crop_and_no_valid_pixels():
    gt = torch.full((480, 640), 2.0)
    pred = torch.full((480, 640), 50.0)
    top, bottom, left, right = NYU_EIGEN_CROP
    pred[top:bottom, left:right] = 2.0
    errors = depth_errors(pred, gt, median_scaling=False, crop=NYU_EIGEN_CROP)
    assert errors["abs_rel"].item() == 0.0
    assert depth_errors(pred, torch.zeros_like(gt)) is None


def test_resize_interpolates_disparity():
    depth = torch.tensor([[[[1.0, 4.0]]]])
    half = resize_to(depth, (1, 1))
    assert half.item() == pytest.approx(1 / ((1 + 0.25) / 2))  # harmonic, not arithmetic, mean
    assert torch.allclose(resize_to(torch.full((2, 1, 4, 6), 3.0), (9, 13)), torch.tensor(3.0))
    assert resize_to(depth, (1, 2)) is depth


def _batch(seed, n):
    g = torch.Generator().manual_seed(seed)
    gt = torch.rand(n, 1, 12, 16, generator=g) * 9 + 0.5
    gt[:, :, :2] = 0  # invalid rows
    pred = gt * (0.5 + torch.rand(n, 1, 1, 1, generator=g)) * (1 + 0.2 * torch.rand(n, 1, 12, 16, generator=g))
    return pred, gt


def test_metric_averages_per_image_and_two_updates_equal_one():
    pred_a, gt_a = _batch(0, 3)
    pred_b, gt_b = _batch(1, 2)
    split, joint = DepthMetrics(), DepthMetrics()
    split.update(pred_a, gt_a)
    split.update(pred_b, gt_b)
    joint.update(torch.cat([pred_a, pred_b]), torch.cat([gt_a, gt_b]))
    out_split, out_joint = split.compute(), joint.compute()
    for name in out_joint:
        assert torch.allclose(out_split[name], out_joint[name], rtol=1e-12), name

    per_image = [depth_errors(p, g) for p, g in zip(torch.cat([pred_a, pred_b]), torch.cat([gt_a, gt_b]))]
    for name in METRIC_NAMES:
        assert out_joint[name].item() == pytest.approx(sum(e[name].item() for e in per_image) / 5, rel=1e-12)
    ratios = torch.stack([e["ratio"] for e in per_image])
    assert out_joint["ratio_median"].item() == pytest.approx(ratios.median().item(), rel=1e-12)  # odd count
    assert out_joint["n_images"].item() == 5


def test_metric_merge_matches_single_process_and_counts_skipped():
    pred_a, gt_a = _batch(2, 2)
    pred_b, gt_b = _batch(3, 2)
    gt_b[1] = 0
    rank0, rank1, single = DepthMetrics(), DepthMetrics(), DepthMetrics()
    rank0.update(pred_a, gt_a)
    rank1.update(pred_b, gt_b)
    rank0.merge_state(rank1)
    single.update(torch.cat([pred_a, pred_b]), torch.cat([gt_a, gt_b]))
    merged, expected = rank0.compute(), single.compute()
    for name in expected:
        assert torch.allclose(merged[name], expected[name], rtol=1e-12), name
    assert expected["n_skipped"].item() == 1 and expected["n_images"].item() == 3


def test_metric_without_median_scaling_reports_unit_ratio():
    pred, gt = _batch(4, 2)
    out = DepthMetrics(median_scaling=False).forward(pred, gt)
    assert out["ratio_median"].item() == 1.0 and out["ratio_rel_std"].item() == 0.0


def test_median_of_an_even_count_is_the_mean_of_the_middle_two():
    from mononerf.metrics.depth import median

    assert median(torch.tensor([4.0, 1.0, 3.0, 2.0])).item() == 2.5
    gt = torch.tensor([[1.0, 2.0], [3.0, 4.0]], dtype=torch.float64)
    assert depth_errors(torch.ones_like(gt), gt)["ratio"].item() == 2.5
