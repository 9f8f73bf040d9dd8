"""Distortion of the compositing weights along each ray (Mip-NeRF 360's L_dist, over the planes).

Neither kornia nor torchmetrics has it, so it is written here, in the O(D) form of the pairwise sum.
"""

import torch

from mononerf.precision import full_precision


@full_precision
def weight_distortion(weights: torch.Tensor) -> torch.Tensor:
    """``mean over pixels of Σ_ij w_i w_j |t_i − t_j| + Σ_i w_i² δ / 3`` for weights (B,D,1,H,W).

    Plane i is the interval of width δ = 1/D centred on t_i = (i + ½)/D (planes in their order, so
    the loss counts planes, whatever their disparities). It is smallest when each ray's weight sits
    on one plane, and larger the more it is spread over planes far apart: semi-transparent layers
    blend the source shifted by as many parallaxes into a target view.
    """
    D = weights.shape[1]
    before = torch.zeros_like(weights[:, 0])  # Σ_{j<i} w_j
    before_t = torch.zeros_like(weights[:, 0])  # Σ_{j<i} w_j t_j
    pairs = torch.zeros_like(weights[:, 0])  # Σ_{j<i} w_i w_j (t_i − t_j), t increasing in i
    for i, w in enumerate(weights.unbind(1)):  # plane by plane: cumsum over planes is slow on CPU
        t = (i + 0.5) / D
        pairs = pairs + w * (t * before - before_t)
        before, before_t = before + w, before_t + t * w
    return (2.0 * pairs + weights.square().sum(1) / (3 * D)).mean()
