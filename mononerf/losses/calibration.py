"""Auto scale calibration: the monocular depth D_s and the pose are tied to the MPI's scale.

(i) ``inverse_depth_consistency``: L1 between 1/D_s (monocular) and 1/D̂_s (rendered from the MPI);
(ii) ``reprojection``: the target frame warped into the source view through D_s and T_s2t must
match the source frame (monodepth2's photometric error and per-pixel minimum over targets, here
over the targets that see the pixel, where monodepth2 samples the others with border padding;
optional auto-masking of pixels that a static camera would explain better).
"""

import torch
from kornia.geometry.depth import warp_frame_depth

from mononerf.losses.photometric import masked_mean, photometric_error
from mononerf.precision import full_precision

OUT_OF_VIEW_ERROR = 2.0  # above any photometric error (at most 1 for images in [0, 1])


@full_precision
def inverse_depth_consistency(depth_mono: torch.Tensor, depth_rendered: torch.Tensor, normalise: bool = False) -> torch.Tensor:
    """``mean |1/D − 1/D̂|`` over (B,1,H,W) depths; ``normalise``: each image's mean divided by its
    mean monocular disparity ``mean 1/D``, so that scaling both depths alike leaves it unchanged."""
    error = (1.0 / depth_mono - 1.0 / depth_rendered).abs()
    if not normalise:
        return error.mean()
    return (error.mean(dim=(1, 2, 3)) / (1.0 / depth_mono).mean(dim=(1, 2, 3))).mean()


def warp_target_to_source(
    target: torch.Tensor, depth_source: torch.Tensor, T_s2t: torch.Tensor, K: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Sample the target image at the projections of the source pixels (kornia ``warp_frame_depth``).

    Args:
        target: (B,3,H,W); depth_source: (B,1,H,W); T_s2t: (B,4,4); K: (B,3,3) shared by both views.
    Returns:
        warped (B,3,H,W) and a validity mask (B,1,H,W) (projection inside the target image).
    """
    ones = torch.ones_like(target[:, :1])
    warped = warp_frame_depth(torch.cat([target, ones], 1), depth_source, T_s2t, K)
    return warped[:, :3], (warped[:, 3:] > 0.999).to(target.dtype)


@full_precision
def identity_errors(source: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """Photometric error of the unwarped targets (B,M,3,H,W) against the source (B,3,H,W), (B,M,H,W):
    what a static camera would explain (monodepth2 auto-masking). It does not depend on the
    network, so one evaluation serves every scale."""
    B, M = targets.shape[:2]
    return photometric_error(targets.flatten(0, 1), source.repeat_interleave(M, 0)).view(B, M, *source.shape[-2:])


@full_precision
def reprojection(
    source: torch.Tensor,
    targets: torch.Tensor,
    depth_source: torch.Tensor,
    T_s2t: torch.Tensor,
    K: torch.Tensor,
    identity: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Minimum photometric reprojection error over M targets.

    Args:
        source: (B,3,H,W); targets: (B,M,3,H,W); depth_source: (B,1,H,W); T_s2t: (B,M,4,4); K: (B,3,3);
        identity: ``identity_errors(source, targets)`` to auto-mask with, or None.
    Returns:
        (loss: the mean over the pixels some target sees, selection mask (B,1,H,W): pixels whose
        minimum is a warped target that sees them, i.e. kept by auto-masking).
    """
    B, M = targets.shape[:2]
    warped, inside = warp_target_to_source(
        targets.flatten(0, 1),
        depth_source.repeat_interleave(M, 0),
        T_s2t.flatten(0, 1),
        K.repeat_interleave(M, 0),
    )
    errors = photometric_error(warped, source.repeat_interleave(M, 0)).view(B, M, *source.shape[-2:])
    inside = inside.view_as(errors)
    # a target that does not see the pixel (its projection outside the target, sampled as zeros)
    # never gives the minimum; pixels no target sees are left out of the mean
    errors = torch.where(inside > 0, errors, OUT_OF_VIEW_ERROR)
    best, selection = min_reprojection(errors, identity)
    seen = inside.amax(dim=1, keepdim=True)
    return masked_mean(best, seen), selection * seen


def min_reprojection(errors: torch.Tensor, identity: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-pixel minimum over targets, with monodepth2 auto-masking when ``identity`` is given.

    Args:
        errors: (B,M,H,W) photometric error of each warped target; identity: (B,M,H,W) error of the
            unwarped targets (a tiny noise breaks ties in favour of neither).
    Returns:
        per-pixel minimum (B,1,H,W) and the selection mask (B,1,H,W): 1 where a warped target wins.
    """
    if identity is None:
        best = errors.min(dim=1, keepdim=True).values
        return best, torch.ones_like(best)
    identity = identity + 1e-5 * torch.randn_like(identity)
    best, index = torch.cat([identity, errors], dim=1).min(dim=1, keepdim=True)
    return best, (index >= errors.shape[1]).to(errors.dtype)
