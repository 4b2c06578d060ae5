"""The common frame meshes are fitted in: centred on the bounding box, unit diagonal."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Frame:
    """A similarity transform ``x_norm = (x - center) / scale``.

    Attributes:
        center: ``(3,) float64`` bounding-box centre of the original mesh.
        scale: bounding-box diagonal of the original mesh (> 0).
    """

    center: tuple[float, float, float]
    scale: float

    def to_normalized(self, points: np.ndarray) -> np.ndarray:
        """``(N, 3)`` original coordinates to ``(N, 3)`` normalised ones."""
        return (np.asarray(points, dtype=np.float64) - np.asarray(self.center)) / self.scale

    def to_original(self, points: np.ndarray) -> np.ndarray:
        """``(N, 3)`` normalised coordinates back to the original frame."""
        return np.asarray(points, dtype=np.float64) * self.scale + np.asarray(self.center)

    def as_dict(self) -> dict:
        return {"center": list(self.center), "scale": self.scale}


def normalize_frame(vertices: np.ndarray) -> Frame:
    """The :class:`Frame` that centres ``vertices (V, 3)`` and gives them unit diagonal."""
    v = np.asarray(vertices, dtype=np.float64)
    lo, hi = v.min(axis=0), v.max(axis=0)
    diag = float(np.linalg.norm(hi - lo))
    center = (lo + hi) / 2.0
    return Frame(center=tuple(float(c) for c in center), scale=diag if diag > 0 else 1.0)
