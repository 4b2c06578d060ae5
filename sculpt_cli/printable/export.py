"""Placing a part on the print bed and writing it as STL, OBJ, PLY or 3MF, atomically."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from ..geometry.io import write_atomic


def place_on_bed(vertices: np.ndarray, size_mm: float) -> np.ndarray:
    """Scale ``vertices (V, 3)`` so the longest extent is ``size_mm``; centre x, y; min z = 0."""
    v = np.asarray(vertices, dtype=np.float64)
    lo, hi = v.min(axis=0), v.max(axis=0)
    longest = float((hi - lo).max())
    scale = size_mm / longest if longest > 0 else 1.0
    out = (v - (lo + hi) / 2.0) * scale
    out[:, 2] -= out[:, 2].min()
    return out


def _stl_bytes(vertices: np.ndarray, faces: np.ndarray) -> bytes:
    """Binary STL with a fixed header, so the same mesh always gives the same bytes."""
    tri = np.asarray(vertices, dtype=np.float64)[faces]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    lengths = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.divide(normals, lengths, out=np.zeros_like(normals), where=lengths > 0)
    record = np.zeros(len(faces), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    record["n"] = normals
    record["v"] = tri
    header = b"sculpt binary STL, units: mm".ljust(80, b" ")
    return header + np.uint32(len(faces)).tobytes() + record.tobytes()


def write_mesh(path: str | Path, vertices: np.ndarray, faces: np.ndarray, fmt: str,
               *, force: bool = True) -> Path:
    """Write a mesh in millimetres as ``fmt`` (``stl``, ``obj``, ``ply``, ``3mf``) atomically."""
    path = Path(path)
    with write_atomic(path, force=force) as tmp:
        if fmt == "stl":
            tmp.write_bytes(_stl_bytes(vertices, faces))
        else:
            mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
            mesh.units = "millimeters"
            data = mesh.export(file_type=fmt)
            tmp.write_bytes(data if isinstance(data, bytes) else data.encode())
    return path
