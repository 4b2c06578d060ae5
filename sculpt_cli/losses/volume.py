"""The volume term: every frame encloses a fair share of a volume moving from the source's to
the target's.

A frame's enclosed volume is estimated from the ``nf`` faces a batch follows, drawn uniformly
by index from the ``F`` source faces: ``V_t ~ F / nf * sum_i det(a_i - o, b_i - o, c_i - o) / 6``
about their mean ``o``. With ``E_t = V_0^(1 - t/T) V_T^(t/T)`` (the source's and the target's
volumes) the term is ``mean_t relu(floor - V_t / E_t)^2``: 0 while every frame encloses at
least ``floor`` of its share, so only a surface folding onto itself (two layers, one inside
out, enclosing next to nothing) pays.
"""

from __future__ import annotations

import torch


def volume_loss(corners: torch.Tensor, faces_total: int, expected: torch.Tensor, floor: float) -> torch.Tensor:
    """Hinge on each frame's estimated enclosed volume.

    Args:
        corners: ``(T + 1, nf, 3, 3)`` the followed faces' corners at the source and after each step.
        faces_total: ``F``, the source's face count the ``nf`` faces were drawn from.
        expected: ``(T + 1,)`` each frame's expected volume (positive).
        floor: share of ``expected`` below which a frame costs.

    Returns:
        A scalar tensor.
    """
    o = corners.mean(dim=(1, 2), keepdim=True)
    c = corners - o
    det = (c[:, :, 0] * torch.cross(c[:, :, 1], c[:, :, 2], dim=-1)).sum(-1)  # (T + 1, nf)
    vol = det.sum(-1) * (faces_total / (6.0 * corners.shape[1]))
    return torch.relu(floor - vol[1:] / expected[1:]).pow(2).mean()
