"""Headless contact sheets of frames (matplotlib, Agg backend: no display, no GPU)."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from .geometry.io import write_atomic


def _shade(vertices: np.ndarray, faces: np.ndarray, light: np.ndarray) -> np.ndarray:
    tri = vertices[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    lam = np.clip(n @ light, 0.0, 1.0)
    base = np.array([0.80, 0.62, 0.42])
    return np.clip(0.25 + 0.75 * lam[:, None] * base[None, :] + 0.15 * lam[:, None] ** 8, 0, 1)


def _for_drawing(vertices: np.ndarray, faces: np.ndarray, max_faces: int) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices (V', 3), faces (F', 3))`` to draw: the mesh itself, or over ``max_faces``
    faces decimated to about that many (fast-simplification), so its surface stays whole.
    A random subset of the faces, as drawn before, left holes the background showed through
    (a rebuilt 25k-face frame came out speckled)."""
    if len(faces) <= max_faces:
        return vertices, faces
    import fast_simplification

    v, f = fast_simplification.simplify(np.asarray(vertices, dtype=np.float32), np.asarray(faces, dtype=np.int32),
                                        target_reduction=1.0 - max_faces / len(faces))
    return np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int64)


def contact_sheet(meshes: Sequence[tuple[np.ndarray, np.ndarray]], out: str | Path,
                  labels: Sequence[str] | None = None, *, columns: int = 4,
                  elev: float = 20.0, azim: float = -60.0, max_faces: int = 20_000,
                  half_extent: float | None = None, panel_px: int = 352) -> Path:
    """Render ``(vertices (V, 3), faces (F, 3))`` pairs side by side into one PNG.

    Every panel uses the same camera and the same scale (the largest part's extent), so
    frames can be compared. Faces are drawn back to front; a mesh of more than ``max_faces``
    faces is drawn decimated to about that many (see :func:`_for_drawing`).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    n = len(meshes)
    cols = min(columns, n)
    rows = (n + cols - 1) // cols
    fig = plt.figure(figsize=(3.2 * cols, 3.4 * rows), dpi=panel_px / 3.2)
    half = half_extent or max(float(np.ptp(v, axis=0).max()) for v, _ in meshes) / 2.0
    el, az = np.radians(elev), np.radians(azim)
    view = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    light = view + np.array([0.3, -0.2, 0.6])
    light /= np.linalg.norm(light)
    for i, (v, f) in enumerate(meshes):
        ax = fig.add_subplot(rows, cols, i + 1, projection="3d")
        v, f = _for_drawing(np.asarray(v), np.asarray(f), max_faces)
        c = (v.min(axis=0) + v.max(axis=0)) / 2.0
        depth = (v[f].mean(axis=1) - c) @ view
        f = f[np.argsort(depth)]
        poly = Poly3DCollection(v[f], facecolors=_shade(v, f, light), edgecolors="none", linewidths=0)
        ax.add_collection3d(poly)
        for setter, k in ((ax.set_xlim, 0), (ax.set_ylim, 1), (ax.set_zlim, 2)):
            setter(c[k] - half, c[k] + half)
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(elev, azim)
        ax.set_axis_off()
        if labels:
            ax.set_title(labels[i], fontsize=10, y=-0.02, parse_math=False)  # a "$" in a name is text
    fig.subplots_adjust(left=0, right=1, top=1, bottom=0.02, wspace=0, hspace=0.05)
    out = Path(out)
    with write_atomic(out) as tmp:
        fig.savefig(tmp, format="png", facecolor="white")
    plt.close(fig)
    return out


def animation(meshes: Sequence[tuple[np.ndarray, np.ndarray]], out: str | Path,
              labels: Sequence[str] | None = None, *, ms_per_frame: int = 350) -> Path:
    """A frame-by-frame GIF (there and back) with one fixed camera and scale."""
    import io
    import tempfile

    from PIL import Image

    half = max(float(np.ptp(v, axis=0).max()) for v, _ in meshes) / 2.0
    images = []
    with tempfile.TemporaryDirectory() as d:
        for i, m in enumerate(meshes):
            p = Path(d) / f"{i}.png"
            contact_sheet([m], p, [labels[i]] if labels else None, columns=1, half_extent=half)
            images.append(Image.open(io.BytesIO(p.read_bytes())).convert("P", palette=Image.ADAPTIVE))
    seq = images + images[-2:0:-1]
    out = Path(out)
    with write_atomic(out) as tmp:
        seq[0].save(tmp, format="GIF", save_all=True, append_images=seq[1:], duration=ms_per_frame, loop=0)
    return out
