"""Impossible or inconsistent config values stop at start-up with one line naming the key."""

from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from mononerf.config import ConfigError, validate

CONF = Path(__file__).resolve().parents[1] / "conf"


def train_config(data_root: Path, *overrides: str):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose("train", overrides=[f"data.root={data_root}", *overrides])


@pytest.mark.parametrize(
    "override, message",
    [
        ("model.num_planes=1", "model.num_planes must be an integer >= 2, got 1"),
        ("model.min_depth=20", "model.min_depth/max_depth must satisfy 0 < min_depth < max_depth, got 20.0/20.0"),
        ("model.min_depth=-1", "model.min_depth/max_depth must satisfy 0 < min_depth < max_depth, got -1.0/20.0"),
        ("model.num_scales=5", "model.num_scales must be in 1..4, got 5"),
        ("model.max_bad_steps=0", "model.max_bad_steps must be an integer >= 1, got 0"),
        ("data.image_size=[100,128]", "data.image_size must be [H, W] with positive multiples of 32"),
        ("data.image_size=[32,64]", "multiples of 32 (the backbone stride), at least 64, got [32, 64]"),
        ("data.ratio=0", "data.ratio must be in (0, 1], got 0"),
        ("data.ratio=half", "data.ratio must be in (0, 1], got half"),
        ("data.image_size=64", "data.image_size must be [H, W] with positive multiples of 32 (the backbone stride), at least 64, got 64"),
        ("data.image_size=[64.5,64]", "got [64.5, 64]"),
        ("data.ratio=1.5", "data.ratio must be in (0, 1], got 1.5"),
        ("data.interval=0", "data.interval must be an integer >= 1, got 0"),
        ("data.clip_length=1", "data.clip_length must be an integer >= 2, got 1"),
        ("data.batch_size=0", "data.batch_size must be an integer >= 1, got 0"),
        ("data.num_workers=-1", "data.num_workers must be an integer >= 0, got -1"),
        ("model.num_planes=abc", "model.num_planes must be an integer >= 2, got abc"),
        ("model.num_planes=2.5", "model.num_planes must be an integer >= 2, got 2.5"),
        ("model.min_valid_planes=17", "model.min_valid_planes must be in 1..16, got 17"),
        ("model.min_valid_planes=0", "model.min_valid_planes must be in 1..16, got 0"),
        ("model.mpi_decoder.plane_chunk=0", "model.mpi_decoder.plane_chunk must be an integer >= 1, got 0"),
        ("loss.ssim_window=4", "loss.ssim_window must be an odd integer >= 3, got 4"),
        ("callbacks.image_grid.every_n_steps=0", "callbacks.image_grid.every_n_steps must be an integer >= 1, got 0"),
        ("callbacks.checkpoint.every_n_train_steps=-1", "callbacks.checkpoint.every_n_train_steps must be an integer >= 0"),
        ("model.depth_encoder.width=0.6", "model.depth_encoder.width must be one of 0.5, 0.75, 1.0, 1.3, got 0.6"),
        ("model.pose_encoder.depth=19", "model.pose_encoder.depth must be one of 18, 34, 50, got 19"),
        ("loss.l1=abc", "loss.l1 must be a number >= 0, got abc"),
        ("loss.smooth=-0.1", "loss.smooth must be a number >= 0, got -0.1"),
        ("loss.scale_decay=0", "loss.scale_decay must be a positive number, got 0"),
        ("loss.automask=abc", "loss.automask must be true or false, got abc"),
        ("loss.consist_grad=bogus", "loss.consist_grad must be one of ('scale', 'both'), got 'bogus'"),
        ("optim.optimizer.lr=-1e-3", "optim.optimizer: ValueError: Invalid learning rate: -0.001"),
        ("optim.scheduler.milestones=4", "optim.scheduler: TypeError: 'int' object is not iterable"),
        ("optim.scheduler.gamma=abc", "optim.scheduler: TypeError: unsupported operand type(s) for ** or pow(): 'str' and 'int'"),
    ],
)
def test_bad_values_name_the_key(tmp_path, override, message):
    with pytest.raises(ConfigError) as err:
        validate(train_config(tmp_path, override))
    assert message in str(err.value) and "\n" not in str(err.value)


def test_missing_data_root(tmp_path):
    with pytest.raises(ConfigError, match=r"data.root does not exist or is not a folder: .*nowhere"):
        validate(train_config(tmp_path / "nowhere"))


def test_shards_cannot_be_evaluated_after_training(tmp_path):
    with pytest.raises(ConfigError, match=r"eval_tasks needs a dataset folder.*data=shards"):
        validate(train_config(tmp_path, "data=shards", f"data.root={tmp_path}", "eval_tasks=[depth]"))
    validate(train_config(tmp_path, "data=shards", f"data.root={tmp_path}", "eval_tasks=[]"))


def test_defaults_pass(tmp_path):
    validate(train_config(tmp_path))


@pytest.mark.parametrize("trainer", ["gpu", "ddp"])
def test_a_gpu_trainer_without_a_gpu_is_refused(tmp_path, monkeypatch, trainer):
    monkeypatch.setattr("torch.cuda.is_available", lambda: False)
    with pytest.raises(ConfigError, match=r"trainer.accelerator=gpu .* torch sees no CUDA GPU here: add trainer=cpu"):
        validate(train_config(tmp_path, f"trainer={trainer}"))
    with pytest.raises(ConfigError, match="torch sees no CUDA GPU"):
        validate(train_config(tmp_path, "experiment=paper_re10k"))
    validate(train_config(tmp_path, "experiment=paper_re10k", "trainer=cpu"))


def test_fp16_with_the_fused_optimizer_and_clipping_is_refused(tmp_path):
    """fp16's gradient scaler and a fused optimizer's own unscaling cannot be combined with clipping."""
    with pytest.raises(ConfigError, match=r"trainer.precision=16-mixed with gradient clipping.*optim.optimizer.fused=false"):
        validate(train_config(tmp_path, "trainer.precision=16-mixed"))
    validate(train_config(tmp_path, "trainer.precision=16-mixed", "optim.optimizer.fused=false"))
    validate(train_config(tmp_path, "trainer.precision=16-mixed", "trainer.gradient_clip_val=0"))
    validate(train_config(tmp_path, "trainer.precision=bf16-mixed"))  # no scaler: clipped as in float32


@pytest.mark.parametrize("native, warns", [(False, True), (True, False)])
def test_bf16_on_a_cpu_without_bf16_instructions_warns(tmp_path, monkeypatch, caplog, native, warns):
    monkeypatch.setattr("mononerf.precision.cpu_runs_bf16_natively", lambda: native)
    validate(train_config(tmp_path, "trainer.accelerator=cpu", "trainer.precision=bf16-mixed"))
    assert any("without bf16 instructions" in r.getMessage() for r in caplog.records) == warns
    caplog.clear()
    validate(train_config(tmp_path, "trainer.accelerator=cpu"))  # float32: never
    assert not any("bf16" in r.getMessage() for r in caplog.records)


def test_split_fractions_are_checked(tmp_path):
    with pytest.raises(ConfigError, match=r"^data.test_fraction must be in \[0, 1\), got 1.2$"):
        validate(train_config(tmp_path, "data=scannet", f"data.root={tmp_path}", "data.test_fraction=1.2"))
    with pytest.raises(ConfigError, match=r"^data.val_fraction \+ data.test_fraction must be below 1, got 1.1$"):
        validate(train_config(tmp_path, "data=scannet", f"data.root={tmp_path}", "data.test_fraction=0.6", "data.val_fraction=0.5"))
