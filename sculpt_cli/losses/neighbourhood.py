"""The neighbourhood term that keeps source neighbours at their distances.

For mesh edges ``(i, j)`` (the one-ring neighbourhoods), with source positions ``p`` and
mapped positions ``phi(p)``:

    L = mean_e ( |p_i - p_j|^2 - |phi(p_i) - phi(p_j)|^2 )^2 / mean_e |p_i - p_j|^2 ^2

The squared form cannot go negative. Dividing by the squared mean squared edge length
makes the term independent of the mesh's scale, and the mean (instead of the paper's sum)
makes it independent of the vertex count, so one weight works for every mesh.
"""

from __future__ import annotations

import torch


def neighbourhood_loss(
    src_i: torch.Tensor, src_j: torch.Tensor, out_i: torch.Tensor, out_j: torch.Tensor
) -> torch.Tensor:
    """Scale-free squared edge-length change.

    Args:
        src_i, src_j: ``(..., E, 3)`` source positions of each edge's two ends.
        out_i, out_j: ``(..., E, 3)`` mapped positions of the same ends.

    Leading dimensions (e.g. steps ``S``) are independent problems; their losses are averaged.

    Returns:
        A scalar tensor, 0 when every edge keeps its length.
    """
    d0 = (src_i - src_j).pow(2).sum(-1)
    d1 = (out_i - out_j).pow(2).sum(-1)
    scale = d0.mean(-1).detach().clamp_min(1e-30)
    return (((d0 - d1) ** 2).mean(-1) / (scale * scale)).mean()
