"""Build sculpt's example meshes procedurally: closed, clean, consistently wound OBJ files.

    python examples/make_examples.py            # writes examples/meshes/*.obj

Every shape is a union of primitives made with manifold3d (so it is one closed, oriented
2-manifold), then refined so edges are at most ``EDGE`` long (so vertices cover the
surface evenly). The script is deterministic: it rewrites byte-identical files.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from manifold3d import CrossSection, Manifold

OUT = Path(__file__).resolve().parent / "meshes"
#: Target edge length, in the shapes' own units (each is roughly 2 units long).
EDGE = 0.06


def _box(size, center) -> Manifold:
    return Manifold.cube(size, center=True).translate(center)


def _rod(p0, p1, r, segments=24) -> Manifold:
    """A cylinder from ``p0`` to ``p1`` with radius ``r``."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    d = p1 - p0
    length = float(np.linalg.norm(d))
    cyl = Manifold.cylinder(length, r, r, segments)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, d / length)
    s, c = np.linalg.norm(axis), float(np.dot(z, d / length))
    if s < 1e-9:
        rot = np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    else:
        k = axis / s
        kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        rot = np.eye(3) + s * kx + (1 - c) * kx @ kx
    m = np.hstack([rot, p0[:, None]])
    return cyl.transform(m.tolist())


def airplane() -> Manifold:
    fuselage = Manifold.sphere(1.0, 48).scale([1.0, 0.13, 0.13])
    wings = _box([0.34, 1.9, 0.05], [0.05, 0, 0])
    tail_plane = _box([0.18, 0.7, 0.04], [-0.82, 0, 0.02])
    fin = _box([0.22, 0.04, 0.32], [-0.84, 0, 0.16])
    engines = [Manifold.sphere(1.0, 24).scale([0.2, 0.06, 0.06]).translate([0.08, y, -0.07]) for y in (-0.5, 0.5)]
    return Manifold.batch_boolean([fuselage, wings, tail_plane, fin, *engines], _union())


def chair() -> Manifold:
    seat = _box([0.9, 0.9, 0.1], [0, 0, 0.45])
    legs = [_box([0.09, 0.09, 0.45], [x, y, 0.225]) for x in (-0.38, 0.38) for y in (-0.38, 0.38)]
    back = _box([0.09, 0.9, 0.85], [-0.4, 0, 0.9])
    return Manifold.batch_boolean([seat, *legs, back], _union())


def vase() -> Manifold:
    z = np.linspace(0.0, 1.6, 40)
    r = 0.28 + 0.2 * np.sin(z * 2.6 + 0.4) + 0.05 * z
    outer = list(zip(r, z))
    inner = list(zip(r[::-1][:-4] - 0.05, z[::-1][:-4]))
    profile = [(0.0, 0.0)] + outer + [(r[-1] - 0.05, z[-1])] + inner + [(0.0, z[4])]
    return Manifold.revolve(CrossSection([profile]), 64)


def mug() -> Manifold:
    body = Manifold.cylinder(1.0, 0.42, 0.42, 64)
    hollow = Manifold.cylinder(1.0, 0.36, 0.36, 64).translate([0, 0, 0.08])
    handle_ring = Manifold.revolve(CrossSection.circle(0.05, 24).translate([0.25, 0]), 48)
    handle = handle_ring.rotate([90, 0, 0]).translate([0.42, 0, 0.5])
    handle = handle - Manifold.cylinder(1.0, 0.40, 0.40, 64)  # keep only the outer arc
    return (body - hollow) + handle


def ball() -> Manifold:
    """A plain solid ball: the simplest source, with nothing a target's features can grow from."""
    return Manifold.sphere(1.0, 96)


def bowl() -> Manifold:
    """A deep bowl on a flat foot: a thin shell open at the top, a hollow a solid source must
    hollow out into (see ``FitConfig.coverage_facing``)."""
    shell = Manifold.sphere(1.0, 96) - Manifold.sphere(0.9, 96).translate([0, 0, 0.05])
    return shell ^ _box([2.2, 2.2, 1.13], [0, 0, -0.365])  # z from -0.93 (the foot) to 0.2 (the rim)


def torus_knot(p: int = 2, q: int = 3, samples: int = 240, ring: int = 20, tube: float = 0.16) -> Manifold:
    """A (p, q) torus knot tube, built as a mesh directly (genus 1)."""
    t = np.linspace(0, 2 * np.pi, samples, endpoint=False)
    rr = 0.7 + 0.3 * np.cos(q * t)
    curve = np.stack([rr * np.cos(p * t), rr * np.sin(p * t), 0.3 * np.sin(q * t)], axis=1)
    tangent = np.roll(curve, -1, axis=0) - np.roll(curve, 1, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    normal = np.cross(tangent, [0.0, 0.0, 1.0])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    binormal = np.cross(tangent, normal)
    a = np.linspace(0, 2 * np.pi, ring, endpoint=False)
    verts = (curve[:, None, :] + tube * (np.cos(a)[None, :, None] * normal[:, None, :]
                                          + np.sin(a)[None, :, None] * binormal[:, None, :]))
    verts = verts.reshape(-1, 3)
    faces = []
    for i in range(samples):
        for j in range(ring):
            a0, a1 = i * ring + j, i * ring + (j + 1) % ring
            b0, b1 = ((i + 1) % samples) * ring + j, ((i + 1) % samples) * ring + (j + 1) % ring
            faces += [[a0, a1, b0], [a1, b1, b0]]
    from manifold3d import Mesh

    mesh = Mesh(vert_properties=verts.astype(np.float32), tri_verts=np.asarray(faces, dtype=np.uint32))
    m = Manifold(mesh)
    if m.volume() < 0 or m.is_empty():
        raise RuntimeError("torus knot construction failed")
    return m


def _union():
    from manifold3d import OpType

    return OpType.Add


SHAPES = {
    "airplane": airplane,
    "chair": chair,
    "vase": vase,
    "mug": mug,
    "torus_knot": torus_knot,
    "ball": ball,
    "bowl": bowl,
}


def build(name: str, edge: float = EDGE) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices (V, 3) float64, faces (F, 3) int64)`` of one example shape."""
    m = SHAPES[name]().refine_to_length(edge)
    mesh = m.to_mesh()
    return np.asarray(mesh.vert_properties[:, :3], dtype=np.float64), np.asarray(mesh.tri_verts, dtype=np.int64)


def write_obj(path: Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    lines = [f"# sculpt example: {path.stem} ({len(vertices)} vertices, {len(faces)} faces)"]
    lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    path.write_text("\n".join(lines) + "\n")


def main(argv: list[str]) -> int:
    OUT.mkdir(parents=True, exist_ok=True)
    names = argv or list(SHAPES)
    for name in names:
        v, f = build(name)
        write_obj(OUT / f"{name}.obj", v, f)
        sys.stderr.write(f"{name}: {len(v)} vertices, {len(f)} faces\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
