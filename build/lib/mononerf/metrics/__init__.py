"""Evaluation metrics: Eigen depth errors, trajectory errors (ATE / relative), PSNR / SSIM / LPIPS."""

from mononerf.metrics.depth import NYU_EIGEN_CROP, DepthMetrics, depth_errors, resize_to
from mononerf.metrics.nvs import LPIPS, NVSMetrics
from mononerf.metrics.trajectory import (
    TrajectoryMetrics,
    align_positions,
    ate,
    chain_relative_poses,
    positions_from_c2w,
    relative_errors,
    umeyama_sim3,
)

__all__ = [
    "NYU_EIGEN_CROP",
    "DepthMetrics",
    "depth_errors",
    "resize_to",
    "LPIPS",
    "NVSMetrics",
    "TrajectoryMetrics",
    "align_positions",
    "ate",
    "chain_relative_poses",
    "positions_from_c2w",
    "relative_errors",
    "umeyama_sim3",
]
