"""A term that keeps every face of every intermediate frame the right way up and of
sensible size: the failure the neighbourhood term cannot see.

Edge lengths alone do not fix a surface: a triangle mirrored across one of its edges keeps
all three lengths. Folded triangles are what make a frame self-intersect (and then lose the
source's triangles to the repair stage), so sculpt also watches sampled faces directly.

For a face with corners ``a, b, c`` in state ``s`` (the source is state 0, step ``t`` is
state ``t``), let ``n_s = (b - a) x (c - a)`` (twice the area, along the normal). Then

    fold  = mean_{s, f} relu(margin - cos(n_s, n_{s+1}))          consecutive states
    area  = mean_{t, f} relu(|log(|n_t| / |n_0|) - log g_t| - log k)

with ``g_t`` the batch's mean area ratio (so a uniform scaling costs nothing), ``margin``
the smallest cosine a face may turn through in one step, ``k`` the area change allowed
before a cost starts. Both are dimensionless and do not depend on the face count; both are
zero for translations and uniform scalings, and for rotations of less than ``acos(margin)``
per step (like the flipped-face measure, the term is not invariant to large rotations).
"""

from __future__ import annotations

import math

import torch


def fold_area_loss(
    corners: torch.Tensor, *, margin: float = 0.5, area_factor: float = 4.0, eps: float = 1e-12
) -> tuple[torch.Tensor, torch.Tensor]:
    """Folding and area-change penalties of sampled faces along a trajectory.

    Args:
        corners: ``(S, F, 3, 3)`` the three corners of ``F`` faces in ``S`` states
            (state 0 = the source; ``S >= 2``).
        margin: cosine between consecutive normals below which a face costs (0.5 = 60
            degrees in one step; a flipped face has cosine -1).
        area_factor: area growth or shrinkage (relative to the batch's mean) that is free.

    Returns:
        ``(fold, area)`` scalar tensors, both 0 when no face turns or resizes too much.
    """
    if corners.ndim != 4 or corners.shape[-2:] != (3, 3) or corners.shape[0] < 2:
        raise ValueError(f"corners must be (S >= 2, F, 3, 3), got {tuple(corners.shape)}")
    a, b, c = corners[..., 0, :], corners[..., 1, :], corners[..., 2, :]
    n = torch.linalg.cross(b - a, c - a, dim=-1)  # (S, F, 3)
    length = (n.pow(2).sum(-1) + eps).sqrt()  # (S, F)
    cos = (n[:-1] * n[1:]).sum(-1) / (length[:-1] * length[1:])
    fold = torch.relu(margin - cos).mean()
    log_ratio = torch.log(length[1:]) - torch.log(length[:1])  # (S - 1, F)
    log_mean = log_ratio.mean(-1, keepdim=True)
    area = torch.relu((log_ratio - log_mean).abs() - math.log(area_factor)).mean()
    return fold, area


def fold_area_loss_bruteforce(corners: torch.Tensor, margin: float = 0.5, area_factor: float = 4.0):
    """Loop-per-face reference of :func:`fold_area_loss` (tests only)."""
    s_count, f_count = corners.shape[:2]
    folds, logs = [], []
    for s in range(s_count):
        row_f, row_l = [], []
        for f in range(f_count):
            a, b, c = corners[s, f]
            nrm = torch.linalg.cross(b - a, c - a)
            row_l.append(torch.sqrt(nrm.dot(nrm) + 1e-12))
            row_f.append(nrm)
        folds.append(row_f)
        logs.append(row_l)
    fold_terms, area_terms = [], []
    for s in range(s_count - 1):
        for f in range(f_count):
            cos = folds[s][f].dot(folds[s + 1][f]) / (logs[s][f] * logs[s + 1][f])
            fold_terms.append(torch.relu(margin - cos))
        ratios = [torch.log(logs[s + 1][f]) - torch.log(logs[0][f]) for f in range(f_count)]
        mean = torch.stack(ratios).mean()
        area_terms += [torch.relu((r - mean).abs() - math.log(area_factor)) for r in ratios]
    return torch.stack(fold_terms).mean(), torch.stack(area_terms).mean()
