"""The full MonoNeRF objective: reconstruction + smoothness + auto scale calibration."""

from dataclasses import dataclass

import torch

from mononerf.losses.calibration import identity_errors, inverse_depth_consistency, reprojection
from mononerf.losses.distortion import weight_distortion
from mononerf.losses.photometric import dssim_map, l1_map, masked_mean
from mononerf.losses.smoothness import edge_aware_smoothness
from mononerf.images import resize_like


CONSIST_GRADIENTS = ("scale", "both")
TERMS = ("l1", "ssim", "smooth", "smooth_mono", "distortion", "consist", "reproj")


@dataclass
class LossWeights:
    """Weights of the terms (see README, "Choices not fixed by the paper"). Scales s > 0 are weighted
    by ``scale_decay^s``. ``consist_grad``: "scale" (default) lets ``L_consist`` reach the monocular
    depth only through each image's mean disparity (its scale), "both" through every pixel; the MPI
    gets the full gradient either way. ``consist_normalise`` divides each image's ``L_consist`` by
    its mean monocular disparity; ``distortion`` weights ``weight_distortion`` of the source-view
    weights (docs/ablations.md, "Why the renders blurred"). ``consist_normalise=False,
    distortion=0`` is the paper's objective."""

    l1: float = 1.0
    ssim: float = 1.0
    ssim_window: int = 7
    smooth: float = 0.01
    smooth_mono: float = 0.001
    consist: float = 1.0
    reproj: float = 1.0
    automask: bool = False
    scale_decay: float = 1.0
    consist_grad: str = "scale"
    consist_normalise: bool = True
    distortion: float = 0.3

    def __post_init__(self):
        if self.consist_grad not in CONSIST_GRADIENTS:
            raise ValueError(f"loss.consist_grad must be one of {CONSIST_GRADIENTS}, got {self.consist_grad!r}")


def scale_only_gradient(depth: torch.Tensor) -> torch.Tensor:
    """``depth`` (B,1,H,W) whose gradient reaches the network only through each image's mean disparity.

    Forward value unchanged; backward: the shape of the monocular disparity is left to ``L_reproj``
    and only its scale is calibrated against the MPI.
    """
    disp = 1.0 / depth
    mean = disp.mean(dim=(1, 2, 3), keepdim=True)
    return 1.0 / (disp.detach() * (mean / mean.detach()))


class MonoNeRFObjective:
    """Computes every term from a batch and the model outputs.

    ``objective(batch, out)`` reads ``batch["images"]`` (B,N,3,H,W) and ``batch["K"]`` (B,N,3,3),
    and from ``MonoNeRF.forward``'s ``out`` the per-scale ``source`` / ``target`` render dicts,
    ``mono_disp``, ``mono_depth``, ``T_s2t``, ``source_index`` and ``target_index``. Each term is
    averaged over the scales with weights ``scale_decay**s`` (the smoothness terms also divided by
    2**s). ``calibration=False`` removes ``consist`` and ``reproj`` (the ablation) and nothing else.
    Returns a dict of scalar tensors: the weighted ``total`` and each unweighted term.
    """

    def __init__(self, weights: LossWeights, calibration: bool = True):
        self.w, self.calibration = weights, calibration

    def __call__(self, batch: dict, out: dict) -> dict:
        images, K = batch["images"], batch["K"]
        s, targets = out["source_index"], out["target_index"]
        source = images[:, s]
        target_images = images[:, targets]  # (B, M, 3, H, W)
        tgt = target_images.flatten(0, 1)
        terms = {k: source.new_zeros(()) for k in TERMS}
        total_scale_weight = 0.0
        automask = self.calibration and self.w.automask
        identity = identity_errors(source, target_images) if automask else None
        for scale, (rs, rt) in enumerate(zip(out["source"], out["target"])):
            sw = self.w.scale_decay**scale
            total_scale_weight += sw
            size = rt["rgb"].shape[-2:]
            tgt_s, src_s = resize_like(tgt, size), resize_like(source, size)
            terms["l1"] += sw * masked_mean(l1_map(rt["rgb"], tgt_s), rt["mask"])
            terms["ssim"] += sw * masked_mean(dssim_map(rt["rgb"], tgt_s, self.w.ssim_window), rt["mask"])
            disp_rendered = 1.0 / rs["depth"].clamp_min(1e-3)
            terms["smooth"] += sw * edge_aware_smoothness(disp_rendered, src_s) / 2**scale
            terms["smooth_mono"] += sw * edge_aware_smoothness(out["mono_disp"][scale], src_s) / 2**scale
            if self.w.distortion:
                terms["distortion"] += sw * weight_distortion(rs["weights"])
            if self.calibration:
                mono_depth = out["mono_depth"][scale]
                if self.w.consist_grad == "scale":
                    mono_depth = scale_only_gradient(mono_depth)
                terms["consist"] += sw * inverse_depth_consistency(mono_depth, rs["depth"], self.w.consist_normalise)
                depth_full = 1.0 / resize_like(out["mono_disp"][scale], source.shape[-2:])
                loss, _ = reprojection(source, target_images, depth_full, out["T_s2t"], K[:, s], identity)
                terms["reproj"] += sw * loss
        terms = {k: v / total_scale_weight for k, v in terms.items()}
        terms["total"] = sum(getattr(self.w, k) * terms[k] for k in TERMS)
        return terms
