"""Measurements of how well a frame matches a target and how well it keeps the source.

All functions take plain arrays: ``vertices (V, 3)``, ``faces (F, 3)``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .sampling import face_areas, sample_surface


def surface_chamfer(
    va: np.ndarray,
    fa: np.ndarray,
    vb: np.ndarray,
    fb: np.ndarray,
    *,
    samples: int = 10_000,
    reference_samples: int = 200_000,
    seed: int = 0,
) -> dict:
    """Symmetric surface Chamfer and Hausdorff-95 between mesh A and mesh B.

    ``samples`` area-uniform points are drawn on each surface; the distance of each to
    the *other* surface is estimated as the distance to the nearest of
    ``reference_samples`` area-uniform points on it (KD-tree). All distances are divided
    by B's bounding-box diagonal (B is the target).

    Returns:
        ``{"chamfer", "a_to_b", "b_to_a", "hausdorff95"}``: ``chamfer`` is the mean of the
        two one-way means; ``hausdorff95`` the larger of the two 95th percentiles.
    """
    diag = float(np.linalg.norm(np.ptp(np.asarray(vb)[np.unique(fb)], axis=0)))
    pa = sample_surface(va, fa, samples, seed)
    pb = sample_surface(vb, fb, samples, seed + 1)
    ref_a = sample_surface(va, fa, reference_samples, seed + 2)
    ref_b = sample_surface(vb, fb, reference_samples, seed + 3)
    d_ab = cKDTree(ref_b).query(pa, workers=1)[0] / diag
    d_ba = cKDTree(ref_a).query(pb, workers=1)[0] / diag
    return {
        "chamfer": float(0.5 * (d_ab.mean() + d_ba.mean())),
        "a_to_b": float(d_ab.mean()),
        "b_to_a": float(d_ba.mean()),
        "hausdorff95": float(max(np.percentile(d_ab, 95), np.percentile(d_ba, 95))),
    }


def _normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    v = np.asarray(vertices, dtype=np.float64)
    return np.cross(v[faces[:, 1]] - v[faces[:, 0]], v[faces[:, 2]] - v[faces[:, 0]])


def flipped_face_fraction(v_ref: np.ndarray, v: np.ndarray, faces: np.ndarray) -> float:
    """Fraction of faces whose normal turned by more than 90 degrees from ``v_ref`` to ``v``.

    Used between consecutive frames: a face that reverses within one step has folded
    over. Faces of zero area in either state count as flipped.
    """
    n0, n1 = _normals(v_ref, faces), _normals(v, faces)
    dot = np.einsum("ij,ij->i", n0, n1)
    return float(np.mean(dot <= 0.0))


def area_change_fraction(
    v_ref: np.ndarray, v: np.ndarray, faces: np.ndarray, factor: float = 10.0
) -> float:
    """Fraction of faces whose share of the total area grew or shrank more than ``factor``.

    Areas are divided by the total surface area first, so a uniform scaling changes
    nothing.
    """
    a0, a1 = face_areas(v_ref, faces), face_areas(v, faces)
    a0, a1 = a0 / a0.sum(), a1 / max(a1.sum(), 1e-300)
    tiny = 1e-300
    ratio = (a1 + tiny) / (a0 + tiny)
    return float(np.mean((ratio > factor) | (ratio < 1.0 / factor)))


def unique_edges(faces: np.ndarray) -> np.ndarray:
    """``(E, 2) int64`` undirected unique edges of ``faces (F, 3)``, each row sorted."""
    f = np.asarray(faces, dtype=np.int64)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e.sort(axis=1)
    return np.unique(e, axis=0)


def edge_distortion(v_ref: np.ndarray, v: np.ndarray, edges: np.ndarray) -> float:
    """Mean ``|l / l0 - 1|`` over ``edges (E, 2)``, lengths ``l0`` in ``v_ref``, ``l`` in ``v``."""
    l0 = np.linalg.norm(v_ref[edges[:, 0]] - v_ref[edges[:, 1]], axis=1)
    l1 = np.linalg.norm(v[edges[:, 0]] - v[edges[:, 1]], axis=1)
    ok = l0 > 0
    return float(np.mean(np.abs(l1[ok] / l0[ok] - 1.0)))
