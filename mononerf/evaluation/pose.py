"""Trajectory evaluation on clips of consecutive frames (``task=pose``, 30 frames by default).

The model's trajectory chains its relative poses of consecutive frames, ``predict_pose(I_i, I_i+1)``,
from the first frame (identity). Each clip is aligned to its GT by Umeyama Sim(3) on the positions
and scored by ATE (rmse / mean / max), then averaged over clips; relative errors are extras.
Baselines: zero motion (every pose the identity; its ``rpe_rot_deg`` is the GT's rotation per
step) and constant velocity (``constant_velocity_trajectory``). Optional PNG plots show GT and
aligned estimate from the top (x–z) and the side (z–height).
"""

from collections import defaultdict
from pathlib import Path
from typing import Optional

import torch
from matplotlib.figure import Figure

from mononerf.evaluation import io
from mononerf.config import check_integer
from mononerf.evaluation.base import Evaluation, check_choice
from mononerf.metrics.trajectory import (
    ATE_NAMES,
    StepCorrelation,
    TrajectoryMetrics,
    align_positions,
    ate,
    chain_relative_poses,
    positions_from_c2w,
)


def predict_trajectories(model: torch.nn.Module, images: torch.Tensor) -> torch.Tensor:
    """(B, N, 4, 4) c2w trajectories from (B, N, 3, H, W) clips by chaining consecutive relative poses."""
    B, N = images.shape[:2]
    T_rel = model.predict_pose(images[:, :-1].flatten(0, 1), images[:, 1:].flatten(0, 1))
    return torch.stack([chain_relative_poses(t) for t in T_rel.view(B, N - 1, 4, 4)])


def plot_trajectory(path: Path, est: torch.Tensor, gt: torch.Tensor, title: str) -> None:
    """Top (x–z) and side (z–height, height = −y) views of (N, 3) aligned estimated and GT positions."""
    est, gt = est.cpu().numpy(), gt.cpu().numpy()
    fig = Figure(figsize=(9, 4.2))
    axes = fig.subplots(1, 2)
    for ax, (i, j, sign, xlabel, ylabel, view) in zip(
        axes, ((0, 2, 1, "x", "z", "top"), (2, 1, -1, "z", "height (-y)", "side"))
    ):
        for points, style, label in ((gt, "k-o", "GT"), (est, "r-^", "estimate")):
            ax.plot(points[:, i], sign * points[:, j], style, ms=3, lw=1, label=label)
        ax.plot(gt[0, i], sign * gt[0, j], "gs", ms=7, label="start")
        ax.set(xlabel=xlabel, ylabel=ylabel, title=view)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)


class PoseEvaluation(Evaluation):
    """Pose protocol; ``plots_dir`` receives up to ``max_plots`` clip plots."""

    @staticmethod
    def check_options(align="sim3", convention="centers", max_plots=10, **_) -> None:
        check_choice("align", align, ("sim3", "se3", "none"))
        check_choice("convention", convention, ("centers", "w2c_translation"))
        check_integer(max_plots, "task.max_plots", 0)

    def __init__(
        self,
        model: Optional[torch.nn.Module] = None,
        predictions: Optional[str] = None,
        export: Optional[str] = None,
        align: str = "sim3",
        convention: str = "centers",
        plots_dir: Optional[str] = None,
        max_plots: int = 10,
    ):
        self.check_options(align, convention, max_plots)
        super().__init__(model, predictions, export)
        self.metrics = TrajectoryMetrics(align, convention)
        self.baseline = TrajectoryMetrics(align, convention)
        self.constant_velocity = TrajectoryMetrics(align, convention)
        self.step_correlation = StepCorrelation()  # the model's only: the baselines' steps are all one
        self.plots_dir = Path(plots_dir) if plots_dir is not None else None
        self.max_plots = max_plots
        self.exported: dict[str, list[tuple[torch.Tensor, torch.Tensor]]] = defaultdict(list)

    def load(self, sequence: str, timestamps: torch.Tensor) -> torch.Tensor:
        """Saved poses of ``sequence`` at ``timestamps``, (N, 4, 4)."""
        path = self.predictions / f"{sequence}.txt"
        stamps, c2w = io.read_tum(path)
        return c2w[io.match_timestamps(timestamps, stamps, source=str(path))]

    def update(self, batch: dict) -> None:
        gt = batch["c2w"].double()
        if self.model is not None:
            est = predict_trajectories(self.model, batch["images"]).double()
        else:
            est = torch.stack([self.load(s, t) for s, t in zip(batch["sequence"], batch["timestamps"])]).to(gt)
        self.metrics.update(est, gt)
        self.step_correlation.update(est, gt)
        self.baseline.update(torch.eye(4, dtype=gt.dtype, device=gt.device).expand_as(gt), gt)
        self.constant_velocity.update(constant_velocity_trajectory(gt), gt)
        for seq, frames, stamps, e, g in zip(batch["sequence"], batch["frame_ids"], batch["timestamps"], est, gt):
            if self.export is not None:
                self.exported[seq].append((stamps, e))
            if self.plots_dir is not None and self.n_samples < self.max_plots:
                self.plot(seq, frames[0], e, g)
            self.n_samples += 1

    def plot(self, sequence: str, first_frame: str, est: torch.Tensor, gt: torch.Tensor) -> None:
        convention, align = self.metrics.convention, self.metrics.align
        est_p, gt_p = positions_from_c2w(est, convention), positions_from_c2w(gt, convention)
        ate_rmse = ate(est_p, gt_p, align)["ate_rmse"].item()
        title = f"{sequence} from {first_frame}: ATE rmse {ate_rmse:.4f} ({align}, {convention})"
        aligned = align_positions(est_p, gt_p, align)[0]
        plot_trajectory(self.plots_dir / f"{sequence}_{first_frame}.png", aligned, gt_p, title)

    def finish(self) -> tuple[dict, dict]:
        """Also writes the exported trajectories: one TUM file per sequence, its clips in time order."""
        for seq, clips in self.exported.items():
            stamps = torch.cat([s for s, _ in clips])
            order = stamps.argsort()
            io.write_tum(self.export / f"{seq}.txt", stamps[order], torch.cat([c for _, c in clips])[order])
        baseline, straight = self.baseline.compute(), self.constant_velocity.compute()
        return {**self.metrics.compute(), **self.step_correlation.compute()}, {
            **{name: baseline[name] for name in (*ATE_NAMES, "rpe_rot_deg")},  # no rotation: the GT's own per step
            **{f"constant_velocity_{name}": straight[name] for name in (*ATE_NAMES, "rpe_trans_dir_deg")},
        }

    def to(self, device: torch.device) -> "PoseEvaluation":
        super().to(device)
        self.constant_velocity.to(device)
        self.step_correlation.to(device)
        return self


def constant_velocity_trajectory(gt: torch.Tensor) -> torch.Tensor:
    """(B, N, 4, 4) c2w of a camera moving forward at constant speed without rotating.

    After Sim(3) alignment this is the best uniformly sampled straight line through the GT path: the
    trivial baseline that a pose estimate must beat on near-straight clips.
    """
    est = torch.eye(4, dtype=gt.dtype, device=gt.device).repeat(*gt.shape[:2], 1, 1)
    est[..., 2, 3] = torch.arange(gt.shape[1], dtype=gt.dtype, device=gt.device)
    return est
