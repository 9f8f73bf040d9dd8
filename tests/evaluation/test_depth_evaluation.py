"""Depth protocol: baseline, export / predictions round trip, perfect scores from exported GT."""

import pytest
import torch
from eval_fakes import StubModel, make_batch

from mononerf.evaluation import io
from mononerf.evaluation.depth import DepthEvaluation
from mononerf.metrics.depth import METRIC_NAMES


def batches():
    return [make_batch(["seqA", "seqB"], 1, seed=0), make_batch(["seqC"], 1, seed=5, depth_hw=(12, 18))]


def run(evaluation):
    for batch in batches():
        evaluation.update(batch)
    return evaluation.finish()


@pytest.mark.parametrize("source", ["rendered", "monocular"])
def test_constant_model_scores_like_the_constant_baseline(source):
    metrics, baseline = run(DepthEvaluation(StubModel(), depth_source=source))
    for name in METRIC_NAMES:
        assert metrics[name].item() == pytest.approx(baseline[name].item(), rel=1e-9), name
    assert metrics["n_images"].item() == 3
    assert metrics["ratio_median"].item() != pytest.approx(1.0)  # constant 2 is median-scaled to each GT


def test_rendered_depth_records_how_the_planes_share_the_weight():
    rendered = DepthEvaluation(StubModel(), depth_source="rendered")
    run(rendered)
    assert rendered.meta() == {"plane_weights": [1.0]}  # the stub's single opaque plane
    monocular = DepthEvaluation(StubModel(), depth_source="monocular")
    run(monocular)
    assert monocular.meta() == {}


def test_exported_gt_times_two_scores_perfectly(tmp_path):
    for batch in batches():
        for seq, ids, depth in zip(batch["sequence"], batch["frame_ids"], batch["depth"]):
            io.save_depth(tmp_path, seq, ids[0], 2 * depth[0])
    metrics, baseline = run(DepthEvaluation(predictions=str(tmp_path)))
    assert metrics["abs_rel"].item() < 1e-6 and metrics["rmse"].item() < 1e-5
    assert metrics["a1"].item() == 1.0
    assert metrics["ratio_median"].item() == pytest.approx(0.5)
    assert baseline["abs_rel"].item() > 0.1


def test_export_round_trip_reproduces_model_metrics(tmp_path):
    model_metrics, _ = run(DepthEvaluation(StubModel(depth=3.0), export=str(tmp_path)))
    saved = io.load_depth(tmp_path, "seqC", "000000")
    assert saved.shape == (1, 1, 12, 18)  # written at GT resolution
    file_metrics, _ = run(DepthEvaluation(predictions=str(tmp_path)))
    for name in METRIC_NAMES:
        assert file_metrics[name].item() == pytest.approx(model_metrics[name].item(), rel=1e-6), name


def test_nyu_crop_auto_and_argument_checks(tmp_path):
    assert DepthEvaluation(StubModel(), crop="auto", dataset_kind="nyu").metrics.crop == (45, 471, 41, 601)
    assert DepthEvaluation(StubModel(), crop="auto", dataset_kind="scannet").metrics.crop is None
    with pytest.raises(ValueError):
        DepthEvaluation(StubModel(), predictions=str(tmp_path))
    with pytest.raises(ValueError):
        DepthEvaluation(StubModel(), depth_source="both")
    with pytest.raises(io.PredictionError, match="no depth prediction for seq"):
        run(DepthEvaluation(predictions=str(tmp_path)))
    with pytest.raises(ValueError, match=r"seq.*: the NYU Eigen crop is defined on the 480x640 frame, the GT depth is 24x30"):
        run(DepthEvaluation(StubModel(), crop="auto", dataset_kind="nyu"))


def test_without_median_scaling_the_prediction_is_scored_as_it_is():
    batch = make_batch(["seqA"], 1)
    batch["depth"] = torch.full_like(batch["depth"], 4.0)
    for scaling, abs_rel in ((False, 0.5), (True, 0.0)):  # the stub predicts 2 everywhere
        evaluation = DepthEvaluation(StubModel(depth=2.0), median_scaling=scaling)
        evaluation.update(batch)
        metrics, _ = evaluation.finish()
        assert metrics["abs_rel"].item() == pytest.approx(abs_rel)
        assert metrics["ratio_median"].item() == (2.0 if scaling else 1.0)


def test_gt_mostly_out_of_range_is_reported_and_warned_about(caplog):
    """GT in the wrong units (here: most pixels beyond max_depth) would silently score the rest."""
    batch = make_batch(["seqA"], 1)  # GT (24, 30), its first two rows 0 (invalid)
    batch["depth"][..., 2:, :] = 40.0
    batch["depth"][..., 2:, :6] = 4.0  # 6 of 30 columns in range
    evaluation = DepthEvaluation(StubModel())
    evaluation.update(batch)
    with caplog.at_level("WARNING", logger="mononerf.evaluation.depth"):
        metrics, _ = evaluation.finish()
    assert metrics["gt_in_range"].item() == pytest.approx(0.2)
    assert "only 20% of the GT depth pixels lie in (0.1, 10.0) m (task.min_depth, task.max_depth)" in caplog.text
    caplog.clear()
    evaluation = DepthEvaluation(StubModel())
    evaluation.update(make_batch(["seqA"], 1))
    with caplog.at_level("WARNING", logger="mononerf.evaluation.depth"):
        assert evaluation.finish()[0]["gt_in_range"].item() > 0.8 and "GT depth pixels" not in caplog.text
