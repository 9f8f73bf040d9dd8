"""Trajectory metrics: absolute trajectory error after Umeyama alignment, plus relative pose errors.

Conventions: poses are (…, 4, 4) camera-to-world (``c2w``), OpenCV axes; ``T_rel`` / ``T_s2t`` map
source-camera points to target-camera points. Alignment maps the *estimate* onto the ground truth
(``gt ≈ s · R · est + t``), as evo's ``ape(..., align=True, correct_scale=True)`` does.

Positions compared by the ATE are camera centres by default. ``convention='w2c_translation'`` uses
the translation column of the world-to-camera matrices instead (``−Rᵀc``), which is what the Video
Autoencoder protocol compares; the two differ whenever the camera rotates.

kornia has no Sim(3) / Umeyama solver, so :func:`umeyama_sim3` is a closed-form SVD solution here.

The step correlations (:class:`StepCorrelation`, :data:`STEP_NAMES`) ask whether the estimate
follows the motion at all: each step's translation and rotation vector, in the earlier camera's
axes, against the GT's, as a Pearson correlation per component over every step of every clip.
They need no alignment and are scale-free; a pose network that gives every pair one motion scores
about 0 (undefined, NaN, when its steps are all identical), one that has the sign of a component
wrong scores near −1.
"""

from typing import Literal

import torch
from kornia.geometry.conversions import rotation_matrix_to_axis_angle
from kornia.geometry.linalg import inverse_transformation
from kornia.metrics import angle_error_mat, angle_error_vec
from torchmetrics import Metric

from mononerf.geometry.poses import relative_pose

Align = Literal["sim3", "se3", "none"]
Convention = Literal["centers", "w2c_translation"]
ATE_NAMES = ("ate_rmse", "ate_mean", "ate_max")
RPE_NAMES = ("rpe_rot_deg", "rpe_trans", "rpe_trans_dir_deg")
STEP_NAMES = tuple(f"step_corr_{part}{axis}" for part in "tr" for axis in "xyz")  # translation, rotation


def umeyama_sim3(
    src: torch.Tensor, dst: torch.Tensor, with_scale: bool = True
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Least-squares similarity ``dst ≈ s · R @ src + t`` (Umeyama 1991), in float64.

    Args:
        src, dst: (N, 3) corresponding points.
        with_scale: estimate ``s``; otherwise ``s = 1`` (rigid SE(3) fit).
    Returns:
        ``R`` (3, 3) proper rotation (det = +1, reflections fixed), ``t`` (3,), ``s`` 0-d tensor.
        A source without spread (all points equal) gives ``R = I``, ``s = 1`` and a pure translation.
    """
    src, dst = src.double(), dst.double()
    mu_src, mu_dst = src.mean(0), dst.mean(0)
    x, y = src - mu_src, dst - mu_dst
    var_src = (x**2).sum(-1).mean()
    eye = torch.eye(3, dtype=torch.float64, device=src.device)
    one = torch.ones((), dtype=torch.float64, device=src.device)
    if var_src <= 1e-24:
        return eye, mu_dst - mu_src, one
    cov = y.T @ x / src.shape[0]
    u, d, vt = torch.linalg.svd(cov)
    sign = torch.ones(3, dtype=torch.float64, device=src.device)
    sign[2] = torch.sign(torch.linalg.det(u) * torch.linalg.det(vt))
    rot = u @ torch.diag(sign) @ vt
    scale = (d * sign).sum() / var_src if with_scale else one
    return rot, mu_dst - scale * rot @ mu_src, scale


def align_positions(
    est_positions: torch.Tensor, gt_positions: torch.Tensor, align: Align = "sim3"
) -> tuple[torch.Tensor, torch.Tensor]:
    """(N, 3) float64 estimate aligned to the GT positions, and the scale applied (1 unless ``sim3``)."""
    est, gt = est_positions.double(), gt_positions.double()
    if align == "none":
        return est, torch.ones((), dtype=torch.float64, device=est.device)
    if align not in ("sim3", "se3"):
        raise ValueError(f"align must be 'sim3', 'se3' or 'none', got {align!r}")
    rot, trans, scale = umeyama_sim3(est, gt, with_scale=align == "sim3")
    return scale * est @ rot.T + trans, scale


def ate(est_positions: torch.Tensor, gt_positions: torch.Tensor, align: Align = "sim3") -> dict[str, torch.Tensor]:
    """Absolute trajectory error of (N, 3) positions after aligning the estimate to the GT.

    Returns 0-d float64 tensors ``ate_rmse``, ``ate_mean``, ``ate_max`` (statistics of the per-frame
    Euclidean error) and ``scale`` (the aligning scale applied to the estimate; 1 unless ``sim3``).
    """
    aligned, scale = align_positions(est_positions, gt_positions, align)
    err = (aligned - gt_positions.double()).norm(dim=-1)
    return {"ate_rmse": (err**2).mean().sqrt(), "ate_mean": err.mean(), "ate_max": err.max(), "scale": scale}


def relative_errors(est_c2w: torch.Tensor, gt_c2w: torch.Tensor, scale: torch.Tensor) -> dict[str, torch.Tensor]:
    """Errors of the consecutive-frame motions ``i → i+1`` of two (N, 4, 4) c2w trajectories.

    ``scale`` (from the ATE alignment) multiplies the estimated translations first. Returns the means
    over the N − 1 steps of ``rpe_rot_deg`` (geodesic angle between relative rotations),
    ``rpe_trans`` (norm of the relative-translation difference) and ``rpe_trans_dir_deg`` (angle between
    relative translations; steps where either translation is zero are left out, NaN if all are).
    """
    est, gt = est_c2w.double(), gt_c2w.double()
    rel_est = relative_pose(est[1:], est[:-1])
    rel_gt = relative_pose(gt[1:], gt[:-1])
    t_est, t_gt = scale * rel_est[:, :3, 3], rel_gt[:, :3, 3]
    return {
        "rpe_rot_deg": angle_error_mat(rel_est[:, :3, :3], rel_gt[:, :3, :3]).mean(),
        "rpe_trans": (t_est - t_gt).norm(dim=-1).mean(),
        "rpe_trans_dir_deg": angle_error_vec(t_est, t_gt).nanmean(),
    }


def step_motions(c2w: torch.Tensor) -> torch.Tensor:
    """(N − 1, 6) motion of each step ``i → i+1`` of an (N, 4, 4) c2w trajectory, in camera i's axes:
    the translation, then the rotation as an axis-angle vector (radians)."""
    step = relative_pose(c2w[1:].double(), c2w[:-1].double())  # camera i+1 in camera i's frame
    return torch.cat([step[:, :3, 3], rotation_matrix_to_axis_angle(step[:, :3, :3].contiguous())], dim=-1)


def chain_relative_poses(T_rel: torch.Tensor) -> torch.Tensor:
    """Camera-to-world trajectory (N, 4, 4) from (N−1, 4, 4) relative poses.

    ``T_rel[i]`` maps frame-i camera points to frame-(i+1) camera points. The world frame is the
    first camera: ``c2w[0] = I`` and ``c2w[i+1] = c2w[i] @ inv(T_rel[i])``.
    """
    c2w = [torch.eye(4, dtype=T_rel.dtype, device=T_rel.device)]
    for step in inverse_transformation(T_rel):
        c2w.append(c2w[-1] @ step)
    return torch.stack(c2w)


def positions_from_c2w(c2w: torch.Tensor, convention: Convention = "centers") -> torch.Tensor:
    """(…, 3) positions of (…, 4, 4) c2w poses: camera centres, or the w2c translation columns."""
    if convention == "centers":
        return c2w[..., :3, 3]
    if convention == "w2c_translation":
        return inverse_transformation(c2w)[..., :3, 3]
    raise ValueError(f"convention must be 'centers' or 'w2c_translation', got {convention!r}")


class TrajectoryMetrics(Metric):
    """ATE and relative errors per clip, averaged over clips; DDP-safe sum states.

    ``update(est_c2w, gt_c2w)`` takes one clip (N, 4, 4) or a batch of clips (B, N, 4, 4).
    ``compute()`` returns the clip means of :data:`ATE_NAMES`, ``scale`` and :data:`RPE_NAMES`,
    and ``n_clips``. ``rpe_trans_dir_deg`` averages only clips where it is defined.
    """

    full_state_update = False
    higher_is_better = False

    def __init__(self, align: Align = "sim3", convention: Convention = "centers", **kwargs) -> None:
        super().__init__(**kwargs)
        self.align = align
        self.convention = convention
        zero = torch.zeros((), dtype=torch.float64)
        for name in (*ATE_NAMES, "scale", *RPE_NAMES, "count", "dir_count"):
            self.add_state(name, default=zero.clone(), dist_reduce_fx="sum")

    def clip_metrics(self, est_c2w: torch.Tensor, gt_c2w: torch.Tensor) -> dict[str, torch.Tensor]:
        """All per-clip values for one (N, 4, 4) clip."""
        out = ate(positions_from_c2w(est_c2w, self.convention), positions_from_c2w(gt_c2w, self.convention), self.align)
        out.update(relative_errors(est_c2w, gt_c2w, out["scale"]))
        return out

    def update(self, est_c2w: torch.Tensor, gt_c2w: torch.Tensor) -> None:
        if est_c2w.ndim == 3:
            est_c2w, gt_c2w = est_c2w[None], gt_c2w[None]
        for est, gt in zip(est_c2w, gt_c2w):
            clip = self.clip_metrics(est, gt)
            for name in (*ATE_NAMES, "scale", "rpe_rot_deg", "rpe_trans"):
                setattr(self, name, getattr(self, name) + clip[name])
            if not clip["rpe_trans_dir_deg"].isnan():
                self.rpe_trans_dir_deg += clip["rpe_trans_dir_deg"]
                self.dir_count += 1
            self.count += 1

    def compute(self) -> dict[str, torch.Tensor]:
        out = {name: getattr(self, name) / self.count for name in (*ATE_NAMES, "scale", "rpe_rot_deg", "rpe_trans")}
        out["rpe_trans_dir_deg"] = self.rpe_trans_dir_deg / self.dir_count
        out["n_clips"] = self.count.long()
        return out


class StepCorrelation(Metric):
    """The step correlations :data:`STEP_NAMES` (module docstring); DDP-safe sum states, float64.

    ``update(est_c2w, gt_c2w)`` takes one clip (N, 4, 4) or a batch of clips (B, N, 4, 4), like
    :class:`TrajectoryMetrics`; ``compute()`` returns ``{name: correlation}``, NaN for a component
    whose estimated (or GT) steps are all the same. Written here rather than with torchmetrics'
    ``PearsonCorrCoef``: that one calls a variance negligible relative to the largest deviation from
    the mean, so an estimate whose steps differ by rounding alone (one motion for every pair) gets
    arbitrary correlations (±0.25 in the test's case) instead of NaN.
    """

    full_state_update = False
    higher_is_better = True

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self.add_state("steps", default=torch.zeros((), dtype=torch.float64), dist_reduce_fx="sum")
        for name in ("sum_est", "sum_gt", "sum_est2", "sum_gt2", "sum_cross"):  # per step component
            self.add_state(name, default=torch.zeros(len(STEP_NAMES), dtype=torch.float64), dist_reduce_fx="sum")

    def update(self, est_c2w: torch.Tensor, gt_c2w: torch.Tensor) -> None:
        if est_c2w.ndim == 3:
            est_c2w, gt_c2w = est_c2w[None], gt_c2w[None]
        e = torch.cat([step_motions(c2w) for c2w in est_c2w])
        g = torch.cat([step_motions(c2w) for c2w in gt_c2w])
        self.steps += len(e)
        self.sum_est += e.sum(0)
        self.sum_gt += g.sum(0)
        self.sum_est2 += (e * e).sum(0)
        self.sum_gt2 += (g * g).sum(0)
        self.sum_cross += (e * g).sum(0)

    def compute(self) -> dict[str, torch.Tensor]:
        n = self.steps
        var_est, var_gt = n * self.sum_est2 - self.sum_est**2, n * self.sum_gt2 - self.sum_gt**2
        defined = (var_est > 1e-9 * n * self.sum_est2) & (var_gt > 1e-9 * n * self.sum_gt2)  # not constant
        corr = (n * self.sum_cross - self.sum_est * self.sum_gt) / (var_est * var_gt).clamp_min(1e-300).sqrt()
        corr = torch.where(defined, corr, torch.full_like(corr, float("nan")))
        return dict(zip(STEP_NAMES, corr.unbind()))
