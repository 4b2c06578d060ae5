"""The paper's baseline: straight lines between paired source and target points."""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from ..geometry.metrics import point_tree
from ..geometry.sampling import sample_surface

#: Largest vertex count for which the optimal (Hungarian) pairing is computed.
ASSIGNMENT_LIMIT = 2000


def naive_pairing(source_vertices: np.ndarray, target_vertices: np.ndarray, target_faces: np.ndarray,
                  *, method: str = "nearest", seed: int = 0) -> np.ndarray:
    """Target partners for every source vertex: ``(V, 3) float64``.

    The target surface is sampled area-uniformly with as many points as the source has
    vertices. ``nearest`` pairs each source vertex with its nearest sample (samples may be
    used twice); ``assignment`` solves the optimal one-to-one pairing (squared distances,
    only up to :data:`ASSIGNMENT_LIMIT` vertices).
    """
    n = len(source_vertices)
    samples = sample_surface(target_vertices, target_faces, n, seed)
    if method == "nearest":
        # point_tree: a source far from the target (a 655k-vertex sphere inside a chair) queried
        # scipy's default tree for 214 s
        return samples[point_tree(samples).query(source_vertices, workers=1)[1]]
    if method == "assignment":
        if n > ASSIGNMENT_LIMIT:
            raise ValueError(f"optimal assignment is limited to {ASSIGNMENT_LIMIT} vertices, got {n}")
        cost = ((source_vertices[:, None, :] - samples[None, :, :]) ** 2).sum(-1)
        rows, cols = linear_sum_assignment(cost)
        out = np.empty_like(samples)
        out[rows] = samples[cols]
        return out
    raise ValueError(f"unknown pairing {method!r}")


def naive_frames(source_vertices: np.ndarray, partners: np.ndarray, steps: int) -> np.ndarray:
    """``(T, V, 3)``: frame t is ``(1 - t/T) * source + (t/T) * partner``, t = 1..T."""
    alpha = (np.arange(1, steps + 1) / steps)[:, None, None]
    return (1.0 - alpha) * source_vertices[None] + alpha * partners[None]
