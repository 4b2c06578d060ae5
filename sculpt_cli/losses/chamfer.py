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
    facing_weight: float = 0.0,
    cover_normals: np.ndarray | None = None,
    among_normals: np.ndarray | None = None,
    with_plain: bool = False,
) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor]:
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
        facing_weight: above 0, a target point whose nearest prediction point faces away from
            it (unit normals with a negative dot product) is paired instead with the point
            nearest in ``(position, facing_weight * normal)`` space, see :func:`_facing`. Needs
            ``cover_normals`` ``(S, 3)`` (the covering target points', in their order) and
            ``among_normals`` ``(N', 3)`` (the candidates'; a row of NaN: unknown, never facing
            away and never re-paired to). Only which points pair changes; distances, and so
            gradients, stay those between positions.
        with_plain: also return the value with every covering point paired with its nearest
            (without gradients; the value itself when ``facing_weight`` is 0).

    Returns:
        A scalar tensor; with ``with_plain``, ``(value, plain value)``.
    """
    p_np = pred.detach().cpu().numpy()
    t_np = target.detach().cpu().numpy()
    idx_pt = torch.as_tensor(_nearest(t_np, p_np, target_tree), device=pred.device)
    cover = target if coverage_subset is None else target[coverage_subset]
    c_np = t_np if coverage_subset is None else cover.detach().cpu().numpy()
    among = pred if coverage_pred is None else coverage_pred
    a_np = p_np if coverage_pred is None else among.detach().cpu().numpy()
    nearest = _nearest(a_np, c_np, None)
    idx_tp = nearest
    if facing_weight > 0:
        idx_tp = _facing(a_np, c_np, nearest, np.asarray(among_normals), np.asarray(cover_normals), facing_weight)
    d_pt = (pred - target[idx_pt]).pow(2).sum(-1)
    d_tp = (cover - among[torch.as_tensor(idx_tp, device=pred.device)]).pow(2).sum(-1)
    value = _reduce(d_pt, form) + coverage_weight * _reduce(d_tp, form)
    if not with_plain:
        return value
    if idx_tp is nearest:
        return value, value.detach()
    with torch.no_grad():
        d_near = (cover - among[torch.as_tensor(nearest, device=pred.device)]).pow(2).sum(-1)
        return value, _reduce(d_pt, form) + coverage_weight * _reduce(d_near, form)


def _facing(among: np.ndarray, cover: np.ndarray, idx: np.ndarray, among_n: np.ndarray, cover_n: np.ndarray,
            weight: float) -> np.ndarray:
    """Re-pair the cover points whose nearest ``among[idx]`` faces away from them.

    ``among (N, 3)``, ``cover (S, 3)``, ``idx (S,)`` the plain nearest, ``among_n (N, 3)`` and
    ``cover_n (S, 3)`` unit normals (NaN rows in ``among_n``: unknown). A cover point with
    ``cover_n . among_n[idx] < 0`` is paired with the candidate minimising
    ``|x - c|^2 + weight^2 |n_x - n_c|^2``: a near point facing the same way wins over the
    point just behind a thin wall. Returns ``(S,)`` int indices into ``among``.
    """
    cos = np.einsum("ij,ij->i", among_n[idx], cover_n)
    back = np.flatnonzero(cos < 0)  # NaN (unknown) compares False
    known = np.flatnonzero(np.isfinite(among_n).all(axis=1))
    if len(back) == 0 or len(known) == 0:
        return idx
    # 32-point leaves, unbalanced: the quickest to build and query at these sizes (~900 points)
    tree = cKDTree(np.hstack([among[known], weight * among_n[known]]), leafsize=32, balanced_tree=False,
                   compact_nodes=False)
    out = idx.copy()
    out[back] = known[tree.query(np.hstack([cover[back], weight * cover_n[back]]), k=1, workers=1)[1]]
    return out


def _reduce(d2: torch.Tensor, form: str) -> torch.Tensor:
    if form == "squared":
        return d2.mean()
    if form == "l1":
        return (d2 + 1e-12).sqrt().mean()
    raise ValueError(f"unknown Chamfer form {form!r}; expected 'squared' or 'l1'")


def chamfer_distance_bruteforce(pred: torch.Tensor, target: torch.Tensor, form: str = "squared", *,
                                facing_weight: float = 0.0, target_normals=None, pred_normals=None) -> torch.Tensor:
    """Reference implementation through the full distance matrix (tests only; O(NM)), with
    the facing rule of :func:`chamfer_distance` (every target point covering, ``pred`` the
    candidates) applied one target point at a time."""
    d = (pred[:, None, :] - target[None, :, :]).pow(2).sum(-1)
    cover = d.min(dim=0).values
    if facing_weight > 0:
        tn = torch.as_tensor(np.asarray(target_normals), dtype=pred.dtype)
        pn = torch.as_tensor(np.asarray(pred_normals), dtype=pred.dtype)
        picked = []
        for j in range(len(target)):
            i = int(d[:, j].argmin())
            if float(pn[i] @ tn[j]) < 0:  # NaN (unknown) compares False
                cost = [float(d[m, j].detach()) + facing_weight ** 2 * float((pn[m] - tn[j]).pow(2).sum())
                        if bool(torch.isfinite(pn[m]).all()) else float("inf") for m in range(len(pred))]
                i = int(np.argmin(cost))
            picked.append(d[i, j])
        cover = torch.stack(picked)
    return _reduce(d.min(dim=1).values, form) + _reduce(cover, form)
