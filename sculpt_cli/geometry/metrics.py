"""Measurements of how well a frame matches a target and how well it keeps the source.

All functions take plain arrays: ``vertices (V, 3)``, ``faces (F, 3)``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ._arrays import norm3, unique_ints
from .sampling import face_areas, sample_surface


def point_tree(points: np.ndarray) -> cKDTree:
    """A KD-tree of ``points (N, 3)`` for exact nearest-neighbour queries, unbalanced and
    uncompacted: it builds in half the time of scipy's default (0.057 s against 0.12 s for 200k
    surface samples) and answers the same nearest points, and where the queries lie far from
    a surface's samples (a source inside the target's box, a rebuild's grid) the default
    visits nearly every leaf: 60 us a query against 160k samples, ~7 us with this one."""
    return cKDTree(points, balanced_tree=False, compact_nodes=False)


def nearest_on_surface(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The exact nearest points on the triangles ``vertices (V, 3)``, ``faces (F, 3)`` to
    ``points (N, 3)`` (point-cloud-utils' closest points on a mesh): ``(N,) float64``
    distances and ``(N, 3) float64`` the nearest points."""
    import point_cloud_utils as pcu

    v = np.ascontiguousarray(vertices, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.int64)
    d, fi, bc = pcu.closest_points_on_mesh(np.ascontiguousarray(points, dtype=np.float64), v, f)
    return np.asarray(d, dtype=np.float64).reshape(-1), np.einsum("nk,nkd->nd", bc, v[f[fi]])


class SurfaceReference:
    """One mesh's side of :func:`surface_chamfer`, built once and reused against many meshes.

    ``points``: ``samples`` area-uniform query points ``(N, 3)`` drawn with ``seed``;
    ``tree``: a KD-tree of ``reference_samples`` more (seed ``seed + 2``) that stands in for
    the surface when measuring distances to it; ``diagonal``: the bounding-box diagonal of
    the vertices the faces use.

    Args:
        vertices: ``(V, 3)``; ``faces``: ``(F, 3)`` with positive total area.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, *, samples: int = 10_000,
                 reference_samples: int = 200_000, seed: int = 0):
        self.key = (samples, reference_samples, seed)
        self.points = sample_surface(vertices, faces, samples, seed)
        self.tree = point_tree(sample_surface(vertices, faces, reference_samples, seed + 2))
        self.diagonal = float(np.linalg.norm(np.ptp(np.asarray(vertices)[unique_ints(faces)], axis=0)))


def surface_chamfer(
    va: np.ndarray,
    fa: np.ndarray,
    vb: np.ndarray,
    fb: np.ndarray,
    *,
    samples: int = 10_000,
    reference_samples: int = 200_000,
    seed: int = 0,
    target: SurfaceReference | None = None,
) -> dict:
    """Symmetric surface Chamfer and Hausdorff-95 between mesh A and mesh B.

    ``samples`` area-uniform points are drawn on each surface; the distance of each to
    the *other* surface is estimated as the distance to the nearest of
    ``reference_samples`` area-uniform points on it (KD-tree). All distances are divided
    by B's bounding-box diagonal (B is the target).

    Args:
        target: B's side built beforehand, to measure many meshes against one target
            without drawing and indexing its samples again: ``SurfaceReference(vb, fb,
            samples=samples, reference_samples=reference_samples, seed=seed + 1)``. The
            result is the same as without it.

    Returns:
        ``{"chamfer", "a_to_b", "b_to_a", "hausdorff95"}``: ``chamfer`` is the mean of the
        two one-way means; ``hausdorff95`` the larger of the two 95th percentiles.
    """
    expected = (samples, reference_samples, seed + 1)
    if target is None:
        target = SurfaceReference(vb, fb, samples=samples, reference_samples=reference_samples, seed=seed + 1)
    elif target.key != expected:
        raise ValueError(f"target reference was built with (samples, reference_samples, seed) = "
                         f"{target.key}, expected {expected}")
    own = SurfaceReference(va, fa, samples=samples, reference_samples=reference_samples, seed=seed)
    d_ab = target.tree.query(own.points, workers=1)[0] / target.diagonal
    d_ba = own.tree.query(target.points, workers=1)[0] / target.diagonal
    return {
        "chamfer": float(0.5 * (d_ab.mean() + d_ba.mean())),
        "a_to_b": float(d_ab.mean()),
        "b_to_a": float(d_ba.mean()),
        "hausdorff95": float(max(np.percentile(d_ab, 95), np.percentile(d_ba, 95))),
    }


def _normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    v = np.asarray(vertices, dtype=np.float64)
    return np.cross(v[faces[:, 1]] - v[faces[:, 0]], v[faces[:, 2]] - v[faces[:, 0]])


def _turned_share(cross0: np.ndarray, cross1: np.ndarray) -> float:
    """The share of faces whose cross products ``(F, 3)`` point apart (90 degrees or more)."""
    return float(np.mean(np.einsum("ij,ij->i", cross0, cross1) <= 0.0))


def _grown_share(share0: np.ndarray, share1: np.ndarray, factor: float) -> float:
    """The share of faces whose area share went from ``share0`` to ``share1`` (both ``(F,)``)
    over ``factor`` times larger or smaller."""
    tiny = 1e-300
    ratio = (share1 + tiny) / (share0 + tiny)
    return float(np.mean((ratio > factor) | (ratio < 1.0 / factor)))


def _area_share(cross: np.ndarray) -> np.ndarray:
    """``(F,)`` each face's share of the total area, from its cross product ``(F, 3)`` (0 for
    all where the total is 0)."""
    area = 0.5 * norm3(cross)
    return area / max(area.sum(), 1e-300)


def _edge_lengths(v: np.ndarray, edges: np.ndarray) -> np.ndarray:
    return norm3(v[edges[:, 0]] - v[edges[:, 1]])


def flipped_face_fraction(v_ref: np.ndarray, v: np.ndarray, faces: np.ndarray) -> float:
    """Fraction of faces whose normal turned by more than 90 degrees from ``v_ref`` to ``v``.

    Used between consecutive frames: a face that reverses within one step has folded
    over. Faces of zero area in either state count as flipped.
    """
    return _turned_share(_normals(v_ref, faces), _normals(v, faces))


def area_change_fraction(
    v_ref: np.ndarray, v: np.ndarray, faces: np.ndarray, factor: float = 10.0
) -> float:
    """Fraction of faces whose share of the total area grew or shrank more than ``factor``.

    Areas are divided by the total surface area first, so a uniform scaling changes
    nothing.
    """
    a0 = face_areas(v_ref, faces)
    return _grown_share(a0 / a0.sum(), _area_share(_normals(v, faces)), factor)


def _turned_and_grown(source: np.ndarray, frames, faces: np.ndarray, factor: float):
    """For each of ``frames``: ``(turned, grown)``, the share of faces turned over since the
    previous frame (the first: since ``source``) and the share whose area share changed over
    ``factor`` times since the source, from one cross product a face and frame."""
    cross = _normals(source, faces)
    a0 = 0.5 * norm3(cross)
    share0 = a0 / a0.sum()
    for f in frames:
        n = _normals(f, faces)
        yield _turned_share(cross, n), _grown_share(share0, _area_share(n), factor)
        cross = n


def frame_distortions(source: np.ndarray, frames: np.ndarray, faces: np.ndarray, factor: float = 10.0
                      ) -> tuple[list[float], list[float], list[float]]:
    """For each of ``frames (T, V, 3)``: :func:`flipped_face_fraction` since the previous frame
    (the first: since ``source (V, 3)``), :func:`area_change_fraction` and
    :func:`edge_distortion` since the source. The same values as those functions', from one
    cross product and one set of edge lengths a frame instead of two of each (1.86 -> 0.70 s
    over 8 frames of 327,680 faces)."""
    edges = unique_edges(faces)
    l0 = _edge_lengths(source, edges)
    ok = l0 > 0
    l0 = l0[ok]
    shares = list(_turned_and_grown(source, frames, faces, factor))
    dist = [float(np.mean(np.abs(_edge_lengths(f, edges)[ok] / l0 - 1.0))) for f in frames]
    return [t for t, _ in shares], [g for _, g in shares], dist


def folded_share(source: np.ndarray, frames: np.ndarray, faces: np.ndarray, factor: float = 10.0) -> float:
    """The largest share of faces turned over (:func:`flipped_face_fraction`, since the
    previous frame) or changed ``factor`` times in area share (:func:`area_change_fraction`,
    since ``source (V, 3)``) over the middle frames of ``frames (T, V, 3)``: all but the last,
    which must take the target's shape; 0 for a single frame. The same counts as those
    functions', from one cross product a face and frame instead of four (0.6 s instead of 1.2 s
    over 7 frames of 327,680 faces)."""
    return max((max(pair) for pair in _turned_and_grown(source, frames[:-1], faces, factor)), default=0.0)


def corner_set_keys(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """``(F,)`` one key per face for its set of corners (any order, any winding), for a 1-D
    ``np.unique`` or sort instead of numpy's much slower row-wise one: the three sorted
    indices packed into an int64 (ordered as the sorted rows are) below 2**21 vertices,
    otherwise the sorted rows' bytes."""
    key = np.sort(np.asarray(faces, dtype=np.int64), axis=1)
    if n_vertices < 2**21:
        return (key[:, 0] << 42) | (key[:, 1] << 21) | key[:, 2]
    return np.ascontiguousarray(key).view(np.dtype((np.void, 24))).ravel()


def unique_edges(faces: np.ndarray) -> np.ndarray:
    """``(E, 2) int64`` undirected unique edges of ``faces (F, 3)``, each row sorted."""
    f = np.asarray(faces, dtype=np.int64)
    if len(f) == 0:
        return np.empty((0, 2), dtype=np.int64)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e.sort(axis=1)
    # one int64 key per edge, ordered as the rows are (first index, then second): a 1-D unique
    # instead of numpy's row-wise one, the same array (0.75 -> 0.34 s on 327k faces)
    n = int(f.max()) + 1
    key = unique_ints(e[:, 0] * n + e[:, 1])
    return np.stack([key // n, key % n], axis=1)


def edge_distortion(v_ref: np.ndarray, v: np.ndarray, edges: np.ndarray) -> float:
    """Mean ``|l / l0 - 1|`` over ``edges (E, 2)``, lengths ``l0`` in ``v_ref``, ``l`` in ``v``."""
    l0, l1 = _edge_lengths(v_ref, edges), _edge_lengths(v, edges)
    ok = l0 > 0
    return float(np.mean(np.abs(l1[ok] / l0[ok] - 1.0)))
