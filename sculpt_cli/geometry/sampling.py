"""Area-uniform sampling of triangle surfaces."""

from __future__ import annotations

import numpy as np


def face_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """``(F,) float64`` triangle areas of ``vertices (V, 3)`` and ``faces (F, 3)``."""
    v = np.asarray(vertices, dtype=np.float64)
    a, b, c = v[faces[:, 0]], v[faces[:, 1]], v[faces[:, 2]]
    return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)


def unit_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """``(F, 3) float64`` unit normals of ``faces (F, 3)`` on ``vertices (V, 3)``, by the
    right-hand rule (zero for a face without area)."""
    v = np.asarray(vertices, dtype=np.float64)
    n = np.cross(v[faces[:, 1]] - v[faces[:, 0]], v[faces[:, 2]] - v[faces[:, 0]])
    length = np.linalg.norm(n, axis=1, keepdims=True)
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
