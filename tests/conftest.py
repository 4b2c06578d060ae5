"""Shared fixtures: small procedural meshes with known answers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples" / "meshes"


def write_obj(path: Path, vertices, faces) -> Path:
    lines = [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in np.asarray(vertices)]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in np.asarray(faces)]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture
def sphere() -> trimesh.Trimesh:
    return trimesh.creation.icosphere(subdivisions=3, radius=1.0)


@pytest.fixture
def sphere_obj(tmp_path, sphere) -> Path:
    return write_obj(tmp_path / "sphere.obj", sphere.vertices, sphere.faces)


@pytest.fixture
def box_obj(tmp_path) -> Path:
    """A rounded box (a sphere pushed towards a cube), 642 vertices, closed."""
    s = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    v = s.vertices / np.linalg.norm(s.vertices, ord=6, axis=1, keepdims=True)
    v = v * np.array([1.4, 0.8, 0.6])
    return write_obj(tmp_path / "box.obj", v, s.faces)
