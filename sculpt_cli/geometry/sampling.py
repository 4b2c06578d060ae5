"""Area-uniform sampling of triangle surfaces."""

from __future__ import annotations

import numpy as np


def face_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """``(F,) float64`` triangle areas of ``vertices (V, 3)`` and ``faces (F, 3)``."""
    v = np.asarray(vertices, dtype=np.float64)
    a, b, c = v[faces[:, 0]], v[faces[:, 1]], v[faces[:, 2]]
    return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)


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
        face = np.searchsorted(self._cdf, rng.random(n), side="right")
        face = np.minimum(face, len(self._cdf) - 1)
        r1, r2 = rng.random(n), rng.random(n)
        s = np.sqrt(r1)
        w = np.stack([1.0 - s, s * (1.0 - r2), s * r2], axis=1)
        return face, w

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``(N, 3) float64`` points drawn uniformly by area."""
        face, w = self.barycentric(n, rng)
        tri = self.vertices[self.faces[face]]  # (N, 3, 3)
        return np.einsum("nk,nkd->nd", w, tri)


def sample_surface(vertices: np.ndarray, faces: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    """``(N, 3) float64`` area-uniform samples of a mesh, reproducible from ``seed``."""
    return SurfaceSampler(vertices, faces).sample(n, np.random.default_rng(seed))
