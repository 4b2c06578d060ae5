"""Chamfer distance with KD-tree nearest neighbours: no ``N x M`` distance matrix.

Nearest-neighbour indices are found with scipy's KD-tree outside autograd; the distances
are then recomputed in torch on the gathered pairs, so gradients flow to both sets. The
indices are piecewise constant in the coordinates, so this gradient is exact wherever the
nearest neighbours are unique (everywhere but a measure-zero set).
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial import cKDTree


def _nearest(tree_points: np.ndarray, query: np.ndarray, tree: cKDTree | None) -> np.ndarray:
    t = tree if tree is not None else cKDTree(tree_points)
    return t.query(query, k=1, workers=1)[1]


def chamfer_distance(
    pred: torch.Tensor,
    target: torch.Tensor,
    *,
    target_tree: cKDTree | None = None,
    form: str = "squared",
    coverage_weight: float = 1.0,
    coverage_subset: torch.Tensor | None = None,
    coverage_pred: torch.Tensor | None = None,
) -> torch.Tensor:
    """Symmetric Chamfer distance between ``pred (N, 3)`` and ``target (M, 3)``.

    ``squared``: ``mean_i min_j |pred_i - target_j|^2 + mean_j min_i |target_j - pred_i|^2``;
    ``l1``: the same with unsquared distances (``sqrt(d^2 + 1e-12)``), whose gradient does
    not fade as points get close.

    Args:
        pred: points with gradient, any device.
        target: points, same device and dtype.
        target_tree: a prebuilt ``cKDTree`` of ``target`` (reuse it across iterations).
        form: ``squared`` or ``l1``, see above.
        coverage_weight: weight of the target-to-prediction half (how well the target is
            covered); 1 is the symmetric Chamfer distance.
        coverage_subset: ``(S,)`` indices of the target points used in the
            target-to-prediction half (default: all). Lets a large target with a prebuilt
            tree serve the prediction-to-target half exactly while the other half uses a
            fresh sample each call.
        coverage_pred: ``(N', 3)`` the points the target-to-prediction half finds its nearest
            among (default: ``pred``), e.g. ``pred`` and more mapped points.

    Returns:
        A scalar tensor.
    """
    p_np = pred.detach().cpu().numpy()
    t_np = target.detach().cpu().numpy()
    idx_pt = torch.as_tensor(_nearest(t_np, p_np, target_tree), device=pred.device)
    cover = target if coverage_subset is None else target[coverage_subset]
    c_np = t_np if coverage_subset is None else cover.detach().cpu().numpy()
    among = pred if coverage_pred is None else coverage_pred
    a_np = p_np if coverage_pred is None else among.detach().cpu().numpy()
    idx_tp = torch.as_tensor(_nearest(a_np, c_np, None), device=pred.device)
    d_pt = (pred - target[idx_pt]).pow(2).sum(-1)
    d_tp = (cover - among[idx_tp]).pow(2).sum(-1)
    return _reduce(d_pt, form) + coverage_weight * _reduce(d_tp, form)


def _reduce(d2: torch.Tensor, form: str) -> torch.Tensor:
    if form == "squared":
        return d2.mean()
    if form == "l1":
        return (d2 + 1e-12).sqrt().mean()
    raise ValueError(f"unknown Chamfer form {form!r}; expected 'squared' or 'l1'")


def chamfer_distance_bruteforce(pred: torch.Tensor, target: torch.Tensor, form: str = "squared") -> torch.Tensor:
    """Reference implementation through the full distance matrix (tests only; O(NM))."""
    d = (pred[:, None, :] - target[None, :, :]).pow(2).sum(-1)
    return _reduce(d.min(dim=1).values, form) + _reduce(d.min(dim=0).values, form)
