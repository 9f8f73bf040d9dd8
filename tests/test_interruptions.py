"""Failures during training lose nothing: non-finite steps are skipped and stop the run after
``max_bad_steps`` in a row, a run killed at any moment resumes to the same parameters, SIGTERM
saves a checkpoint, and files are never seen half-written."""

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import lightning.pytorch as pl
from lightning.pytorch.plugins.precision import MixedPrecision
import pytest
import torch
from torch.utils.data import DataLoader

from mononerf.files import write_atomic
from mononerf.lit.checkpoint_io import AtomicCheckpointIO
from mononerf.lit.module import MonoNeRFModule

ROOT = Path(__file__).resolve().parents[1]
ADAM = {"_target_": "torch.optim.Adam", "_partial_": True, "lr": 1e-3}


# ------------------------------------------------------------------------------------ numerics
def small_module(max_bad_steps: int) -> MonoNeRFModule:
    torch.manual_seed(0)
    net = {"num_planes": 4, "num_scales": 2, "depth_encoder": {"width": 0.5}}
    return MonoNeRFModule(net=net, loss={}, optimizer=ADAM, max_bad_steps=max_bad_steps)


def poisoned(batch: dict) -> dict:
    return {**batch, "images": torch.full_like(batch["images"], float("nan"))}


class ParameterSnapshots(pl.Callback):
    """A copy of the parameters after every training batch."""

    def __init__(self):
        self.after = []

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx):
        self.after.append(torch.cat([p.detach().flatten().clone() for p in pl_module.parameters()]))


def fit(module: MonoNeRFModule, batches: list[dict], snapshots: ParameterSnapshots, fp16: bool = False) -> None:
    """One epoch over ``batches``; ``fp16``: 16-bit mixed precision with a gradient scaler (Lightning
    maps ``precision="16-mixed"`` on a CPU to bf16, which has none)."""
    plugins = [MixedPrecision("16-mixed", "cpu", scaler=torch.amp.GradScaler("cpu"))] if fp16 else []
    trainer = pl.Trainer(
        max_epochs=1, logger=False, enable_checkpointing=False, enable_progress_bar=False,
        enable_model_summary=False, callbacks=[snapshots], accelerator="cpu", plugins=plugins,
    )
    trainer.fit(module, DataLoader(batches, batch_size=None))


@pytest.mark.parametrize("fp16", [False, True])  # fp16: the gradient scaler checks the gradients instead
def test_non_finite_loss_steps_are_skipped_then_training_stops(clip_batch, capsys, fp16):
    good, bad = clip_batch, poisoned(clip_batch)
    module, snapshots = small_module(max_bad_steps=3), ParameterSnapshots()
    with pytest.raises(FloatingPointError, match=r"3 consecutive non-finite steps .*applied no update"):
        fit(module, [good, bad, good, bad, bad, bad, good], snapshots, fp16)  # stops at the 3rd bad in a row
    out = capsys.readouterr().out
    assert "non-finite loss at step 1" in out and clip_batch["sequence"][0] in out
    assert module.skipped_steps == 4
    after = snapshots.after
    assert not torch.equal(after[0], after[2])  # good steps update
    assert torch.equal(after[0], after[1]) and torch.equal(after[2], after[4])  # bad steps do not
    assert all(torch.isfinite(p).all() for p in module.parameters())


def test_non_finite_gradients_are_dropped_before_the_update(clip_batch, capsys):
    module, snapshots = small_module(max_bad_steps=5), ParameterSnapshots()
    poison = {"on": False}
    first = next(module.model.mpi_decoder.parameters())
    first.register_hook(lambda grad: grad * float("nan") if poison["on"] else grad)

    class PoisonSecondStep(pl.Callback):
        def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
            poison["on"] = batch_idx == 1

    trainer = pl.Trainer(
        max_epochs=1, logger=False, enable_checkpointing=False, enable_progress_bar=False,
        enable_model_summary=False, callbacks=[PoisonSecondStep(), snapshots], accelerator="cpu",
    )
    trainer.fit(module, DataLoader([clip_batch] * 3, batch_size=None))
    assert "non-finite gradient at step 1" in capsys.readouterr().out
    after = snapshots.after
    assert torch.equal(after[0], after[1]) and not torch.equal(after[1], after[2])
    assert module.skipped_steps == 1 and module.bad_steps == 0
    assert all(torch.isfinite(p).all() for p in module.parameters())


class Draws(pl.LightningModule):
    """Records a random number per training step; its validation draws some too."""

    def __init__(self):
        super().__init__()
        self.weight, self.draws = torch.nn.Parameter(torch.zeros(1)), []

    def training_step(self, batch, batch_idx):
        self.draws.append(torch.rand(1).item())
        return (self.weight * batch).sum()

    def validation_step(self, batch, batch_idx):
        torch.rand(3)

    def configure_optimizers(self):
        return torch.optim.SGD(self.parameters(), lr=0.1)


def test_validation_does_not_move_the_training_random_stream():
    from mononerf.lit.callbacks import RNGStateCheckpoint

    draws = []
    for every in (None, 2):  # without validation, and validating every 2 steps
        torch.manual_seed(0)
        module = Draws()
        trainer = pl.Trainer(max_steps=6, logger=False, enable_checkpointing=False, enable_progress_bar=False,
                             enable_model_summary=False, callbacks=[RNGStateCheckpoint()], accelerator="cpu",
                             num_sanity_val_steps=0, val_check_interval=every or 1, limit_val_batches=2 if every else 0)
        data = DataLoader(torch.ones(12, 1), batch_size=1)
        trainer.fit(module, data, DataLoader(torch.ones(4, 1), batch_size=1))
        draws.append(module.draws)
    assert len(draws[0]) == 6 and draws[1] == draws[0]


# ------------------------------------------------------------------------------- interruptions
def train_command(data_root: Path, log_dir: Path, run_name: str, *extra: str) -> list[str]:
    return [
        sys.executable, "train.py", "debug=smoke", "trainer=cpu", f"data.root={data_root}",
        f"paths.log_dir={log_dir}", f"run_name={run_name}", "eval_tasks=[]", "trainer.deterministic=true",
        "trainer.max_steps=6", "trainer.max_epochs=-1", "trainer.limit_train_batches=3",
        "trainer.val_check_interval=3", "callbacks.checkpoint.every_n_train_steps=1", "seed=7", *extra,
    ]


def last_checkpoint(log_dir: Path, run_name: str) -> dict:
    return torch.load(log_dir / "train" / run_name / "checkpoints" / "last.ckpt", weights_only=True)


def wait_for(path: Path, proc: subprocess.Popen, log: Path | None = None, timeout: float = 300) -> None:
    """Wait until ``path`` exists while ``proc`` runs; its output (piped, or in ``log``) if it exits first."""
    start = time.time()
    while not path.exists():
        if proc.poll() is not None:
            output = log.read_text() if log else proc.communicate()[0]
            raise AssertionError(f"the run exited ({proc.returncode}) before {path} appeared:\n{output[-3000:]}")
        assert time.time() - start < timeout, f"{path} did not appear"
        time.sleep(0.2)


def test_sigkill_then_resume_equals_an_uninterrupted_run(synthetic_root, tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}  # the two runs side by side, one core each
    runs = {}
    for name in ("whole", "killed"):
        with (tmp_path / f"{name}.log").open("w") as log:  # the child keeps its own descriptor
            runs[name] = subprocess.Popen(train_command(synthetic_root, tmp_path, name), cwd=ROOT, env=env,
                                          stdout=log, stderr=subprocess.STDOUT)
    try:
        proc = runs["killed"]
        wait_for(tmp_path / "train" / "killed" / "checkpoints" / "last.ckpt", proc, tmp_path / "killed.log")
        time.sleep(random.Random().uniform(0.0, 1.5))  # anywhere in the following steps, saves included
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        killed_at = last_checkpoint(tmp_path, "killed")["global_step"]  # readable: never half-written
        assert 1 <= killed_at < 6, "the run was not killed in the middle"
        assert runs["whole"].wait(timeout=600) == 0, (tmp_path / "whole.log").read_text()[-3000:]
    finally:  # a failed assertion leaves no training process behind for the rest of the suite
        for run in runs.values():
            if run.poll() is None:
                run.kill()
                run.wait()
    whole = last_checkpoint(tmp_path, "whole")
    assert whole["global_step"] == 6
    subprocess.run(train_command(synthetic_root, tmp_path, "killed", "ckpt_path=last"), cwd=ROOT, env=env,
                   check=True, capture_output=True)
    resumed = last_checkpoint(tmp_path, "killed")
    assert resumed["global_step"] == 6, f"killed at step {killed_at}"
    for name, value in whole["state_dict"].items():
        torch.testing.assert_close(resumed["state_dict"][name], value, rtol=1e-5, atol=1e-6, msg=name)


def test_sigterm_saves_a_checkpoint_before_exiting(synthetic_root, tmp_path):
    command = train_command(synthetic_root, tmp_path, "term", "trainer.max_steps=10000",
                            "callbacks.checkpoint.every_n_train_steps=1000")
    proc = subprocess.Popen(command, cwd=ROOT, env={**os.environ, "OMP_NUM_THREADS": "1"},
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    metrics = tmp_path / "train" / "term" / "csv" / "version_0" / "metrics.csv"
    wait_for(metrics, proc)  # written after the first logged step
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=300)
    assert "SIGTERM: saved" in out, out[-3000:]
    step = last_checkpoint(tmp_path, "term")["global_step"]
    assert 1 <= step < 10000


def test_atomic_write_leaves_the_old_file_when_interrupted(tmp_path, monkeypatch):
    target = tmp_path / "results.json"
    write_atomic(target, "old")

    def fail(*args):
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "replace", fail)
    with pytest.raises(KeyboardInterrupt):
        write_atomic(target, "new" * 1000)
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["results.json"]  # no temporary file left behind


def test_atomic_write_gives_the_permissions_of_a_plain_write(tmp_path):
    (tmp_path / "plain.txt").write_text("x")
    write_atomic(tmp_path / "atomic.txt", "x")
    AtomicCheckpointIO().save_checkpoint({"global_step": 1}, tmp_path / "last.ckpt")
    modes = {p.name: p.stat().st_mode & 0o777 for p in tmp_path.iterdir()}
    assert modes["atomic.txt"] == modes["last.ckpt"] == modes["plain.txt"], modes  # not mkstemp's private 0600


def test_checkpoint_save_that_fails_leaves_the_old_checkpoint(tmp_path):
    target = tmp_path / "last.ckpt"
    AtomicCheckpointIO().save_checkpoint({"global_step": 1, "weights": torch.arange(1000.0)}, target)
    with pytest.raises(Exception):  # a lambda cannot be pickled: torch.save fails part-way through the file
        AtomicCheckpointIO().save_checkpoint({"global_step": 2, "weights": torch.zeros(1000), "bad": lambda: 0}, target)
    state = torch.load(target, weights_only=False)
    assert state["global_step"] == 1 and torch.equal(state["weights"], torch.arange(1000.0))
    assert [p.name for p in tmp_path.iterdir()] == ["last.ckpt"]  # no temporary file left behind
