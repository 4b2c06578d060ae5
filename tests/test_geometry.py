"""Geometry on meshes with known answers: areas, volumes, cleaning, metrics."""

import numpy as np
import pytest
import trimesh

from sculpt_cli.errors import InputError
from sculpt_cli.geometry import (
    area_change_fraction,
    clean_mesh,
    edge_distortion,
    flipped_face_fraction,
    frame_distortions,
    normalize_frame,
    sample_surface,
    surface_chamfer,
)
from sculpt_cli.printable import check_solid, place_on_bed, simplify_solid


def test_sampling_is_area_uniform():
    # two triangles, the second with 3x the area of the first
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [10, 0, 0], [13, 0, 0], [10, 1, 0]], float)
    f = np.array([[0, 1, 2], [3, 4, 5]])
    p = sample_surface(v, f, 40_000, seed=0)
    share = np.mean(p[:, 0] >= 10)
    assert abs(share - 0.75) < 0.01
    assert np.all(p[:, 2] == 0)


def test_sampling_is_seeded(sphere):
    a = sample_surface(sphere.vertices, sphere.faces, 100, seed=5)
    b = sample_surface(sphere.vertices, sphere.faces, 100, seed=5)
    c = sample_surface(sphere.vertices, sphere.faces, 100, seed=6)
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_surface_chamfer_known_offset(sphere):
    # a unit sphere vs. one of radius 1.1: every nearest-surface distance is 0.1
    big = sphere.vertices * 1.1
    r = surface_chamfer(sphere.vertices, sphere.faces, big, sphere.faces)
    diag = np.linalg.norm(np.ptp(big, axis=0))
    assert r["chamfer"] == pytest.approx(0.1 / diag, rel=0.08)
    same = surface_chamfer(sphere.vertices, sphere.faces, sphere.vertices, sphere.faces)
    assert same["chamfer"] < 0.002  # the estimator's noise floor


def test_surface_chamfer_with_a_prebuilt_target_gives_the_same_numbers(sphere):
    from sculpt_cli.geometry.metrics import SurfaceReference

    big = sphere.vertices * 1.1
    target = SurfaceReference(big, sphere.faces, samples=2000, reference_samples=20_000, seed=4)
    for va in (sphere.vertices, sphere.vertices * 0.9):
        fresh = surface_chamfer(va, sphere.faces, big, sphere.faces, samples=2000, reference_samples=20_000, seed=3)
        shared = surface_chamfer(va, sphere.faces, big, sphere.faces, samples=2000, reference_samples=20_000, seed=3,
                                 target=target)
        assert shared == fresh
    with pytest.raises(ValueError, match="expected"):  # built for another seed: refused, not silently different
        surface_chamfer(sphere.vertices, sphere.faces, big, sphere.faces, samples=2000, reference_samples=20_000,
                        seed=0, target=target)


def test_clean_mesh_welds_noisy_soup_and_fixes_winding(sphere):
    rng = np.random.default_rng(0)
    soup_v = sphere.vertices[sphere.faces].reshape(-1, 3) + rng.normal(0, 1e-9, (len(sphere.faces) * 3, 3))
    soup_f = np.arange(len(soup_v)).reshape(-1, 3)
    soup_f[::7] = soup_f[::7, ::-1]  # flip every 7th face
    soup_f = np.vstack([soup_f, soup_f[:5]])  # and duplicate a few
    mesh = trimesh.Trimesh(soup_v, soup_f, process=False)
    cleaned, report = clean_mesh(mesh)
    assert len(cleaned.vertices) == len(sphere.vertices)
    assert report.duplicate_faces == 5
    assert report.watertight and cleaned.is_winding_consistent
    assert cleaned.volume == pytest.approx(sphere.volume, rel=1e-6)
    assert report.bodies == 1


def _merge_close_bruteforce(v, tol):
    """Union-find over every pair within ``tol`` (O(V^2)); each cluster numbered by its lowest
    member, in order of that member."""
    parent = list(range(len(v)))

    def root(i):
        while parent[i] != i:
            i = parent[i]
        return i

    for i in range(len(v)):
        for j in range(i + 1, len(v)):
            if np.linalg.norm(v[i] - v[j]) <= tol:
                parent[max(root(i), root(j))] = min(root(i), root(j))
    roots = [root(i) for i in range(len(v))]
    firsts = sorted(set(roots))
    return v[firsts], np.array([firsts.index(r) for r in roots])


@pytest.mark.parametrize("soup", [True, False])
def test_merge_close_matches_bruteforce_on_soups_and_welded_meshes(soup):
    """Vertices within the tolerance merge transitively into their lowest-index member, the
    same whether the KD-tree sees every corner of a triangle soup or (as it does where the
    first rows repeat) only the distinct positions: against all-pairs union-find, with exact
    repeats, near repeats, chains of near points and -0.0 beside 0.0."""
    from sculpt_cli.geometry.clean import _SOUP_PROBE, _merge_close

    rng = np.random.default_rng(3)
    for trial in range(40):
        grid = rng.integers(0, 5, size=(int(rng.integers(2, 60)), 3)) * 0.5
        v = grid[rng.integers(0, len(grid), 150)] if soup else np.unique(grid, axis=0)
        v = v + (rng.random(v.shape) < 0.1) * rng.normal(0, 1e-4, v.shape)  # some moved a little
        if trial % 4 == 0:
            v[0], v[-1] = [-0.0, 0.5, 0.5], [0.0, 0.5, 0.5]
        for tol in (1e-6, 3e-4, 0.6):
            got, ref = _merge_close(v, tol), _merge_close_bruteforce(v, tol)
            assert np.array_equal(got[0], ref[0]) and np.array_equal(got[1], ref[1])
    assert len(v) <= _SOUP_PROBE  # the probe saw every row: repeats in a soup, none otherwise


def test_check_solid_known_volume_and_genus(sphere):
    c = check_solid(sphere.vertices, sphere.faces)
    assert c.printable and c.genus == 0 and c.bodies == 1
    assert c.volume == pytest.approx(4 / 3 * np.pi, rel=0.02)
    torus = trimesh.creation.torus(major_radius=1.0, minor_radius=0.3)
    t = check_solid(torus.vertices, torus.faces)
    assert t.printable and t.genus == 1
    inside_out = check_solid(sphere.vertices, sphere.faces[:, ::-1])
    assert not inside_out.printable
    holed = check_solid(sphere.vertices, sphere.faces[1:])
    assert not holed.watertight and not holed.printable


def test_simplify_keeps_a_solid_and_its_volume():
    s = trimesh.creation.icosphere(subdivisions=5)
    v, f, rec = simplify_solid(s.vertices, s.faces, 2000)
    assert rec["simplified"] and len(f) <= 2100
    c = check_solid(v, f)
    assert c.printable
    assert c.volume == pytest.approx(s.volume, rel=0.02)


def test_place_on_bed_sets_size_and_rests_on_z0(sphere):
    v = place_on_bed(sphere.vertices * 3 + 7, 100.0)
    assert np.ptp(v, axis=0).max() == pytest.approx(100.0)
    assert v[:, 2].min() == pytest.approx(0.0)
    assert abs(v[:, 0].max() + v[:, 0].min()) < 1e-9


def test_flip_and_area_metrics(sphere):
    v, f = sphere.vertices, sphere.faces
    assert flipped_face_fraction(v, v * 2.0, f) == 0.0
    # a flat sheet in the xy plane, mirrored in x: every triangle turns over
    g = np.stack(np.meshgrid(np.arange(4.0), np.arange(4.0), indexing="ij"), -1).reshape(-1, 2)
    sv = np.hstack([g, np.zeros((16, 1))])
    sf = np.array([[i * 4 + j, (i + 1) * 4 + j, i * 4 + j + 1] for i in range(3) for j in range(3)])
    assert flipped_face_fraction(sv, sv * np.array([-1, 1, 1]), sf) == 1.0
    assert area_change_fraction(v, v * 5.0, f) == 0.0  # uniform scale is no change
    squashed = v.copy()
    squashed[v[:, 2] > 0.5, :2] *= 0.01
    assert area_change_fraction(v, squashed, f) > 0.05


def test_frame_distortions_are_the_per_frame_metrics_exactly(sphere):
    from sculpt_cli.geometry.metrics import unique_edges

    v, f = sphere.vertices, sphere.faces
    rng = np.random.default_rng(4)
    frames = np.stack([v * (1 + 0.2 * t) + rng.normal(scale=0.04 * t, size=v.shape) for t in range(1, 6)])
    frames[2, f[0]] = frames[2, f[0, 0]]  # a face collapsed to a point
    frames[3] = frames[2] * np.array([-1.0, 1.0, 1.0])  # mirrored: most faces turn over
    flipped, area, dist = frame_distortions(v, frames, f)
    prev = [v] + list(frames[:-1])
    assert flipped == [flipped_face_fraction(p, x, f) for p, x in zip(prev, frames)]
    assert area == [area_change_fraction(v, x, f) for x in frames]
    assert dist == [edge_distortion(v, x, unique_edges(f)) for x in frames]
    assert flipped[0] < 0.01 < 0.5 < flipped[3] and area[2] > 0 and dist[4] > dist[0] > 0


def test_normalize_frame_roundtrip(sphere):
    fr = normalize_frame(sphere.vertices * 4 + 2)
    n = fr.to_normalized(sphere.vertices * 4 + 2)
    assert np.linalg.norm(np.ptp(n, axis=0)) == pytest.approx(1.0)
    assert np.allclose(fr.to_original(n), sphere.vertices * 4 + 2)


def test_clean_mesh_drops_both_faces_of_a_fin(sphere):
    f = np.vstack([sphere.faces, [[0, 1, 2], [2, 1, 0]]])  # a back-to-back pair glued on
    cleaned, report = clean_mesh(trimesh.Trimesh(sphere.vertices, f, process=False))
    assert report.duplicate_faces == 2
    assert len(cleaned.faces) == len(sphere.faces)
    assert report.watertight


def test_a_shape_of_nothing_but_back_to_back_faces_says_so(sphere):
    # a sphere pressed flat: each face of one half lies on one of the other, wound the other way
    flat = np.c_[sphere.vertices[:, :2], np.zeros(len(sphere.vertices))]
    with pytest.raises(InputError, match="flat.obj: every face has a twin on the same corners facing the other way"):
        clean_mesh(trimesh.Trimesh(flat, sphere.faces, process=False), name="flat.obj")


def test_check_solid_sees_coincident_vertices_as_a_reader_would(sphere):
    # a copy of one face on duplicated (coincident) vertices: manifold3d alone accepts it
    v = np.vstack([sphere.vertices, sphere.vertices[sphere.faces[0]]])
    n = len(sphere.vertices)
    f = np.vstack([sphere.faces, [[n, n + 2, n + 1]]])
    assert not check_solid(v, f).printable


def _trimesh_orientation(v, f):
    """The reference: trimesh's multibody inversion fix, component count, watertightness and
    winding consistency."""
    m = trimesh.Trimesh(v, f, process=False, validate=False)
    trimesh.repair.fix_inversion(m, multibody=True)
    bodies = len(trimesh.graph.connected_components(m.face_adjacency, nodes=np.arange(len(m.faces)), min_len=1))
    return np.asarray(m.faces), bodies, bool(m.is_watertight), bool(m.is_winding_consistent)


def test_bodies_are_turned_outward_as_trimesh_turns_them(sphere):
    """The vectorised orientation pass against trimesh's per-body loop: an inside-out ball
    (reversed), a ball (kept), an open cap (left alone), two boxes sharing an edge (four
    faces on it: not adjacent there, so two bodies), a lone triangle (under 4 faces)."""
    from sculpt_cli.geometry.clean import _orient_bodies

    inside_out = sphere.copy()
    inside_out.invert()
    ball = sphere.copy()
    ball.apply_translation([3.0, 0, 0])
    cap = trimesh.Trimesh(sphere.vertices + [6.0, 0, 0], sphere.faces[40:])
    b1, b2 = trimesh.creation.box(), trimesh.creation.box()
    b2.apply_translation([1.0, 1.0, 0.0])
    boxes = trimesh.util.concatenate([b1, b2])
    boxes.merge_vertices()
    boxes.apply_translation([0, 5.0, 0])
    lone = trimesh.Trimesh([[0, 0, 9.0], [1, 0, 9.0], [0, 1, 9.0]], [[0, 1, 2]])
    for parts in ([inside_out], [ball, cap], [inside_out, ball, cap, lone], [boxes], [boxes, inside_out]):
        m = trimesh.util.concatenate(parts)
        v, f = np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)
        got = _orient_bodies(v, f)
        want = _trimesh_orientation(v, f)
        np.testing.assert_array_equal(got[0], want[0])
        assert got[1:] == want[1:]
    out, bodies, watertight, consistent = _orient_bodies(np.asarray(inside_out.vertices),
                                                         np.asarray(inside_out.faces))
    assert bodies == 1 and watertight and consistent
    assert trimesh.Trimesh(inside_out.vertices, out).volume > 0
    one_flipped = np.asarray(sphere.faces).copy()
    one_flipped[7] = one_flipped[7, ::-1]  # one face against its neighbours
    *_, consistent = _orient_bodies(np.asarray(sphere.vertices, dtype=np.float64), one_flipped)
    assert not consistent and not trimesh.Trimesh(sphere.vertices, one_flipped, process=False).is_winding_consistent


def _cap(mesh: trimesh.Trimesh, below: float) -> trimesh.Trimesh:
    """The faces of ``mesh`` whose centres lie under ``z = below``: an open sheet."""
    cap = trimesh.Trimesh(mesh.vertices, mesh.faces[mesh.triangles_center[:, 2] < below])
    cap.remove_unreferenced_vertices()
    return cap


def test_surface_sides_tells_sheets_from_solids_with_holes():
    """Winding-number sides: a closed sphere and spheres missing 5 % and 15 % of their surface
    face out as wound (1) at every sample, hole rims included; the first holed one wound
    inward is found turned (-1); 60 % and 49 % of a sphere with no thickness (bowls) and a
    relief are sheets (0); a relief beside a closed sphere is a sheet and the sphere is not."""
    from sculpt_cli.geometry.sampling import SurfaceSampler, surface_sides, unit_normals

    sphere = trimesh.creation.icosphere(subdivisions=3)

    def sides(mesh):
        v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
        faces, weights = SurfaceSampler(v, f).barycentric(2000, np.random.default_rng(0))
        points = SurfaceSampler(v, f).points(faces, weights)
        return surface_sides(v, f, points, faces, unit_normals(v, f)[faces])

    holed = _cap(sphere, 0.9)  # a hole of about 5 % of the sphere
    inverted = holed.copy()
    inverted.invert()
    x, y = np.meshgrid(np.linspace(-1, 1, 20), np.linspace(-1, 1, 20))
    corner = (np.arange(19)[:, None] * 20 + np.arange(19)[None, :]).ravel()  # a relief on a 20 x 20 grid
    grid = trimesh.Trimesh(np.stack([x.ravel(), y.ravel(), 0.2 * np.sin(3 * x).ravel()], axis=1),
                           np.concatenate([np.stack([corner, corner + 1, corner + 21], axis=1),
                                           np.stack([corner, corner + 21, corner + 20], axis=1)]))
    assert (sides(sphere) == 1).all()
    assert (sides(holed) == 1).all()
    assert (sides(inverted) == -1).all()
    assert (sides(_cap(sphere, 0.2)) == 0).all()  # 60 % of a sphere
    assert (sides(grid) == 0).all()
    assert (sides(_cap(sphere, 0.0)) == 0).all()  # a hemisphere
    assert (sides(_cap(sphere, 0.7)) == 1).all()  # 85 % of a sphere: a solid whose base is missing
    both = trimesh.util.concatenate([grid, sphere.copy().apply_translation([0, 0, 3])])
    v, f = np.asarray(both.vertices), np.asarray(both.faces)
    point_faces = np.arange(len(f))
    got = surface_sides(v, f, both.triangles_center, point_faces, unit_normals(v, f))
    assert (got[:len(grid.faces)] == 0).all() and (got[len(grid.faces):] == 1).all()


def test_group_medians_match_numpy_per_group():
    from sculpt_cli.geometry.sampling import _group_medians

    rng = np.random.default_rng(3)
    group, values = rng.integers(0, 40, 3000), rng.normal(size=3000)
    group[:5] = 99  # a group of odd size, and one of a single value
    group[5] = 100
    want = np.array([np.median(values[group == g]) for g in group])
    assert np.array_equal(_group_medians(group, values), want)
    assert len(_group_medians(np.zeros(0, int), np.zeros(0))) == 0


def test_only_sheets_that_wind_around_nothing_are_mostly_flat():
    """A relief encloses nothing; a bowl with no thickness, a sphere with a hole and a closed
    sphere do (their winding-number interiors are the bowl, the ball)."""
    from sculpt_cli.geometry.sampling import mostly_flat_sheet, sheet_windings

    def encloses_nothing(v, f):
        return mostly_flat_sheet(sheet_windings(v, f))

    sphere = trimesh.creation.icosphere(subdivisions=3)
    x, y = np.meshgrid(np.linspace(-1, 1, 20), np.linspace(-1, 1, 20))
    corner = (np.arange(19)[:, None] * 20 + np.arange(19)[None, :]).ravel()
    relief = trimesh.Trimesh(np.stack([x.ravel(), y.ravel(), 0.2 * np.sin(3 * x).ravel()], axis=1),
                             np.concatenate([np.stack([corner, corner + 1, corner + 21], axis=1),
                                             np.stack([corner, corner + 21, corner + 20], axis=1)]))
    assert encloses_nothing(relief.vertices, relief.faces)
    for mesh in (sphere, _cap(sphere, 0.2), _cap(sphere, 0.9)):
        assert not encloses_nothing(mesh.vertices, mesh.faces)


def _capped_pyramid(mid=(1.0, 0.0, 0.0)):
    """A closed pyramid whose base triangle (a, d, b) is split by a T-junction: the vertex
    c = ``mid`` on the edge a-b makes the cap (a, b, c), of (nearly) no area."""
    v = np.array([[0, 0, 0], [2, 0, 0], mid, [1, 1, 0], [1, 0.3, 1]], dtype=float)
    a, b, c, d, e = range(5)
    f = np.array([[a, b, c], [b, a, d], [a, c, e], [c, b, e], [b, d, e], [d, a, e]])
    return v, f


def test_clean_mesh_flips_a_cap_away_instead_of_opening_a_slit():
    """A zero-area face of three distinct corners (a T-junction's cap, as CAD exporters and
    booleans leave them) was dropped, which opened the closed pyramid; it is flipped away
    with its neighbour across the long edge instead: closed, same volume, no face without area."""
    v, f = _capped_pyramid()
    assert trimesh.Trimesh(v, f, process=False).is_watertight
    cleaned, report = clean_mesh(trimesh.Trimesh(v, f, process=False))
    assert report.flipped_caps == 1 and report.degenerate_faces == 0, report
    assert cleaned.is_watertight and cleaned.is_winding_consistent
    assert cleaned.volume == pytest.approx(1.0 / 3.0)
    assert cleaned.area_faces.min() > 1e-3


def test_flip_caps_keeps_the_surface_point_for_point():
    """The flip splits the face beyond the cap at the cap's middle corner: the same total area
    and volume, every edge still shared by two faces; a cap with no single face beyond its long
    edge (an open edge) is left as it is."""
    from sculpt_cli.geometry.clean import flip_caps

    v, f = _capped_pyramid()
    f2, flipped = flip_caps(v, f)
    before, after = trimesh.Trimesh(v, f, process=False), trimesh.Trimesh(v, f2, process=False)
    assert flipped == 1 and after.is_watertight and after.is_winding_consistent
    assert after.area == pytest.approx(before.area) and after.volume == pytest.approx(before.volume)
    open_f, none = flip_caps(v, f[[0, 2, 3, 4, 5]])  # the face beyond the cap removed
    assert none == 0 and np.array_equal(open_f, f[[0, 2, 3, 4, 5]])


def test_a_face_that_float32_puts_on_a_line_is_flipped_before_writing(tmp_path):
    """A sliver whose middle corner is off the line by less than float32 resolves (a CAD
    export's, once scaled to size) has area in memory and none in the written file, whose
    readers drop it (sculpt's own check then called a repaired file open). The writer flips
    it away: the file read back is closed and has no face without area."""
    from sculpt_cli.printable import write_mesh

    v, f = _capped_pyramid(mid=(1.0, 1e-9, 0.0))
    v[:, 1] += 1000.0  # far from the origin: float32 rounds the middle corner onto the line
    assert np.cross(v[1] - v[0], v[2] - v[0])[2] != 0  # some area in float64
    assert np.cross(*(v.astype(np.float32)[[1, 2]] - v.astype(np.float32)[0]))[2] == 0  # none in float32
    path = write_mesh(tmp_path / "pyramid.stl", v, f, "stl")
    back = trimesh.load(path, process=False)
    back.merge_vertices()
    tri = back.vertices[back.faces]
    areas = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    assert back.is_watertight and areas.min() > 1e-3
    report = check_solid(*_read(path))
    assert report.printable, report


def _read(path):
    from sculpt_cli.geometry.io import load_mesh

    m = load_mesh(path).mesh
    return m.vertices, m.faces


@pytest.mark.parametrize("seed", range(8))
def test_winding_agreement_turns_the_faces_trimesh_turns(seed):
    """clean_mesh's neighbour-winding pass is trimesh's repair.fix_winding without its numpy
    calls for every face (11.4 of 12.8 s reading a 124k-face scene of 5,062 pieces): the same
    faces turned, on random part soups with faces shuffled, some flipped, some removed."""
    from sculpt_cli.geometry.clean import _agree_winding

    rng = np.random.default_rng(seed)
    parts = [trimesh.creation.icosphere(subdivisions=2), trimesh.creation.torus(3, 1), trimesh.creation.box(),
             trimesh.creation.cylinder(1, 3)]
    mesh = trimesh.util.concatenate([p.apply_translation(rng.normal(0, 5, 3)) for p in parts])
    f = mesh.faces[rng.permutation(len(mesh.faces))]
    if seed % 2:
        f = f[rng.random(len(f)) > 0.05]  # open parts
    flip = rng.random(len(f)) < 0.3
    f[flip] = f[flip][:, ::-1]
    reference = trimesh.Trimesh(mesh.vertices, f.copy(), process=False)
    trimesh.repair.fix_winding(reference)
    ours = _agree_winding(trimesh.Trimesh(mesh.vertices, f.copy(), process=False))
    assert np.array_equal(ours, reference.faces)
    assert trimesh.Trimesh(mesh.vertices, ours, process=False).is_winding_consistent


def test_unique_ints_gives_numpys_unique_values():
    """The sort-based distinct values (numpy 2.3+'s hash table for plain ``np.unique`` of
    integers is several times slower on mesh index arrays) must be ``np.unique``'s, for every
    integer width, shape and size, booleans and the empty array included."""
    from sculpt_cli.geometry._arrays import unique_ints

    rng = np.random.default_rng(3)
    cases = [np.empty(0, dtype=np.int64), np.array([5]), np.array([[2, 2], [2, 2]], dtype=np.int32),
             rng.random(50) > 0.5, rng.integers(-1000, 1000, (300, 3)).astype(np.int16),
             rng.integers(0, 2**40, 10_000), rng.integers(0, 50, (2000, 3)).astype(np.uint32)]
    for a in cases:
        got = unique_ints(a)
        ref = np.unique(a)
        assert got.dtype == ref.dtype and np.array_equal(got, ref)
    floats = rng.random(20)
    assert np.array_equal(unique_ints(np.r_[floats, floats]), np.unique(floats))


def test_three_wide_reductions_give_numpys_values_bit_for_bit():
    """``min3``, ``max3``, ``any3``, ``all3`` and ``norm3`` stand in for numpy's reductions
    over an axis of length 3 (a face's corners, a point's coordinates) in the repair's hot
    paths, which must not change a single output bit: every value must equal numpy's own,
    in float64 and float32, with NaN, infinities, signed zeros, huge and tiny magnitudes."""
    from sculpt_cli.geometry._arrays import all3, any3, max3, min3, norm3

    rng = np.random.default_rng(11)
    x = rng.normal(size=(20_000, 3)) * 10.0 ** rng.integers(-150, 150, (20_000, 1))
    x[:5] = [[np.nan, 1, 2], [np.inf, -np.inf, 0], [-0.0, 0.0, -0.0], [1e-320, 0, 0], [1e154, 1e154, 1e154]]
    with np.errstate(over="ignore"):
        x32 = x.astype(np.float32)  # the huge ones become infinities
    for a in (x, x32, rng.normal(size=(3000, 3, 3)), rng.integers(-9, 9, (500, 3))):
        with np.errstate(all="ignore"):
            assert np.array_equal(min3(a), a.min(axis=1), equal_nan=True)
            assert np.array_equal(max3(a), a.max(axis=1), equal_nan=True)
            if a.ndim == 2 and a.dtype.kind == "f":
                got, ref = norm3(a), np.linalg.norm(a, axis=1)
                assert got.dtype == ref.dtype and np.array_equal(got, ref, equal_nan=True)
    b = rng.random((5000, 3)) > 0.6
    assert np.array_equal(any3(b), b.any(axis=1)) and np.array_equal(all3(b), b.all(axis=1))
    assert any3(np.zeros((0, 3), bool)).shape == (0,) and norm3(np.zeros((0, 3))).shape == (0,)


def test_ring_means_and_vertex_normals_of_a_few_vertices_are_the_whole_meshs_bit_for_bit():
    """Untangling a few crossings on a large mesh asks for a few vertices' neighbour means and
    normals; computing only theirs must give exactly the values of the whole-mesh arrays (the
    same sums in the same order), so an untangle's result does not depend on how it asks."""
    from sculpt_cli.printable.repair import _Rings, _vertex_normals

    m = trimesh.creation.icosphere(subdivisions=3)
    rng = np.random.default_rng(0)
    v = np.asarray(m.vertices) + 0.01 * rng.normal(size=m.vertices.shape)
    f = np.asarray(m.faces, dtype=np.int64)
    f = f[rng.permutation(len(f))]
    v = np.vstack([v, [[5.0, 5.0, 5.0]]])  # a vertex no face uses: its own mean, no normal
    rings = _Rings(f, len(v))
    full_means, full_normals = rings.means(v), _vertex_normals(v, f)
    for idx in (np.arange(len(v)), np.sort(rng.choice(len(v), 37, replace=False)), np.array([len(v) - 1, 0])):
        assert np.array_equal(rings.means(v, idx), full_means[idx])
        assert np.array_equal(_vertex_normals(v, f, idx), full_normals[idx])


def test_enclosed_volume_of_known_solids_and_of_a_surface_with_a_hole(sphere):
    from sculpt_cli.geometry.sampling import enclosed_volume

    box = trimesh.creation.box(extents=[1.0, 2.0, 3.0])
    assert enclosed_volume(box.vertices + 10.0, box.faces) == pytest.approx(6.0, rel=1e-12)  # anywhere
    # the icosphere's volume, a little under the sphere's 4/3 pi
    assert enclosed_volume(sphere.vertices, sphere.faces) == pytest.approx(sphere.volume, rel=1e-12)
    assert 0.98 * 4 / 3 * np.pi < enclosed_volume(sphere.vertices, sphere.faces) < 4 / 3 * np.pi
    assert enclosed_volume(box.vertices, box.faces[:, [0, 2, 1]]) == pytest.approx(-6.0, rel=1e-12)
    assert enclosed_volume(box.vertices, box.faces[1:]) is None  # a face missing: no inside
    assert enclosed_volume(box.vertices, box.faces[:0]) is None
