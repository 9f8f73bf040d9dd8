"""Fronto-parallel planes of the MPI, uniform in disparity, ordered near → far."""

import torch


def plane_disparities(
    batch: int,
    num_planes: int,
    near: float,
    far: float,
    stratified: bool,
    device=None,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """Per-item plane disparities, (B, D), descending (near → far).

    The disparity interval [1/far, 1/near] is cut into ``D`` equal bins. ``stratified`` draws one
    uniform sample per bin (training); otherwise the bin centres are used (deterministic evaluation).
    """
    edges = torch.linspace(1.0 / near, 1.0 / far, num_planes + 1, device=device)
    width = edges[1] - edges[0]
    if stratified:
        u = torch.rand(batch, num_planes, device=device, generator=generator)
    else:
        u = torch.full((batch, num_planes), 0.5, device=device)
    return edges[:-1].unsqueeze(0) + u * width
