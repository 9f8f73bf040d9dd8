"""eval.py configs and the runner: results files, predictions mode, a real checkpoint end to end."""

import json
import subprocess
import sys
from pathlib import Path

import lightning
import pytest
import torch
from eval_fakes import make_batch
from hydra import compose, initialize_config_dir

from mononerf.config import ConfigError
from mononerf.evaluation import io
from mononerf.evaluation.runner import evaluate, resolve_device

CONF = Path(__file__).resolve().parents[2] / "conf"


class ListDataModule:
    """Stands in for VideoDataModule: the test loader is a fixed list of batches."""

    def __init__(self, batches):
        self.batches = batches

    def setup(self, stage=None):
        pass

    def test_dataloader(self):
        return self.batches


def eval_config(tmp_path, *overrides):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        paths = [f"paths.root_dir={tmp_path}", f"paths.output_dir={tmp_path / 'out'}"]
        return compose("eval", overrides=[*paths, *overrides])


@pytest.mark.parametrize("task", ["depth", "pose", "nvs"])
def test_task_configs_compose(tmp_path, task):
    cfg = eval_config(tmp_path, f"task={task}", "data=re10k")
    assert cfg.task.name == task and cfg.task.data.task == task
    assert cfg.ckpt_path is None and cfg.export is False


def test_predictions_mode_writes_results(tmp_path):
    batches = [make_batch(["seqA", "seqB"], 1)]
    for seq, ids, depth in zip(batches[0]["sequence"], batches[0]["frame_ids"], batches[0]["depth"]):
        io.save_depth(tmp_path / "pred", seq, ids[0], 2 * depth[0])
    cfg = eval_config(tmp_path, "task=depth", f"predictions={tmp_path / 'pred'}")
    evaluate(cfg, datamodule=ListDataModule(batches))
    results = json.loads((tmp_path / "out" / "results.json").read_text())
    assert results["abs_rel"] < 1e-6 and results["baseline"]["abs_rel"] > 0.1
    assert results["n_samples"] == 2 and results["task"] == "depth" and results["checkpoint"] is None
    assert results["dataset"]["kind"] == "re10k" and results["config"]["task"]["depth_source"] == "rendered"
    assert "| abs_rel |" in (tmp_path / "out" / "results.md").read_text()


def test_exactly_one_source_of_predictions(tmp_path):
    with pytest.raises(ConfigError, match="exactly one"):
        evaluate(eval_config(tmp_path), datamodule=ListDataModule([]))
    with pytest.raises(ConfigError, match="predictions: no such folder: .*missing"):
        evaluate(eval_config(tmp_path, f"predictions={tmp_path / 'missing'}"), datamodule=ListDataModule([]))


@pytest.mark.parametrize(
    "task, override, message",
    [
        ("depth", "task.depth_source=stereo", "task.depth_source must be one of rendered, monocular; got 'stereo'"),
        ("depth", "task.min_depth=20", "task.min_depth/max_depth must satisfy 0 < min_depth < max_depth (metres); got 20/10.0"),
        ("depth", "task.max_depth=-1", "task.min_depth/max_depth must satisfy 0 < min_depth < max_depth (metres); got 0.1/-1"),
        ("depth", "task.median_scaling=maybe", "task.median_scaling must be one of true, false; got 'maybe'"),
        ("depth", "task.crop=[1,2]", "task.crop must be auto, null or [top, bottom, left, right] pixels"),
        ("depth", "task.crop=[10,5,0,8]", "task.crop must be auto, null or [top, bottom, left, right] pixels"),
        ("pose", "task.align=foo", "task.align must be one of sim3, se3, none; got 'foo'"),
        ("pose", "task.convention=foo", "task.convention must be one of centers, w2c_translation; got 'foo'"),
        ("pose", "task.max_plots=-1", "task.max_plots must be an integer >= 0, got -1"),
        ("nvs", "task.pose_scale=foo", "task.pose_scale must be one of predicted, depth, none; got 'foo'"),
        ("nvs", "task.lpips_net=foo", "task.lpips_net must be one of vgg, alex, null; got 'foo'"),
        ("depth", "data.eval_batch_size=0", "data.eval_batch_size must be an integer >= 1, got 0"),
        ("pose", "data.num_workers=-1", "data.num_workers must be an integer >= 0, got -1"),
        ("pose", "task.data.pose_clip_length=1", "data.pose_clip_length must be an integer >= 2, got 1"),
        ("depth", "limit_batches=0", "limit_batches must be an integer >= 1, got 0"),
    ],
)
def test_task_and_loader_options_are_checked_before_anything_is_loaded(tmp_path, task, override, message):
    cfg = eval_config(tmp_path, f"task={task}", "data=re10k", f"ckpt_path={tmp_path / 'not_read.ckpt'}", override)
    with pytest.raises(ConfigError) as err:  # not CheckpointError: the checkpoint is not opened yet
        evaluate(cfg, datamodule=ListDataModule([]))
    assert message in str(err.value) and "\n" not in str(err.value)


def test_no_image_with_gt_depth_in_range_is_an_error_not_nan(tmp_path):
    batches = [make_batch(["seqA", "seqB"], 1)]  # GT depth 0.5-8.5 m
    for seq, ids, depth in zip(batches[0]["sequence"], batches[0]["frame_ids"], batches[0]["depth"]):
        io.save_depth(tmp_path / "pred", seq, ids[0], depth[0])
    batches[0]["depth"] = batches[0]["depth"] * 1000  # as if millimetres were read as metres
    cfg = eval_config(tmp_path, "task=depth", f"predictions={tmp_path / 'pred'}")
    with pytest.raises(ConfigError, match=r"none of the 2 test images has GT depth in \(0.1, 10.0\) m .*data.depth_units"):
        evaluate(cfg, datamodule=ListDataModule(batches))
    assert not (tmp_path / "out" / "results.json").exists()


def test_eval_py_stops_with_one_line_naming_the_problem(tmp_path):
    garbage = tmp_path / "labeled.mat"
    garbage.write_text("not a MATLAB file")  # h5py's own error does not name the file
    cases = (
        ([f"ckpt_path={tmp_path / 'missing.ckpt'}"], f"CheckpointError: ckpt_path={tmp_path / 'missing.ckpt'}: no such checkpoint file"),
        ([f"predictions={tmp_path / 'none'}"], f"ConfigError: predictions: no such folder: {tmp_path / 'none'}"),
        (
            [f"predictions={tmp_path}", "data=nyu", f"data.root={garbage}"],
            f"DatasetFormatError: {garbage}: not an HDF5 file (expected the NYU labeled .mat (MATLAB v7.3) or a folder of PNG pairs)",
        ),
    )
    for overrides, line in cases:
        proc = subprocess.run(
            [sys.executable, "eval.py", f"paths.log_dir={tmp_path}", *overrides], cwd=CONF.parent, capture_output=True, text=True
        )
        assert proc.returncode != 0 and proc.stderr.strip().splitlines() == [line], proc.stderr[-2000:]
    runs = list((tmp_path / "eval").iterdir())  # each run folder records its config (.hydra/)
    assert runs and all((run / ".hydra" / "config.yaml").is_file() for run in runs)
    logs = "".join((run / "eval.log").read_text() for run in runs)  # and its log the reason it stopped
    assert all(logs.count(line) == 1 for _, line in cases)


@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory):
    from mononerf.lit.module import MonoNeRFModule

    torch.manual_seed(0)
    net = dict(num_planes=4, num_scales=1, depth_encoder=dict(width=0.5))
    module = MonoNeRFModule(net=net, loss={}, optimizer={"_target_": "torch.optim.Adam", "_partial_": True})
    path = tmp_path_factory.mktemp("ckpt") / "tiny.ckpt"
    checkpoint = {"state_dict": module.state_dict(), "hyper_parameters": dict(module.hparams)}
    torch.save({**checkpoint, "pytorch-lightning_version": lightning.__version__}, path)
    return path


def square_batch(frames, seed, size=64):
    """A one-clip batch at a size the backbones accept."""
    batch = make_batch(["seqA"], frames, seed=seed)
    batch["images"] = torch.nn.functional.interpolate(batch["images"][0], size=(size, size))[None]
    batch["K"] = torch.tensor([[50.0, 0, size / 2], [0, 50.0, size / 2], [0, 0, 1]]).expand(1, frames, 3, 3)
    return batch


@pytest.mark.parametrize(
    "task, frames, key",
    [
        ("nvs", 2, "psnr"),  # exercises every model entry point but predict_depth
        pytest.param("depth", 1, "abs_rel", marks=pytest.mark.slow),
        pytest.param("pose", 4, "ate_rmse", marks=pytest.mark.slow),
    ],
)
def test_real_checkpoint_end_to_end(tmp_path, tiny_checkpoint, no_lpips, task, frames, key):
    cfg = eval_config(tmp_path, f"task={task}", f"ckpt_path={tiny_checkpoint}", "export=true", "device=cpu")
    results = evaluate(cfg, datamodule=ListDataModule([square_batch(frames, 0)]))
    assert torch.isfinite(torch.tensor(results["metrics"][key])) and key in results["baseline"]
    assert any((tmp_path / "out" / "predictions").iterdir())


def test_unusable_checkpoints_stop_with_one_line_naming_them(tiny_checkpoint, tmp_path):
    from mononerf.lit.checkpoint_io import load_module

    def load_model(path, device):
        return load_module(path, device)[0].model

    junk = tmp_path / "junk.ckpt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match=r"ckpt_path=.*junk.ckpt: not a readable checkpoint"):
        load_model(str(junk), torch.device("cpu"))
    with pytest.raises(ValueError, match=r"ckpt_path=.*missing.ckpt: no such checkpoint file"):
        load_model(str(tmp_path / "missing.ckpt"), torch.device("cpu"))
    checkpoint = torch.load(tiny_checkpoint, weights_only=False)
    checkpoint["hyper_parameters"]["net"] = {**checkpoint["hyper_parameters"]["net"], "depth_encoder": {"width": 1.0}}
    other = tmp_path / "other_config.ckpt"
    torch.save(checkpoint, other)
    with pytest.raises(ValueError, match=r"other_config.ckpt: incompatible with this model code"):
        load_model(str(other), torch.device("cpu"))
    assert not load_model(str(tiny_checkpoint), torch.device("cpu")).training


def test_a_checkpoint_is_evaluated_at_the_resolution_it_was_trained_at(tmp_path):
    from mononerf.evaluation.runner import data_at_working_size

    trained = {"datamodule_hyper_parameters": {"image_size": [64, 96], "resize": "crop"}}
    cfg = eval_config(tmp_path, "data=re10k", "data.image_size=[128,128]")
    data = data_at_working_size(cfg, trained)
    assert list(data.image_size) == [64, 96] and data.resize == "squash"  # the resize mode is data.resize
    assert list(cfg.data.image_size) == [128, 128]  # the composed config is left as it was
    chosen = data_at_working_size(eval_config(tmp_path, "data=re10k", "image_size=[96,160]"), trained)
    assert list(chosen.image_size) == [96, 160]
    assert list(data_at_working_size(cfg, {}).image_size) == [128, 128]  # no size stored: data.image_size
    with pytest.raises(ConfigError, match=r"image_size must be \[H, W\] with positive multiples of 32.*\[60, 64\]"):
        data_at_working_size(eval_config(tmp_path, "image_size=[60,64]"), trained)


def test_results_record_the_resolution_evaluated_at(tmp_path, tiny_checkpoint, no_lpips):
    checkpoint = torch.load(tiny_checkpoint, weights_only=False)
    checkpoint["datamodule_hyper_parameters"] = {"image_size": [64, 64], "resize": "squash"}
    path = tmp_path / "sized.ckpt"
    torch.save(checkpoint, path)
    cfg = eval_config(tmp_path, "task=nvs", "data=re10k", f"ckpt_path={path}", "device=cpu")
    results = evaluate(cfg, datamodule=ListDataModule([square_batch(2, 0)]))
    assert results["meta"]["dataset"]["image_size"] == [64, 64]
    assert json.loads((tmp_path / "out" / "results.json").read_text())["dataset"]["image_size"] == [64, 64]


def test_devices_are_checked_against_the_machine():
    assert resolve_device("cpu") == torch.device("cpu")
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    for name in ("gpu", "meta", "cuda:x"):
        with pytest.raises(ConfigError, match=f"device={name}: must be auto, cpu, cuda or cuda:N"):
            resolve_device(name)
    count = torch.cuda.device_count() if torch.cuda.is_available() else 0
    with pytest.raises(ConfigError, match=f"device=cuda:{count}: " + ("no CUDA device" if count == 0 else "there are")):
        resolve_device(f"cuda:{count}")


@pytest.mark.parametrize("inside_hydra", [False, True])
def test_evaluation_after_training_runs_the_eval_config_on_the_training_data(tmp_path, monkeypatch, inside_hydra):
    """Each task of ``eval_tasks`` gets ``conf/eval.yaml`` with that task, the training run's data
    (its test split) and checkpoint, and a folder of its own; within the training application
    (Hydra initialised) or outside it."""
    from mononerf.evaluation import runner

    seen = []

    def evaluate(cfg):
        seen.append(cfg)
        Path(cfg.paths.output_dir).mkdir(parents=True)  # as evaluate's results do
        return {"metrics": {"abs_rel": 0.5}, "baseline": {}}

    monkeypatch.setattr(runner, "evaluate", evaluate)
    overrides = [f"paths.root_dir={tmp_path}", f"paths.output_dir={tmp_path / 'run'}", "data.root=/data/rooms",
                 "data.image_size=[32,48]", "eval_tasks=[depth,nvs]"]
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        train_cfg = compose("train", overrides=overrides)
        flat = runner.evaluate_after_training(train_cfg, "/ckpt/last.ckpt") if inside_hydra else None
    if not inside_hydra:
        flat = runner.evaluate_after_training(train_cfg, "/ckpt/last.ckpt")
    assert [cfg.task.name for cfg in seen] == ["depth", "nvs"] and flat == {"test/depth/abs_rel": 0.5, "test/nvs/abs_rel": 0.5}
    for cfg, task in zip(seen, ("depth", "nvs")):
        assert cfg.data == train_cfg.data and cfg.data.test_split == "test" and cfg.ckpt_path == "/ckpt/last.ckpt"
        assert cfg.paths.output_dir == str(tmp_path / "run" / "eval" / task)
        assert (cfg.image_size, cfg.predictions, cfg.export, cfg.device) == (None, None, False, "auto")
    assert (tmp_path / "run" / "eval" / "summary.md").is_file()
