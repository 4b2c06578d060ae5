"""A procedural shape generator for training collections (``sculpt train``).

    python examples/collection.py --count 300 --out data/collection --seed 0

Families: unions of random primitives, revolved profiles, swept tubes (torus knots and
rings), boolean differences, each optionally bent by a random smooth deformation. Every
shape is a closed, oriented manifold (built with manifold3d), refined to even edges, and
written as OBJ. The same seed writes the same files.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from manifold3d import CrossSection, Manifold, OpType

sys.path.insert(0, str(Path(__file__).resolve().parent))
from make_examples import torus_knot, write_obj  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from sculpt_cli.printable.intersect import self_intersections  # noqa: E402


def _primitive(rng: np.random.Generator) -> Manifold:
    kind = rng.integers(3)
    s = rng.uniform(0.25, 0.9, 3)
    if kind == 0:
        m = Manifold.cube(s.tolist(), center=True)
    elif kind == 1:
        m = Manifold.sphere(0.5, 32).scale(s.tolist())
    else:
        m = Manifold.cylinder(float(s[2]), float(s[0] / 2), float(rng.uniform(0.3, 1.0) * s[0] / 2), 32,
                              center=True)
    return m.rotate(rng.uniform(-40, 40, 3).tolist()).translate(rng.uniform(-0.45, 0.45, 3).tolist())


def primitives(rng) -> Manifold:
    parts = [_primitive(rng) for _ in range(rng.integers(1, 5))]
    # chain them so the union is one body: each new part overlaps the previous one
    for i in range(1, len(parts)):
        a, b = parts[i - 1].bounding_box(), parts[i].bounding_box()
        ca = (np.array(a[:3]) + a[3:]) / 2
        cb = (np.array(b[:3]) + b[3:]) / 2
        parts[i] = parts[i].translate((0.6 * (ca - cb)).tolist())
    return Manifold.batch_boolean(parts, OpType.Add)


def revolved(rng) -> Manifold:
    n = 24
    z = np.linspace(0.0, rng.uniform(0.8, 2.0), n)
    k = rng.uniform(0.5, 4.0, 3)
    r = 0.25 + 0.15 * np.sin(k[0] * z + rng.uniform(0, 6)) + 0.1 * np.sin(k[1] * z) + rng.uniform(0, 0.2)
    r = np.clip(r, 0.05, None)
    profile = [(0.0, 0.0)] + list(zip(r, z)) + [(0.0, float(z[-1]))]
    return Manifold.revolve(CrossSection([profile]), 48)


def tube(rng) -> Manifold:
    if rng.random() < 0.5:
        p, q = [(2, 3), (3, 2), (2, 5), (3, 4)][rng.integers(4)]
        return torus_knot(p, q, samples=160, ring=14, tube=float(rng.uniform(0.1, 0.18)))
    ring = Manifold.revolve(CrossSection.circle(float(rng.uniform(0.08, 0.3)), 20).translate([0.6, 0]), 48)
    return ring.scale([1.0, float(rng.uniform(0.5, 1.0)), 1.0])


def boolean(rng) -> Manifold:
    base = Manifold.cube(rng.uniform(0.6, 1.2, 3).tolist(), center=True)
    cut = Manifold.sphere(float(rng.uniform(0.3, 0.55)), 32).translate(rng.uniform(-0.4, 0.4, 3).tolist())
    out = base - cut
    return out if not out.is_empty() and out.volume() > 0.02 else base


FAMILIES = {"primitives": primitives, "revolved": revolved, "tube": tube, "boolean": boolean}


def _bend(m: Manifold, rng) -> Manifold:
    """A random smooth deformation: low-frequency sinusoidal displacements (small enough
    not to fold the surface)."""
    lo = np.array(m.bounding_box()[:3])
    hi = np.array(m.bounding_box()[3:])
    size = float((hi - lo).max())
    freq = rng.uniform(0.3, 1.0, (3, 3)) * 2 * np.pi / size
    phase = rng.uniform(0, 2 * np.pi, 3)
    amp = rng.uniform(0.01, 0.05, 3) * size

    def warp(points):
        p = np.asarray(points, dtype=np.float64)
        return p + amp * np.sin(p @ freq.T + phase)

    return m.warp_batch(warp)


def random_shape(rng: np.random.Generator, edge: float = 0.1) -> tuple[str, np.ndarray, np.ndarray]:
    """``(family, vertices (V, 3), faces (F, 3))`` of one random closed shape."""
    name = list(FAMILIES)[rng.integers(len(FAMILIES))]
    m = FAMILIES[name](rng)
    size = float(np.ptp(np.reshape(m.bounding_box(), (2, 3)), axis=0).max())
    m = m.scale(1.6 / size).refine_to_length(edge)
    if rng.random() < 0.6:
        bent = _bend(m, rng)
        mesh = bent.to_mesh()
        v, f = np.asarray(mesh.vert_properties[:, :3], np.float64), np.asarray(mesh.tri_verts, np.int64)
        if len(self_intersections(v, f)) == 0:  # keep only bends that do not fold the surface
            return name, v, f
    mesh = m.to_mesh()
    return name, np.asarray(mesh.vert_properties[:, :3], np.float64), np.asarray(mesh.tri_verts, np.int64)


def make_collection(out: Path, count: int, seed: int = 0) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    paths = []
    for i in range(count):
        fam, v, f = random_shape(rng)
        p = out / f"{i:04d}_{fam}.obj"
        write_obj(p, v, f)
        paths.append(p)
    return paths


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=300)
    ap.add_argument("--out", type=Path, default=Path("data/collection"))
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    paths = make_collection(args.out, args.count, args.seed)
    sys.stderr.write(f"wrote {len(paths)} shapes to {args.out}\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
