"""The full MonoNeRF objective: reconstruction + smoothness + auto scale calibration."""

from dataclasses import dataclass

import torch

from mononerf.losses.calibration import inverse_depth_consistency, reprojection
from mononerf.losses.photometric import dssim_map, l1_map, masked_mean
from mononerf.losses.smoothness import edge_aware_smoothness
from mononerf.images import resize_like


@dataclass
class LossWeights:
    """Weights of the terms (see README, "Losses"). Scales s > 0 are weighted by ``scale_decay^s``."""

    l1: float = 1.0
    ssim: float = 1.0
    ssim_window: int = 7
    smooth: float = 0.01
    smooth_mono: float = 0.001
    consist: float = 1.0
    reproj: float = 1.0
    automask: bool = True
    scale_decay: float = 1.0


class MonoNeRFObjective:
    """Computes every term from a batch and the model outputs.

    ``calibration=False`` removes ``consist`` and ``reproj`` (the ablation) and nothing else.
    Returns a dict of scalar tensors: the weighted ``total`` and each unweighted term.
    """

    def __init__(self, weights: LossWeights, calibration: bool = True):
        self.w, self.calibration = weights, calibration

    def __call__(self, batch: dict, out: dict) -> dict:
        images, K = batch["images"], batch["K"]
        s, targets = out["source_index"], out["target_index"]
        source = images[:, s]
        tgt = images[:, targets].flatten(0, 1)
        terms = {k: source.new_zeros(()) for k in ("l1", "ssim", "smooth", "smooth_mono", "consist", "reproj")}
        total_scale_weight = 0.0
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
            if self.calibration:
                terms["consist"] += sw * inverse_depth_consistency(out["mono_depth"][scale], rs["depth"])
                depth_full = 1.0 / resize_like(out["mono_disp"][scale], source.shape[-2:])
                loss, selection = reprojection(
                    source, images[:, targets], depth_full, out["T_s2t"], K[:, s], self.w.automask
                )
                terms["reproj"] += sw * loss
        terms = {k: v / total_scale_weight for k, v in terms.items()}
        terms["total"] = sum(getattr(self.w, k) * terms[k] for k in ("l1", "ssim", "smooth", "smooth_mono", "consist", "reproj"))
        return terms
