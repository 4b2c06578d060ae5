"""Self-intersection detection: hand-made cases and the broad phase against brute force."""

import numpy as np
import pytest
import trimesh

from sculpt_cli.printable.intersect import (
    self_intersections,
    self_intersections_bruteforce,
    triangles_intersect,
)


def test_narrow_phase_cases():
    base = np.array([[[0, 0, 0], [2, 0, 0], [0, 2, 0]]], float)
    piercing = np.array([[[0.5, 0.5, -1], [0.5, 0.5, 1], [1.5, 0.5, 1]]], float)
    above = base + [0, 0, 1.0]
    touching_edge = np.array([[[0, 0, 0], [2, 0, 0], [0, 0, 2]]], float)  # shares an edge line
    beside = base + [5, 0, 0.0]
    assert triangles_intersect(base, piercing)[0]
    assert not triangles_intersect(base, above)[0]
    assert not triangles_intersect(base, beside)[0]
    assert not triangles_intersect(base, touching_edge)[0]
    # order does not matter
    assert triangles_intersect(piercing, base)[0]


def test_clean_solids_have_none(sphere):
    assert len(self_intersections(sphere.vertices, sphere.faces)) == 0
    torus = trimesh.creation.torus(1.0, 0.3)
    assert len(self_intersections(torus.vertices, torus.faces)) == 0


def _overlapping_spheres() -> trimesh.Trimesh:
    """Two unit icospheres, the second shifted so their surfaces cross along a circle."""
    a = trimesh.creation.icosphere(subdivisions=2)
    b = a.copy()
    b.apply_translation([0.9, 0.1, 0.05])
    return trimesh.util.concatenate([a, b])


def test_two_overlapping_spheres_match_bruteforce():
    m = _overlapping_spheres()
    fast = self_intersections(m.vertices, m.faces)
    ref = self_intersections_bruteforce(m.vertices, m.faces)
    assert len(ref) > 0
    assert np.array_equal(np.unique(fast, axis=0), np.unique(ref, axis=0))


def test_self_intersecting_deformation_matches_bruteforce():
    s = trimesh.creation.icosphere(subdivisions=2)
    v = s.vertices.copy()
    # push the top cap down through the bottom
    top = v[:, 2] > 0.3
    v[top, 2] -= 1.6
    v[top, 0] += 0.03  # off the mirror symmetry, where crossings would fall exactly on edges
    fast = self_intersections(v, s.faces)
    ref = self_intersections_bruteforce(v, s.faces)
    assert len(ref) > 0
    assert np.array_equal(np.unique(fast, axis=0), np.unique(ref, axis=0))


def test_random_triangle_soup_matches_bruteforce():
    rng = np.random.default_rng(0)
    centers = rng.random((150, 3))
    v = (centers[:, None, :] + rng.normal(0, 0.08, (150, 3, 3))).reshape(-1, 3)
    f = np.arange(450).reshape(-1, 3)
    fast = self_intersections(v, f)
    ref = self_intersections_bruteforce(v, f)
    assert len(ref) > 0
    assert np.array_equal(np.unique(fast, axis=0), np.unique(ref, axis=0))


def _radii(v, f):
    """``(F,)`` each face's largest corner distance from its centre."""
    tri = v[f]
    return np.linalg.norm(tri - tri.mean(axis=1, keepdims=True), axis=2).max(axis=1)


def test_crossings_near_finds_the_pairs_of_the_hot_faces():
    from sculpt_cli.printable.intersect import crossings_near

    m = _overlapping_spheres()
    ref = self_intersections_bruteforce(m.vertices, m.faces)
    hot = np.unique(ref[:, 0])[:10]
    near = crossings_near(m.vertices, m.faces, hot)
    expect = ref[np.isin(ref[:, 0], hot) | np.isin(ref[:, 1], hot)]
    assert np.array_equal(np.unique(near, axis=0), np.unique(expect, axis=0))


@pytest.mark.parametrize("large_cells", [None, 4])
def test_crossings_near_with_a_few_very_large_faces_matches_bruteforce(monkeypatch, large_cells):
    """Faces far larger than the rest (a fold's slivers, a frame's stretched webs) are paired
    by boxes directly rather than entered in every grid cell they span (through ball queries
    as wide as they are, a folded 82k-face sphere with 80 mm slivers exhausted 24 GB); the
    pairs must not change."""
    import trimesh

    from sculpt_cli.printable import intersect
    from sculpt_cli.printable.intersect import FaceBoxes, crossings_near

    if large_cells is not None:  # more of the slivers paired by boxes, fewer through the grid
        monkeypatch.setattr(intersect, "LARGE_FACE_CELLS", large_cells)

    s = trimesh.creation.icosphere(subdivisions=3, radius=10.0)
    v, f = np.array(s.vertices), np.asarray(s.faces)
    top = v[:, 2] > 6.0
    v[top, 2] -= 16.0  # the cap pushed down through the bottom: slivers straddle the cut
    v[top, 0] += 0.3
    boxes = FaceBoxes(v, f)
    radius = _radii(v, f)
    large = np.flatnonzero(radius > 8.0 * np.median(radius))  # the straddling slivers
    assert 0 < len(large) < 0.1 * len(f)
    cells = np.ceil((boxes.hi - boxes.lo) / np.median((boxes.hi - boxes.lo).max(axis=1))).prod(axis=1)
    assert (cells[large] > intersect.LARGE_FACE_CELLS).all() == (large_cells is not None)
    ref = self_intersections_bruteforce(v, f)
    assert np.isin(ref, large).any()  # some crossings involve the large faces
    rng = np.random.default_rng(0)
    for hot in (np.arange(len(f)), np.unique(ref[:, 0])[:15], large[:5],
                rng.choice(len(f), 60, replace=False)):
        near = crossings_near(v, f, hot)
        expect = ref[np.isin(ref[:, 0], hot) | np.isin(ref[:, 1], hot)]
        assert np.array_equal(np.unique(near, axis=0).reshape(-1, 2), np.unique(expect, axis=0).reshape(-1, 2))


def test_crossings_near_over_faces_of_many_sizes_matches_bruteforce():
    """A soup of triangles of every size (one grid cell to many, needles pierced near their
    tips), hot sets of every kind, must give the brute force's pairs (through the ball queries
    this search once made, a reach short of a needle's size missed them)."""
    from sculpt_cli.printable.intersect import FaceBoxes, crossings_near

    rng = np.random.default_rng(7)
    n = 400
    centers = rng.random((n, 3))
    scale = rng.choice([0.005, 0.01, 0.02, 0.04, 0.08, 0.15], size=(n, 1, 1))
    tris = [centers[:, None, :] + scale * rng.normal(size=(n, 3, 3))]
    # needles of many lengths, each pierced near its tip by a small triangle: their centres
    # lie almost a whole needle radius apart, so a reach short of the needle's tier misses them
    for length in np.geomspace(0.02, 0.2, 24):
        needle = np.array([[0.0, -0.01, 0.0], [0.0, 0.01, 0.0], [length, 0.0, 0.0]])
        x, d = 0.97 * length, 0.004
        pin = np.array([[x, -d, -d], [x, d, -d], [x, 0.0, d]])
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))  # a random rotation (or reflection)
        tris.append((np.stack([needle, pin]) @ q.T + rng.random(3))[None].reshape(2, 3, 3))
    v = np.concatenate([t.reshape(-1, 3) for t in tris])
    f = np.arange(len(v)).reshape(-1, 3)
    n = len(f)
    radius = _radii(v, f)
    assert radius.max() > 4 * np.median(radius)  # many sizes
    ref = self_intersections_bruteforce(v, f)
    assert len(ref) > 20
    for hot in (np.arange(n), np.unique(ref[:, 1])[:25], np.argsort(radius)[:30],
                np.argsort(radius)[-30:], rng.choice(n, 50, replace=False)):
        near = crossings_near(v, f, hot)
        expect = ref[np.isin(ref[:, 0], hot) | np.isin(ref[:, 1], hot)]
        assert np.array_equal(np.unique(near, axis=0).reshape(-1, 2), np.unique(expect, axis=0).reshape(-1, 2))


def test_broad_phase_yields_every_overlapping_pair_exactly_once():
    from sculpt_cli.printable.intersect import _candidate_pairs

    rng = np.random.default_rng(3)
    centers = rng.random((120, 3))
    scale = rng.choice([0.02, 0.1, 0.3], size=(120, 1, 1))  # mixed sizes: boxes span 1..many cells
    v = (centers[:, None, :] + rng.normal(0, 1, (120, 3, 3)) * scale).reshape(-1, 3)
    f = np.arange(360).reshape(-1, 3)
    f[0:-1:7, 0] = f[1::7, 1]  # some faces share a vertex with the next: never candidates
    tri = v[f]
    lo, hi = tri.min(axis=1), tri.max(axis=1)
    i, j = np.triu_indices(len(f), k=1)
    shares = (f[i][:, :, None] == f[j][:, None, :]).any(axis=(1, 2))
    overlap = np.all((lo[i] <= hi[j]) & (lo[j] <= hi[i]), axis=1)
    expected = {(a, b) for a, b in zip(i[overlap & ~shares], j[overlap & ~shares])}
    assert len(expected) > 100
    for cell in (0.01, 0.05, 0.2, 2.0):
        pairs = _candidate_pairs(lo, hi, f, cell, 10**8)
        got = [tuple(p) for p in pairs.tolist()]
        assert len(got) == len(set(got))  # no pair twice
        assert set(got) == expected


def test_plane_rejection_agrees_with_the_six_segment_tests():
    """The quick plane test may only skip pairs the exact tests would also call apart:
    random pairs, pairs nearly in one plane, pairs touching at a corner or along an edge."""
    from sculpt_cli.printable.intersect import _edges_cross

    rng = np.random.default_rng(11)
    n = 20_000
    a = rng.normal(size=(n, 3, 3))
    b = a.mean(axis=1, keepdims=True) + rng.normal(size=(n, 3, 3)) * rng.choice([0.3, 1.0, 3.0], (n, 1, 1))
    flat = rng.random(n) < 0.3  # b's corners within 1e-9 .. 1e-3 of a's plane
    nrm = np.cross(a[:, 1] - a[:, 0], a[:, 2] - a[:, 0])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    off = np.einsum("kij,kj->ki", b - a[:, :1], nrm)
    b[flat] -= (off[flat] * (1 - 10.0 ** rng.uniform(-9, -3, (flat.sum(), 1))))[:, :, None] * nrm[flat, None]
    touch = rng.random(n) < 0.2  # share a corner's position (not its index)
    b[touch, 0] = a[touch, rng.integers(0, 3, touch.sum())]
    hit = triangles_intersect(a, b)
    assert np.array_equal(hit, _edges_cross(a, b))
    assert 0.05 < hit.mean() < 0.95  # both outcomes well represented


def test_box_pairs_on_a_grid_match_testing_every_pair():
    """The large faces' box join (a coarse grid, each pair kept in the cell of its overlap's
    low corner) must give exactly the pairs of testing every box against every other, once
    each: boxes of mixed sizes, flat and empty ones, boxes that only touch, overlapping sets,
    and chunks small enough to split a cell's tests."""
    from sculpt_cli.printable.intersect import _box_pairs, _box_pairs_all

    rng = np.random.default_rng(1)
    for trial in range(120):
        n = int(rng.integers(1, 300))
        lo = rng.random((n, 3)) * rng.choice([1.0, 10.0, 100.0])
        hi = lo + rng.choice([0.0, 0.01, 0.1, 1.0, 5.0], size=(n, 1)) * rng.random((n, 3))
        if trial % 4 == 0:  # corners on a lattice: many boxes touch at a face, edge or corner
            lo, hi = np.round(lo), np.round(hi)
            hi = np.maximum(lo, hi)
        a = rng.choice(n, int(rng.integers(0, n + 1)), replace=False)
        b = np.arange(n) if trial % 3 == 0 else rng.choice(n, int(rng.integers(0, n + 1)), replace=False)
        got = _box_pairs(a, b, lo, hi, chunk=int(rng.choice([7, 1000, 4_000_000])))
        ref = _box_pairs_all(a, b, lo, hi)
        pairs = set(zip(got[0].tolist(), got[1].tolist()))
        assert pairs == set(zip(ref[0].tolist(), ref[1].tolist()))
        assert len(pairs) == len(got[0])  # each once


def test_the_near_hot_filter_keeps_every_box_that_meets_a_hot_one():
    """The coarse pre-filter of the crossing search may keep boxes far from the hot ones but
    must never drop one that overlaps a hot box (flat boxes, empty ones and boxes many times
    the grid's cells included), and it must drop most of a large mesh far from a few hot faces."""
    from sculpt_cli.printable.intersect import _box_pairs_all, _near_hot

    rng = np.random.default_rng(2)
    for trial in range(100):
        n = int(rng.integers(1, 3000))
        lo = rng.random((n, 3)) * rng.choice([1.0, 100.0])
        hi = lo + rng.choice([0.0, 0.01, 0.1, 1.0, 30.0], size=(n, 1)) * rng.random((n, 3))
        if trial % 3 == 0:  # all in one plane
            lo[:, 2] = hi[:, 2] = 0.0
        hot = rng.choice(n, int(rng.integers(1, min(n, 50) + 1)), replace=False)
        keep = _near_hot(lo, hi, lo[hot], hi[hot])
        a, _ = _box_pairs_all(np.arange(n), hot, lo, hi)
        assert keep[a].all() and keep[hot].all()
    # a fine sheet of 250k small boxes, 3 hot ones in a corner: almost all dropped
    g = np.stack(np.meshgrid(np.arange(500.0), np.arange(500.0), [0.0], indexing="ij"), axis=-1).reshape(-1, 3)
    lo, hi = g, g + 1.0
    keep = _near_hot(lo, hi, lo[:3], hi[:3])
    assert keep[:3].all() and keep.mean() < 0.01
