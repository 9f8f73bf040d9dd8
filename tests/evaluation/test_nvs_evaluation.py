"""NVS protocol: copy-source baseline, translation scaling modes, PNG export / predictions, grid."""

import math

import pytest
import torch
from eval_fakes import StubModel, make_batch

from mononerf.evaluation import io
from mononerf.evaluation.nvs import NVSEvaluation, split_pairs


def batches():
    return [make_batch(["seqA", "seqB"], 2, seed=0), make_batch(["seqC"], 2, seed=7)]


def run(evaluation):
    for batch in batches():
        evaluation.update(batch)
    return evaluation.finish()


def test_split_pairs_uses_gt_relative_pose():
    batch = make_batch(["a"], 2)
    batch["source_index"] = torch.tensor([1])
    pair = split_pairs(batch)
    c2w = batch["c2w"][0]
    assert torch.equal(pair["source"], batch["images"][:, 1]) and pair["target_ids"] == ["000000"]
    assert torch.allclose(pair["T_s2t"][0], torch.linalg.inv(c2w[0]) @ c2w[1], atol=1e-5)


def test_copy_model_scores_like_the_copy_baseline(no_lpips, tmp_path):
    grid = tmp_path / "grid.png"
    evaluation = NVSEvaluation(StubModel(), pose_scale="none", grid_path=str(grid), grid_items=2)
    metrics, baseline = run(evaluation)
    for name in ("psnr", "ssim"):
        assert metrics[name].item() == pytest.approx(baseline[name].item(), rel=1e-6)
    assert metrics["lpips"] is None and evaluation.meta() == {"lpips_weights": None}
    assert io.load_image(grid).shape == (3, 2 * (16 + 2) + 2, 4 * (20 + 2) + 2)  # 2 pairs x 4 panels


@pytest.mark.parametrize("mode, expected", [("none", 1.0), ("depth", 0.5)])
def test_translation_scale_modes(no_lpips, mode, expected):
    batch = make_batch(["a", "b"], 2)
    batch["depth"] = torch.full_like(batch["depth"], 4.0)  # rendered depth 2 -> model = 0.5 x data units
    model = StubModel(depth=2.0)
    evaluation = NVSEvaluation(model, pose_scale=mode)
    evaluation.update(batch)
    gt = split_pairs(batch)["T_s2t"]
    used = model.rendered_poses[-1]
    assert torch.allclose(used[:, :3, 3], expected * gt[:, :3, 3], atol=1e-6)
    assert torch.equal(used[:, :3, :3], gt[:, :3, :3])
    assert evaluation.finish()[0]["pose_scale_median"].item() == pytest.approx(expected)


def test_predicted_translation_norm_sets_the_scale(no_lpips):
    batch = make_batch(["a"], 2)
    model = StubModel(translation=(0.0, 0.3, -0.4))  # |t_pred| = 0.5
    NVSEvaluation(model).update(batch)
    assert model.rendered_poses[-1][0, :3, 3].norm().item() == pytest.approx(0.5, rel=1e-5)


def test_exported_gt_targets_score_perfectly_and_round_trip(no_lpips, tmp_path):
    for batch in batches():
        pair = split_pairs(batch)
        for image, seq, frame in zip(pair["target"], batch["sequence"], pair["target_ids"]):
            io.save_image(io.image_path(tmp_path / "gt", seq, frame), image)
    metrics, baseline = run(NVSEvaluation(predictions=str(tmp_path / "gt")))
    assert math.isinf(metrics["psnr"].item()) and metrics["ssim"].item() == pytest.approx(1.0, abs=1e-6)
    assert baseline["psnr"].item() < 20

    model_metrics, _ = run(NVSEvaluation(StubModel(), export=str(tmp_path / "model"), pose_scale="none"))
    file_metrics, _ = run(NVSEvaluation(predictions=str(tmp_path / "model")))
    assert file_metrics["psnr"].item() == pytest.approx(model_metrics["psnr"].item(), rel=1e-6)


def test_export_refuses_two_sources_for_one_target(no_lpips, tmp_path):
    evaluation = NVSEvaluation(StubModel(), export=str(tmp_path), pose_scale="none")
    evaluation.update(make_batch(["a"], 2))
    with pytest.raises(ValueError, match="written twice"):
        evaluation.update(make_batch(["a"], 2, seed=1))
