"""Area-uniform sampling of triangle surfaces."""

from __future__ import annotations

from typing import Callable

import numpy as np

from ._arrays import norm3, unique_ints


def face_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """``(F,) float64`` triangle areas of ``vertices (V, 3)`` and ``faces (F, 3)``."""
    v = np.asarray(vertices, dtype=np.float64)
    a, b, c = v[faces[:, 0]], v[faces[:, 1]], v[faces[:, 2]]
    return 0.5 * norm3(np.cross(b - a, c - a))


def unit_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """``(F, 3) float64`` unit normals of ``faces (F, 3)`` on ``vertices (V, 3)``, by the
    right-hand rule (zero for a face without area)."""
    v = np.asarray(vertices, dtype=np.float64)
    n = np.cross(v[faces[:, 1]] - v[faces[:, 0]], v[faces[:, 2]] - v[faces[:, 0]])
    length = norm3(n)[:, None]
    return np.divide(n, length, out=np.zeros_like(n), where=length > 0)


class SurfaceSampler:
    """Draws area-uniform points on a fixed triangle mesh, many times, cheaply.

    The cumulative area table is built once; each draw costs ``O(N log F)``.

    Args:
        vertices: ``(V, 3)`` coordinates.
        faces: ``(F, 3)`` int indices; at least one face must have positive area.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        self.vertices = np.asarray(vertices, dtype=np.float64)
        self.faces = np.asarray(faces, dtype=np.int64)
        areas = face_areas(self.vertices, self.faces)
        total = areas.sum()
        if not total > 0:
            raise ValueError("surface has zero area")
        self._cdf = np.cumsum(areas) / total
        self._cdf[-1] = 1.0

    def barycentric(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """``(face_index (N,) int64, weights (N, 3) float64)`` of ``n`` uniform samples."""
        face = draw_by_cdf(self._cdf, n, rng)
        return face, uniform_in_triangle(n, rng)

    def points(self, face: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """``(N, 3) float64`` the points of faces ``face (N,)`` at barycentric ``weights (N, 3)``."""
        return np.einsum("nk,nkd->nd", weights, self.vertices[self.faces[face]])

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``(N, 3) float64`` points drawn uniformly by area."""
        return self.points(*self.barycentric(n, rng))


def draw_by_cdf(cdf: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """``(N,) int64`` indices drawn with the probabilities whose running sum is ``cdf (K,)``."""
    return np.minimum(np.searchsorted(cdf, rng.random(n), side="right"), len(cdf) - 1)


def uniform_in_triangle(n: int, rng: np.random.Generator) -> np.ndarray:
    """``(N, 3) float64`` barycentric weights of points uniform on a triangle."""
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    return np.stack([1.0 - s, s * (1.0 - r2), s * r2], axis=1)


def sample_surface(vertices: np.ndarray, faces: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    """``(N, 3) float64`` area-uniform samples of a mesh, reproducible from ``seed``."""
    return SurfaceSampler(vertices, faces).sample(n, np.random.default_rng(seed))


#: :func:`surface_sides`: a body of the surface that the whole surface winds around its own
#: points by less than this (the median principal-value winding number over its points; 1/2
#: on a closed surface) is a sheet.
SHEET_WINDING = 0.4


def surface_sides(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, point_faces: np.ndarray,
                  normals: np.ndarray, offset: float = 1e-4) -> np.ndarray:
    """Which way the surface ``faces (F, 3)`` faces at each of ``points (N, 3)``, which lie on
    faces ``point_faces (N,)`` with unit ``normals (N, 3)``: ``(N,) int8``, 1 outward as
    wound, -1 outward against its winding, 0 on a sheet (either side is outside).

    Decided per body from :func:`body_windings`: 1/2 on a closed surface wound outward and
    -1/2 wound inward; on a surface with holes 1/2 less the share of directions the holes
    take up as seen from the point: a sphere's median 0.48 with 5 % of its surface missing,
    0.45 with 15 %, 0.41 with 25 %, 0.36 with 40 %, 0.32 for a hemisphere, near 0 on a
    relief. A body whose median ``|w|`` is under :data:`SHEET_WINDING` is a sheet; patches
    that enclose a volume together (a teapot's body, lid and spout) are each one-sided.
    """
    median = body_windings(vertices, faces, points, point_faces, normals, offset)
    return np.where(np.abs(median) < SHEET_WINDING, 0, np.sign(median)).astype(np.int8)


def body_windings(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, point_faces: np.ndarray,
                  normals: np.ndarray, offset: float = 1e-4) -> np.ndarray:
    """``(N,)`` for each of ``points (N, 3)`` on faces ``point_faces (N,)`` (unit ``normals
    (N, 3)``) the median over its body's points (faces joined through their corners) of the
    generalized winding number (Jacobson et al. 2013) of the whole surface ``faces (F, 3)``,
    averaged just in front of and just behind each point (``offset`` along the normal): how
    much the surface winds around its own points. A closed surface (every edge shared by two
    faces) is 1/2 everywhere without a query."""
    f = np.asarray(faces, dtype=np.int64)
    if len(f) == 0 or _closed(f):
        return np.full(len(points), 0.5)
    import point_cloud_utils as pcu

    p, n = np.asarray(points, dtype=np.float64), np.asarray(normals, dtype=np.float64)
    w = np.asarray(pcu.triangle_soup_fast_winding_number(
        np.ascontiguousarray(vertices, dtype=np.float64), np.ascontiguousarray(f),
        np.ascontiguousarray(np.vstack([p + offset * n, p - offset * n])))).reshape(-1)
    mid = 0.5 * (w[:len(p)] + w[len(p):])
    body = face_bodies(len(vertices), f)[np.asarray(point_faces)]
    return _group_medians(body, mid)  # one sort, however many bodies (a fragmented model)


def face_bodies(n_vertices: int, faces: np.ndarray) -> np.ndarray:
    """``(F,) int`` the body of each face, bodies being faces joined through their corners."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    f = np.asarray(faces, dtype=np.int64)
    graph = coo_matrix((np.ones(2 * len(f)), (np.r_[f[:, 0], f[:, 1]], np.r_[f[:, 1], f[:, 2]])),
                       shape=(n_vertices, n_vertices))
    return connected_components(graph, directed=False)[1][f[:, 0]]


def body_volumes(vertices: np.ndarray, faces: np.ndarray, body: np.ndarray) -> np.ndarray:
    """``(B,) float64`` the signed volume enclosed by each body's faces (``body (F,)``, from
    :func:`face_bodies`; a cavity's inward wall is negative), taken about the vertices' mean."""
    v = np.asarray(vertices, dtype=np.float64)
    tri = v[np.asarray(faces, dtype=np.int64)] - v.mean(axis=0)
    return np.bincount(body, np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) / 6.0)


def keep_faces(vertices: np.ndarray, faces: np.ndarray, keep: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The faces where ``keep (F,) bool`` with just the vertices they use, re-indexed:
    ``(vertices (V', 3), faces (F', 3) int64)``."""
    f = np.asarray(faces, dtype=np.int64)[keep]
    used = unique_ints(f)
    index = np.full(len(vertices), -1, dtype=np.int64)
    index[used] = np.arange(len(used))
    return np.asarray(vertices)[used], index[f]


def drop_small_bodies(vertices: np.ndarray, faces: np.ndarray,
                      bound: Callable[[np.ndarray], float]) -> tuple[np.ndarray, np.ndarray, int]:
    """Remove the bodies (:func:`face_bodies`) whose ``|volume|`` is under ``bound(volumes)``,
    ``volumes`` being every body's signed volume ``(B,)``: ``(vertices, faces, removed)``, or
    the input with 0 when none or every body is that small."""
    v, f = np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64)
    body = face_bodies(len(v), f)
    volume = body_volumes(v, f, body)
    small = np.abs(volume) < bound(volume)
    removed = int(small[unique_ints(body)].sum())
    if removed == 0 or small[body].all():
        return vertices, faces, 0
    return (*keep_faces(v, f, ~small[body]), removed)


#: :func:`mostly_flat_sheet`: a body that the surface winds around by less than this (median
#: ``|w|`` at its points) is a sheet with nothing on either side to fill: a relief, a terrain.
FLAT_SHEET_WINDING = 0.1


def sheet_windings(vertices: np.ndarray, faces: np.ndarray, samples: int = 4000, seed: int = 0) -> np.ndarray | None:
    """:func:`body_windings` at ``samples`` area-uniform points of the surface ``faces (F, 3)``,
    drawn with ``seed``: ``(samples,)``, or ``None`` for a closed surface (every edge shared by
    two faces: nothing to ask) or one without area."""
    f = np.asarray(faces, dtype=np.int64)
    if len(f) == 0 or _closed(f) or not face_areas(vertices, f).sum() > 0:
        return None
    sampler = SurfaceSampler(vertices, f)
    point_faces, weights = sampler.barycentric(samples, np.random.default_rng(seed))
    return body_windings(sampler.vertices, f, sampler.points(point_faces, weights), point_faces,
                         unit_normals(sampler.vertices, f)[point_faces])


def mostly_flat_sheet(windings: np.ndarray | None) -> bool:
    """Whether most of a surface (by area) whose :func:`sheet_windings` are ``windings`` lies
    on sheets that wind around nothing (:data:`FLAT_SHEET_WINDING`): a relief or a height
    field (median 0.02), where a winding-number interior is noise along the sheet's back, not
    a solid; a bowl with no thickness (0.36), a one-sided face scan (0.17) or a scan with
    holes (0.48) enclose something. ``False`` for a closed surface (``None``)."""
    return windings is not None and bool(np.mean(np.abs(windings) < FLAT_SHEET_WINDING) > 0.5)


def mostly_sheet(windings: np.ndarray | None) -> bool:
    """Whether most of a surface (by area) whose :func:`sheet_windings` are ``windings`` lies
    on sheets (:data:`SHEET_WINDING`): either side of them is outside."""
    return windings is not None and bool(np.mean(np.abs(windings) < SHEET_WINDING) > 0.5)


def _group_medians(group: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``(N,)`` for each of ``values (N,)`` the median of the values sharing its ``group (N,)``."""
    if len(values) == 0:
        return np.zeros(0)
    order = np.lexsort((values, group))
    g, v = group[order], values[order]
    start = np.flatnonzero(np.r_[True, g[1:] != g[:-1]])
    count = np.diff(np.r_[start, len(g)])
    median = 0.5 * (v[start + (count - 1) // 2] + v[start + count // 2])
    out = np.empty(len(values))
    out[order] = np.repeat(median, count)
    return out


def enclosed_volume(vertices: np.ndarray, faces: np.ndarray) -> float | None:
    """The signed volume a closed surface ``faces (F, 3)`` on ``vertices (V, 3)`` encloses
    (negative where it is wound inward), or ``None`` for a surface with holes."""
    f = np.asarray(faces, dtype=np.int64)
    if len(f) == 0 or not _closed(f):
        return None
    return float(body_volumes(vertices, f, np.zeros(len(f), dtype=np.int64))[0])


def _closed(faces: np.ndarray) -> bool:
    """Every edge of ``faces (F, 3)`` shared by exactly two faces."""
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    n = int(faces.max()) + 1
    _, count = np.unique(e[:, 0] * n + e[:, 1], return_counts=True)
    return bool((count == 2).all())
