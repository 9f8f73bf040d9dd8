"""Two CPU processes (gloo): each rank trains on its own clips, and the custom metrics reduce across
ranks to the single-process value."""

import json
import os
import socket
from pathlib import Path

import lightning.pytorch as pl
import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp
from kornia.geometry.conversions import axis_angle_to_rotation_matrix

from datamodules.datamodule import VideoDataModule
from mononerf.metrics.depth import DepthMetrics
from mononerf.metrics.trajectory import StepCorrelation, TrajectoryMetrics

WORLD = 2


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ClipRecorder(pl.LightningModule):
    """Writes the clips each rank trains on to ``<out>/rank<k>.json``; one parameter, dummy loss."""

    def __init__(self, out: str):
        super().__init__()
        self.out, self.seen = out, []
        self.weight = torch.nn.Parameter(torch.zeros(1))

    def training_step(self, batch, batch_idx):
        self.seen += [f"{s}/{ids[0]}" for s, ids in zip(batch["sequence"], batch["frame_ids"])]
        return (self.weight * batch["images"].mean()).sum() ** 2

    def on_train_end(self):
        Path(self.out, f"rank{self.global_rank}.json").write_text(json.dumps(self.seen))

    def configure_optimizers(self):
        return torch.optim.SGD(self.parameters(), lr=0.1)


def test_ranks_train_on_disjoint_clips(re10k_factory, tmp_path):
    root = re10k_factory({"train": [12, 12, 12, 12]})
    dm = VideoDataModule(kind="re10k", root=str(root), image_size=(32, 32), batch_size=2, num_workers=0,
                         val_fraction=0.0)
    trainer = pl.Trainer(strategy="ddp_spawn", accelerator="cpu", devices=WORLD, max_epochs=1, logger=False,
                         enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False,
                         limit_val_batches=0)
    trainer.fit(ClipRecorder(str(tmp_path)), datamodule=dm)
    seen = [json.loads((tmp_path / f"rank{r}.json").read_text()) for r in range(WORLD)]
    dm.setup("fit")
    every = {f"{dm.datasets['train'].sequences[c.sequence].name}/{dm.datasets['train'].sequences[c.sequence].frame_ids[c.frames[0]]}"
             for c in dm.datasets["train"].clips}
    assert all(seen) and not set(seen[0]) & set(seen[1])
    assert set(seen[0]) | set(seen[1]) == every  # together one pass over the clips (8 clips, 4 per rank)


def depth_batches(seed: int = 0) -> list[tuple[torch.Tensor, torch.Tensor]]:
    g = torch.Generator().manual_seed(seed)
    return [(torch.rand(1, 1, 16, 16, generator=g) * 5 + 0.5, torch.rand(1, 1, 16, 16, generator=g) * 8 + 0.2)
            for _ in range(6)]


def trajectory_batches(seed: int = 0) -> list[tuple[torch.Tensor, torch.Tensor]]:
    g = torch.Generator().manual_seed(seed)
    batches = []
    for _ in range(4):
        est, gt = torch.eye(4).repeat(1, 30, 1, 1), torch.eye(4).repeat(1, 30, 1, 1)
        for c2w in (est, gt):  # random walks, turning a little each frame
            c2w[0, :, :3, :3] = axis_angle_to_rotation_matrix(0.1 * torch.randn(30, 3, generator=g))
            c2w[..., :3, 3] = torch.randn(1, 30, 3, generator=g).cumsum(1)
        batches.append((est, gt))
    return batches


def computed(metric, batches) -> dict:
    for batch in batches:
        metric.update(*batch)
    return {k: float(v) for k, v in metric.compute().items() if torch.as_tensor(v).numel() == 1}


def reduce_worker(rank: int, port: int, out: str) -> None:
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    dist.init_process_group("gloo", rank=rank, world_size=WORLD)
    results = {
        "depth": computed(DepthMetrics(), depth_batches()[rank::WORLD]),
        "trajectory": computed(TrajectoryMetrics(), trajectory_batches()[rank::WORLD]),
        "steps": computed(StepCorrelation(), trajectory_batches()[rank::WORLD]),
    }
    Path(out, f"metrics{rank}.json").write_text(json.dumps(results))
    dist.destroy_process_group()


def test_depth_and_trajectory_metrics_reduce_across_ranks(tmp_path):
    mp.spawn(reduce_worker, args=(free_port(), str(tmp_path)), nprocs=WORLD, join=True)
    single = {
        "depth": computed(DepthMetrics(), depth_batches()),
        "trajectory": computed(TrajectoryMetrics(), trajectory_batches()),
        "steps": computed(StepCorrelation(), trajectory_batches()),
    }
    for rank in range(WORLD):
        reduced = json.loads((tmp_path / f"metrics{rank}.json").read_text())
        for group, values in single.items():
            assert values, group
            for name, value in values.items():
                assert reduced[group][name] == pytest.approx(value, rel=1e-5), (group, name)


def test_ranks_stream_disjoint_shards(synthetic_root, tmp_path):
    from datamodules.shards import ShardDataModule, main as convert_main

    shards = tmp_path / "shards"
    convert_main(["--from", "re10k", "--root", str(synthetic_root), "--to", str(shards), "--chunk-bytes", "100KB"])
    dm = ShardDataModule(str(shards), image_size=(32, 32), batch_size=2, num_workers=0)
    trainer = pl.Trainer(strategy="ddp_spawn", accelerator="cpu", devices=WORLD, max_epochs=1, logger=False,
                         enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False,
                         limit_val_batches=0)
    trainer.fit(ClipRecorder(str(tmp_path)), datamodule=dm)
    seen = [json.loads((tmp_path / f"rank{r}.json").read_text()) for r in range(WORLD)]
    total = json.loads((shards / "meta.json").read_text())["counts"]["train"]
    assert all(seen) and not set(seen[0]) & set(seen[1])
    # each rank reads its own chunks; to keep the ranks in step, at most one batch per rank is dropped
    assert total - WORLD * 2 < len(set(seen[0]) | set(seen[1])) <= total


def test_ddp_run_logs_and_checkpoints_once_and_resumes(synthetic_root, tmp_path):
    from test_train import _csv_rows, run_train, tiny

    common = tiny(tmp_path, synthetic_root, "trainer=ddp_spawn", "run_name=ddp", "trainer.max_epochs=-1",
                  "trainer.limit_train_batches=2", "trainer.val_check_interval=2", "eval_tasks=[]")
    run_train(*common, "trainer.max_steps=2")
    run = tmp_path / "train" / "ddp"
    run_train(*common, "trainer.max_steps=4", "ckpt_path=last")
    assert torch.load(run / "checkpoints" / "last.ckpt", weights_only=False)["global_step"] == 4
    assert sorted(p.name for p in (run / "csv").iterdir()) == ["version_0"]  # one logger, on rank 0
    steps = [row["step"] for row in _csv_rows(run) if row.get("train/loss")]
    assert steps and len(steps) == len(set(steps))  # no row written twice
    assert sorted(p.name for p in (run / "checkpoints").glob("step*.ckpt")) == [f"step{s:07d}.ckpt" for s in range(1, 5)]


def test_image_grids_are_written_by_rank_zero_only(tmp_path, clip_batch):
    from types import SimpleNamespace

    from mononerf.lit.callbacks import ImageGridLogger
    from mononerf.models.mononerf import MonoNeRF

    net = MonoNeRF(num_planes=4, num_scales=1)
    with torch.no_grad():
        module = SimpleNamespace(_last_outputs=net(clip_batch))
    for zero in (False, True):
        trainer = SimpleNamespace(global_step=2, is_global_zero=zero, default_root_dir=str(tmp_path / str(zero)))
        ImageGridLogger(every_n_steps=1).on_train_batch_end(trainer, module, None, clip_batch, 0)
    assert not (tmp_path / "False").exists()
    assert (tmp_path / "True" / "images" / "step_0000002.png").is_file()
