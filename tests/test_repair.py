"""Every file repair writes passes check, on deliberately broken inputs built here."""

import json

import numpy as np
import pytest
import trimesh
from typer.testing import CliRunner

from sculpt_cli.cli import app
from sculpt_cli.pipeline.solidify import check_file, repair_file
from sculpt_cli.printable import check_solid, make_printable, self_intersections

from .conftest import write_obj

runner = CliRunner()


def _sphere(sub=3, r=1.0, at=(0, 0, 0)):
    s = trimesh.creation.icosphere(subdivisions=sub, radius=r)
    s.apply_translation(at)
    return s


def _cat(*meshes):
    return trimesh.util.concatenate(list(meshes))


def broken_cases():
    s = _sphere()
    rng = np.random.default_rng(0)
    soup_v = s.vertices[s.faces].reshape(-1, 3) + rng.normal(0, 1e-7, (len(s.faces) * 3, 3))
    soup = (soup_v, np.arange(len(soup_v)).reshape(-1, 3))
    hole = (s.vertices, s.faces[12:])
    flipped_f = s.faces.copy()
    flipped_f[::5] = flipped_f[::5, ::-1]
    inner = _sphere(2, 0.3, (2.5, 0, 0))
    inside_out = _cat(s, trimesh.Trimesh(inner.vertices, inner.faces[:, ::-1], process=False))
    sheet = trimesh.Trimesh([[-0.5, -0.5, 0], [0.5, -0.5, 0], [0.5, 0.5, 0], [-0.5, 0.5, 0]],
                            [[0, 1, 2], [0, 2, 3]], process=False)
    internal_sheet = _cat(s, sheet)
    floating = _cat(s, _sphere(2, 0.2, (3, 0, 0)))
    overlapping = _cat(s, _sphere(3, 0.8, (0.9, 0, 0)))
    deformed = s.vertices.copy()
    top = deformed[:, 2] > 0.3
    deformed[top, 2] -= 1.6
    deformed[top, 0] += 0.03
    return {
        "soup_1e-7_noise": soup,
        "hole": hole,
        "flipped_faces": (s.vertices, flipped_f),
        "inside_out_part": (inside_out.vertices, inside_out.faces),
        "internal_sheet": (internal_sheet.vertices, internal_sheet.faces),
        "floating_part": (floating.vertices, floating.faces),
        "overlapping_bodies": (overlapping.vertices, overlapping.faces),
        "self_intersecting_deformation": (deformed, s.faces),
    }


@pytest.mark.parametrize("name", list(broken_cases()))
def test_repair_writes_a_file_that_passes_check(tmp_path, name):
    v, f = broken_cases()[name]
    src = write_obj(tmp_path / f"{name}.obj", v, f)
    out = tmp_path / f"{name}_fixed.stl"
    result = repair_file(src, out, faces=20_000, size_mm=50.0)
    report = check_file(out)
    assert report["printable"], (name, result["repair"]["actions"], report)
    assert report["self_intersections"] == 0
    assert report["volume_mm3"] > 0
    assert max(report["bbox_mm"]) == pytest.approx(50.0, rel=1e-3)
    # and the CLI agrees, with exit code 0
    r = runner.invoke(app, ["check", str(out), "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)[0]["printable"]


def test_broken_inputs_fail_check_before_repair(tmp_path):
    v, f = broken_cases()["hole"]
    src = write_obj(tmp_path / "hole.obj", v, f)
    r = runner.invoke(app, ["check", str(src)])
    assert r.exit_code == 1


def test_clean_solid_keeps_its_triangles_and_volume():
    s = _sphere(4)
    v, f, rec = make_printable(s.vertices, s.faces, 50_000)
    assert rec.actions == []
    assert np.array_equal(f, s.faces)
    assert check_solid(v, f).volume == pytest.approx(s.volume, rel=1e-6)


def test_remeshed_solid_keeps_its_volume_within_one_percent():
    s = _sphere(4)
    # force the rebuild path on a clean solid: the level set must keep the volume
    v, f, rec = make_printable(s.vertices, s.faces, 40_000, keep_if_valid=False)
    assert rec.after.printable
    assert rec.after.volume == pytest.approx(s.volume, rel=0.01)


def test_small_fold_is_smoothed_in_place_keeping_the_triangles():
    from sculpt_cli.printable import self_intersections

    s = _sphere(sub=3, r=50.0)
    v, f = np.array(s.vertices), np.asarray(s.faces)
    e = float(s.edges_unique_length.mean())
    n = v[0] / np.linalg.norm(v[0])
    t = np.cross(n, [0.0, 0.0, 1.0])
    t /= np.linalg.norm(t)
    v[0] += 1.5 * e * t - 0.1 * e * n  # one vertex tucked under its neighbours' triangles
    assert len(self_intersections(v, f)) > 0
    out_v, out_f, rec = make_printable(v, f, 50_000)
    assert rec.after.printable
    assert np.array_equal(out_f, f)  # same triangles, same connectivity
    assert any("smoothed" in a for a in rec.actions)
    moved = np.linalg.norm(out_v - v, axis=1)
    assert moved.max() < 2 * e and (moved > 0).sum() < 0.1 * len(v)  # a local change
    assert len(self_intersections(out_v, out_f)) == 0


def test_torus_genus_survives_repair():
    t = trimesh.creation.torus(1.0, 0.35)
    holed = t.faces[10:]
    v, f, rec = make_printable(t.vertices, holed, 20_000)
    assert rec.after.printable and rec.after.genus == 1


def test_repair_cli_refuses_overwrite_and_reports_bad_input(tmp_path, sphere_obj):
    out = tmp_path / "o.stl"
    assert runner.invoke(app, ["repair", str(sphere_obj), "--out", str(out)]).exit_code == 0
    r = runner.invoke(app, ["repair", str(sphere_obj), "--out", str(out)])
    assert r.exit_code == 3 and "--force" in r.output
    bad = tmp_path / "bad.stl"
    bad.write_bytes(b"\x00" * 10)
    r = runner.invoke(app, ["repair", str(bad), "--out", str(tmp_path / "x.stl")])
    assert r.exit_code == 3 and "bad.stl" in r.output
    assert not (tmp_path / "x.stl").exists()


def test_closed_oriented_test_sees_holes_and_flipped_faces():
    from sculpt_cli.printable.repair import _closed_oriented

    s = trimesh.creation.icosphere(subdivisions=2)
    assert _closed_oriented(s.faces)
    assert not _closed_oriented(s.faces[1:])  # a hole
    flipped = s.faces.copy()
    flipped[0] = flipped[0, ::-1]
    assert not _closed_oriented(flipped)


@pytest.mark.parametrize("grid", ["level set's lattice", "cubic grid"])
def test_far_signs_match_exact_winding_numbers_on_a_hollow_shell(grid):
    """Far from a closed surface one winding-number query per connected region must give
    the same inside/outside answer as querying every point: a hollow ball (inner wall
    inverted) has three far regions, outside, the wall and the cavity. On the points
    manifold3d's level set evaluates the regions come from the lattice's index grid; on a
    plain cubic grid (whose neighbours are a whole spacing apart) from a KD-tree."""
    import manifold3d

    from sculpt_cli.printable.repair import _far_groups, _lattice_labels, winding_number

    outer = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    inner = trimesh.creation.icosphere(subdivisions=3, radius=0.45)
    inner.invert()
    shell = trimesh.util.concatenate([outer, inner])
    h = 0.05
    if grid == "cubic grid":
        axis = np.arange(-1.3, 1.3 + h / 2, h)
        pts = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    else:
        seen = []
        manifold3d.Manifold.level_set(lambda x, y, z: seen.append((x, y, z)) or -1.0, [-1.3] * 3 + [1.3] * 3, h)
        pts = np.array(seen)
    r = np.linalg.norm(pts, axis=1)
    far = pts[(np.abs(r - 1.0) > 3 * h) & (np.abs(r - 0.45) > 3 * h)]
    assert (_lattice_labels(far, h) is None) == (grid == "cubic grid")
    first, label = _far_groups(far, h)
    got = (winding_number(shell.vertices, shell.faces, far[first]) > 0.5)[label]
    want = winding_number(shell.vertices, shell.faces, far) > 0.5
    assert got.any() and (~got).any()
    np.testing.assert_array_equal(got, want)
    # the rebuild asks for the near points in the same query: one query answers each the same
    near = pts[(np.abs(r - 1.0) <= 3 * h) | (np.abs(r - 0.45) <= 3 * h)]
    first, label = _far_groups(far, h)
    both = winding_number(shell.vertices, shell.faces, np.concatenate([near, far[first]]))
    np.testing.assert_array_equal(both[:len(near)], winding_number(shell.vertices, shell.faces, near))
    np.testing.assert_array_equal(both[len(near):][label] > 0.5, want)


def test_points_beside_samples_include_every_point_within_reach():
    from scipy.spatial import cKDTree

    from sculpt_cli.printable.repair import _beside_samples

    rng = np.random.default_rng(3)
    samples = rng.normal(0, 1, (500, 3))
    points = rng.uniform(-4, 4, (20000, 3))
    near = np.isfinite(cKDTree(samples).query(points, distance_upper_bound=0.3)[0])
    maybe = _beside_samples(points, samples, 0.3)
    assert near.any() and maybe[near].all()
    assert maybe.mean() < 0.5  # and it does leave most far points out


def test_folded_frame_is_rebuilt_within_the_face_budget():
    """A sphere with its top pushed down through its bottom (a blend frame folded over
    itself): the rebuild is printable and simplified to the budget, not left over it."""
    s = trimesh.creation.icosphere(subdivisions=5)
    v = s.vertices * 50
    top = v[:, 2] > 15
    v[top, 2] -= 80
    v[top, 0] += 1.5
    assert not check_solid(v, s.faces).printable
    v2, f2, rec = make_printable(v, s.faces, 6000, thicken=0.5, thicken_cells=0.5)
    assert rec.after.printable and check_solid(v2, f2).printable
    assert len(f2) <= 6000 * 1.05, rec.actions


def test_winding_number_of_one_point_is_an_array():
    from sculpt_cli.printable.repair import _far_groups, winding_number

    s = trimesh.creation.icosphere(subdivisions=2)
    assert winding_number(s.vertices, s.faces, np.array([[0.0, 0.0, 0.0]])).shape == (1,)
    far = np.array([[3.0, 0.0, 0.0], [3.1, 0.0, 0.0]])  # one connected far region
    first, label = _far_groups(far, 0.2)
    assert len(first) == 1 and label.tolist() == [0, 0]
    assert (winding_number(s.vertices, s.faces, far[first]) > 0.5)[label].tolist() == [False, False]


def test_banded_distances_are_exact_where_the_level_set_reads_them():
    """The rebuild's band is 2 (edge + thicken): every grid point within edge + thicken of the
    surface (the only ones a crossed grid edge can end at) must get the exact signed
    distance, and every point its exact inside/outside sign, on a folded closed surface."""
    import point_cloud_utils as pcu

    from sculpt_cli.printable.repair import _signed_distance, winding_number

    s = trimesh.creation.icosphere(subdivisions=5)  # > 5000 faces: the banded path
    v = s.vertices * 50
    top = v[:, 2] > 15
    v[top, 2] -= 80
    v[top, 0] += 1.5  # self-intersecting, closed and oriented
    edge, thicken = 3.0, 1.5
    axis = np.arange(-60.0, 60.0 + 1e-9, edge)
    pts = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    pts = pts + np.random.default_rng(1).uniform(-0.5, 0.5, pts.shape)  # off-lattice too
    got, exact = _signed_distance(v, s.faces, pts, band=2.0 * (edge + thicken), spacing=edge)
    d = np.asarray(pcu.closest_points_on_mesh(pts, v, s.faces)[0]).reshape(-1)
    inside = winding_number(v, s.faces, pts) > 0.5
    want = np.where(inside, d, -d)
    read = d <= edge + thicken
    assert read.sum() > 1000 and exact[read].all()
    np.testing.assert_allclose(got[read], want[read], atol=1e-9)
    np.testing.assert_array_equal(got > 0, inside)


def test_a_small_open_mesh_on_a_large_grid_is_queried_only_near_its_surface():
    """A low-poly mesh on a fine grid (VTK's 2,452-face airplane: 2.2 million grid points, 4 of
    its 10.9 s in exact distance queries) takes the banded path too: exact values within the
    band, and every point's sign the winding number's (an open mesh: no far-sign shortcut)."""
    import point_cloud_utils as pcu

    from sculpt_cli.printable.repair import _signed_distance, winding_number

    s = trimesh.creation.icosphere(subdivisions=3)  # 1,280 faces
    keep = s.vertices[s.faces].mean(axis=1)[:, 2] < 0.9  # a hole at the top: not closed
    v, f = s.vertices * 50, s.faces[keep]
    assert len(f) < 5000
    edge = 1.7
    axis = np.arange(-60.0, 60.0 + 1e-9, edge)
    pts = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    assert len(pts) > 250_000
    got, exact = _signed_distance(v, f, pts, band=2.0 * edge, spacing=edge)
    assert 0.01 < exact.mean() < 0.5  # only the band was queried exactly
    d = np.asarray(pcu.closest_points_on_mesh(pts, v, f)[0]).reshape(-1)
    inside = winding_number(v, f, pts) > 0.5
    read = d <= edge
    assert exact[read].all()
    np.testing.assert_allclose(got[read], np.where(inside, d, -d)[read], atol=1e-9)
    np.testing.assert_array_equal(got > 0, inside)


def test_widening_the_band_reuses_distances_without_changing_them():
    """The repair ladder rebuilds at growing thickening on one grid; the second distance
    pass reuses the first's exact values and signs and must equal a fresh computation."""
    from sculpt_cli.printable.repair import _signed_distance

    s = trimesh.creation.icosphere(subdivisions=5)  # > 5000 faces: the banded path
    pts = np.random.default_rng(0).uniform(-1.5, 1.5, (4000, 3))
    first = _signed_distance(s.vertices, s.faces, pts, band=0.1, spacing=0.03)
    wide, exact = _signed_distance(s.vertices, s.faces, pts, band=0.2, spacing=0.03, known=first)
    fresh, fresh_exact = _signed_distance(s.vertices, s.faces, pts, band=0.2, spacing=0.03)
    np.testing.assert_array_equal(exact, fresh_exact)
    np.testing.assert_allclose(wide[exact], fresh[exact], atol=1e-9)
    np.testing.assert_array_equal(np.sign(wide), np.sign(fresh))
    r = np.linalg.norm(pts, axis=1)
    assert exact.sum() > first[1].sum()  # the wider band computed more points exactly
    clear = np.abs(r - 1.0) > 0.01  # the icosphere is within 0.002 of the unit sphere
    np.testing.assert_array_equal((wide > 0)[clear], (r < 1.0)[clear])


@pytest.mark.parametrize("fmt", ["stl", "obj", "ply", "3mf"])
def test_every_format_round_trips_through_check_and_is_reproducible(tmp_path, fmt):
    s = _sphere(3)
    src = write_obj(tmp_path / "ball.obj", s.vertices, s.faces)
    a, b = tmp_path / f"a.{fmt}", tmp_path / f"b.{fmt}"
    repair_file(src, a, faces=20_000, size_mm=40.0)
    repair_file(src, b, faces=20_000, size_mm=40.0)
    assert a.read_bytes() == b.read_bytes()  # no timestamps or random ids in any format
    report = check_file(a)
    assert report["printable"] and report["faces"] == len(s.faces)
    assert max(report["bbox_mm"]) == pytest.approx(40.0, rel=1e-4)
    # the ball of radius 20 mm, as a 1,280-face icosphere, is within 3 % of the sphere's volume
    assert report["volume_mm3"] == pytest.approx(4 / 3 * np.pi * 20.0**3, rel=0.03)
    if fmt == "3mf":
        loaded = trimesh.load(a)
        assert loaded.units == "millimeter"


def test_genus_is_summed_over_bodies():
    # two separate balls: each has genus 0 (manifold3d's Euler-characteristic genus of the
    # pair would be -1, which means nothing to a user)
    a, b = _sphere(2), _sphere(2, at=(3, 0, 0))
    both = trimesh.util.concatenate([a, b])
    c = check_solid(both.vertices, both.faces)
    assert c.bodies == 2 and c.genus == 0
    torus = trimesh.creation.torus(1.0, 0.3) if hasattr(trimesh.creation, "torus") else None
    if torus is not None:
        two = trimesh.util.concatenate([torus, _sphere(2, at=(4, 0, 0))])
        assert check_solid(two.vertices, two.faces).genus == 1
    # and over a hollow part's surfaces: manifold3d 4 keeps a cavity with its body, whose
    # genus then read -1 for a hollowed ball; a torus hollowed by a ball is still 1
    hollow = _cat(_sphere(3, 2.0), trimesh.Trimesh(a.vertices, a.faces[:, ::-1], process=False))
    c = check_solid(hollow.vertices, hollow.faces)
    assert c.printable and c.bodies == 1 and c.genus == 0
    fat = trimesh.creation.torus(3.0, 1.2)
    holed = _cat(fat, trimesh.Trimesh(a.vertices * 0.5 + [3.0, 0, 0], a.faces[:, ::-1], process=False))
    c = check_solid(holed.vertices, holed.faces)
    assert c.printable and c.bodies == 1 and c.genus == 1


def test_cubes_touching_along_an_edge_get_a_note(tmp_path):
    # manifold3d pairs the shared edge's four half-edges and accepts the mesh, as most
    # slicers do; check says where the surface touches itself with zero width
    from sculpt_cli.printable.solid import shared_edges

    a = trimesh.creation.box((10, 10, 10))
    b = trimesh.creation.box((10, 10, 10))
    b.apply_translation((10, 10, 0))
    pair = trimesh.util.concatenate([a, b])
    assert shared_edges(pair.vertices, pair.faces) == 1
    apart = trimesh.util.concatenate([a, b.copy().apply_translation((1, 0, 0))])
    assert shared_edges(apart.vertices, apart.faces) == 0
    r = runner.invoke(app, ["check", str(write_obj(tmp_path / "edge.obj", pair.vertices, pair.faces)), "--json"])
    report = json.loads(r.stdout)[0]
    assert report["shared_edges"] == 1 and any("shared by more than two faces" in n for n in report["notes"])
    r = runner.invoke(app, ["check", str(write_obj(tmp_path / "apart.obj", apart.vertices, apart.faces)), "--json"])
    assert json.loads(r.stdout)[0]["shared_edges"] == 0 and r.exit_code == 0


def test_pinched_vertices_are_separated_so_no_edge_has_four_faces():
    # two cubes meeting along an edge, each with its own vertices there (as a level set
    # leaves where its surface touches itself): a reader welds them into a four-face edge
    from sculpt_cli.printable.repair import PINCH_SEPARATION, separate_pinches
    from sculpt_cli.printable.solid import shared_edges

    a = trimesh.creation.box((10, 10, 10))
    b = trimesh.creation.box((10, 10, 10))
    b.apply_translation((10, 10, 0))
    pair = trimesh.util.concatenate([a, b])
    v, f = np.asarray(pair.vertices), np.asarray(pair.faces)
    assert shared_edges(v, f) == 1
    v2, moved = separate_pinches(v, f)
    assert moved == 4  # both cubes' two vertices on the shared edge
    assert shared_edges(v2, f) == 0
    step = np.linalg.norm(v2 - v, axis=1)
    diag = np.linalg.norm(np.ptp(v, axis=0))
    assert np.count_nonzero(step) == 4 and np.allclose(step[step > 0], PINCH_SEPARATION * diag)
    after = check_solid(v2, f)
    assert after.printable and after.bodies == 2 and after.volume == pytest.approx(2000, rel=1e-3)
    assert separate_pinches(v2, f)[1] == 0  # nothing left to separate
    # and a repair that rebuilds such a mesh writes no four-face edge either
    rv, rf, rec = make_printable(v, f, 20_000, keep_if_valid=False)
    assert rec.after.printable and shared_edges(rv, rf) == 0


def test_a_pinch_undone_for_a_neighbour_s_crossing_is_parted_alone(monkeypatch):
    """In a frame of the benchmark's Sponza -> Suzanne blend, the level set touched itself at
    a triple point next to a pair of copies; moving the triple's copies apart made triangles
    cross, and undoing the groups around that crossing left the pair on one point too, so the
    file had an edge of four faces. Such a group is now tried again on its own, each copy
    towards its own neighbours' mean. Here the first search (stood in for) blames the two
    cubes' shared edge for a crossing elsewhere."""
    from sculpt_cli.printable import intersect
    from sculpt_cli.printable.repair import separate_pinches
    from sculpt_cli.printable.solid import shared_edges

    a = trimesh.creation.box((10, 10, 10))
    b = trimesh.creation.box((10, 10, 10))
    b.apply_translation((10, 10, 0))
    pair = trimesh.util.concatenate([a, b])
    v, f = np.asarray(pair.vertices), np.asarray(pair.faces)
    real, calls = intersect.crossings_near, []

    def blamed_first(vertices, faces, hot, boxes=None, **k):
        calls.append(len(hot))
        if len(calls) <= 2:  # the first pass's two searches: a crossing at the shared edge
            return np.array([[hot[0], hot[-1]]])
        return real(vertices, faces, hot, boxes, **k)

    monkeypatch.setattr(intersect, "crossings_near", blamed_first)
    v2, moved = separate_pinches(v, f)
    assert moved == 4  # both groups, each on its own retry
    assert shared_edges(v2, f) == 0
    assert len(real(v2, f, np.arange(len(f)))) == 0 and check_solid(v2, f).printable


def test_a_triple_pinch_whose_copies_all_cross_is_parted_with_one_copy_left():
    """A patch of a rebuilt Sponza -> Suzanne frame (tests/data, 110 faces, 100 mm part): two
    cone tips (4 faces each) touch a sheet's vertex (10 faces) at one point, each with its own
    copy there. Moving all three copies, apart or each into its own sheet, makes triangles
    cross, so they stayed on one point and the written file had an edge of four faces. The
    main sheet's copy is now left where it is and the other two are moved: parted, nothing
    crossing."""
    from pathlib import Path

    from sculpt_cli.printable.intersect import crossings_near
    from sculpt_cli.printable.repair import PINCH_SEPARATION, separate_pinches
    from sculpt_cli.printable.solid import shared_edges

    d = np.load(Path(__file__).parent / "data" / "triple_pinch_patch.npz")
    v, f = d["vertices"], d["faces"].astype(np.int64)
    assert shared_edges(v, f) == 1
    v2, moved = separate_pinches(v, f)
    assert moved == 5  # a pair and the triple
    assert shared_edges(v2, f) == 0
    assert len(crossings_near(v2, f, np.arange(len(f)))) == 0
    diag = np.linalg.norm(np.ptp(v, axis=0))
    assert np.linalg.norm(v2 - v, axis=1).max() <= 1.01 * PINCH_SEPARATION * diag  # parted, not reshaped


def test_refinement_keeps_shape_and_volume_far_from_the_origin():
    from sculpt_cli.printable import refine_to_faces

    box = trimesh.creation.box(extents=[40.0, 20.0, 5.0])
    box.apply_translation([1e5 + 0.1234, 2e5 + 0.5678, 0.3])  # a CAD part in machine coordinates
    v, f, length = refine_to_faces(box.vertices, box.faces, 2000)
    assert len(f) >= 2000 and length > 0
    c = check_solid(v, f)
    assert c.printable and c.volume == pytest.approx(4000.0, rel=1e-6)
    np.testing.assert_allclose(v.min(axis=0), box.bounds[0], rtol=0, atol=1e-6)
    np.testing.assert_allclose(v.max(axis=0), box.bounds[1], rtol=0, atol=1e-6)


def test_only_long_edges_are_split_with_longer_than():
    """``longer_than``: only edges over that many times the even mesh's edge are split, the
    surface unchanged; a mesh with none keeps its triangles."""
    from sculpt_cli.printable import refine_to_faces

    box = trimesh.creation.box(extents=[40.0, 20.0, 5.0])
    full = refine_to_faces(box.vertices, box.faces, 2000)[1]
    v, f, length = refine_to_faces(box.vertices, box.faces, 2000, longer_than=3.0)
    edges = np.linalg.norm(v[f] - v[f[:, [1, 2, 0]]], axis=2)
    # manifold3d splits each long edge into equal pieces under the length; the new edges inside
    # a split triangle can be somewhat longer (the diagonal of a 40 x 20 box face: 44.7 before)
    assert length > 0 and edges.max() <= 1.5 * length and 12 < len(f) < len(full) / 3
    c = check_solid(v, f)
    assert c.printable and c.volume == pytest.approx(4000.0, rel=1e-6)
    ball = _sphere(3, 10.0)
    v2, f2, length2 = refine_to_faces(ball.vertices, ball.faces, 200, longer_than=3.0)
    assert length2 > 0 and len(f2) == len(ball.faces)


def test_a_rebuild_that_cannot_be_simplified_is_redone_on_a_coarser_grid(monkeypatch):
    """An open scan-like sheet rebuilds two-sided, about twice the faces its grid was sized
    for; when decimation cannot keep that a solid (seen on a real range scan: 162k faces
    for a 50k budget, every simplification self-intersecting), the rebuild is redone on a
    grid coarse enough to meet the budget instead of writing the oversized mesh."""
    from sculpt_cli.printable import repair

    # a bumpy open cap: a range scan of one side of a ball
    s = _sphere(4, 40.0)
    keep = s.vertices[s.faces].mean(axis=1)[:, 2] > -5.0
    cap = trimesh.Trimesh(s.vertices, s.faces[keep])
    cap.vertices += 0.8 * np.sin(cap.vertices / 4.0)
    budget = 3000
    first = repair.make_printable(cap.vertices, cap.faces, budget)
    assert first[2].after.printable and len(first[1]) <= repair.BUDGET_SLACK * budget

    def refuse(v, f, target_faces, **kw):  # decimation that always breaks the solid
        if len(f) <= target_faces:
            return v, f, {"simplified": False}, None
        return v, f, {"simplified": False, "reason": "every simplification broke the solid"}, None

    monkeypatch.setattr(repair, "simplify_checked", refuse)
    # the first grid sized for the sheet's area alone, as an estimate that misses would size it
    monkeypatch.setattr(repair, "_pilot_growth", lambda *args: 1.0)
    v, f, rec = repair.make_printable(cap.vertices, cap.faces, budget)
    assert rec.after.printable and check_solid(v, f).printable
    assert len(f) <= repair.BUDGET_SLACK * budget, rec.actions
    assert any("coarser grid" in a for a in rec.actions), rec.actions


@pytest.mark.parametrize("zcut", [20.0, -5.0])
def test_an_open_sheet_is_rebuilt_once_on_a_grid_sized_for_its_level_set(monkeypatch, zcut):
    """A sheet's level set has more surface than the sheet (both sides, and a cap across its
    opening): 2-3x on these caps, which a small pilot level set measures. Sized for the
    sheet's area alone, the shallow cap's first
    level set came out over twice the budget and was thrown away for a second, coarser one
    (a 342-face open tube section: 14 s in all, 6.5 of them the first level set)."""
    from sculpt_cli.printable import repair

    s = _sphere(4, 40.0)
    cap = trimesh.Trimesh(s.vertices, s.faces[s.vertices[s.faces].mean(axis=1)[:, 2] > zcut])
    assert 1.5 < repair._pilot_growth(cap.vertices, cap.faces, 0.0) < 3.0
    calls = []
    real = repair.winding_remesh

    def spy(*args, **kw):
        calls.append(args[2])
        return real(*args, **kw)

    monkeypatch.setattr(repair, "winding_remesh", spy)
    budget = 3000
    v, f, rec = repair.make_printable(cap.vertices, cap.faces, budget)
    assert rec.after.printable and check_solid(v, f).printable
    # the pilot (PILOT_FACES), then one level set for the budget
    assert calls[:-1] == [repair.PILOT_FACES] and not any("coarser grid" in a for a in rec.actions), rec.actions
    assert 0.8 * budget <= len(f) <= repair.BUDGET_SLACK * budget


def test_repair_shows_a_spinner_on_a_terminal_only_and_never_on_stdout(tmp_path, sphere_obj, monkeypatch):
    import io

    from rich.console import Console

    from sculpt_cli import cli

    for quiet, expect_spinner in ((False, True), (True, False)):
        buf = io.StringIO()
        monkeypatch.setattr(cli, "err", Console(file=buf, force_terminal=True))
        out = tmp_path / f"q{quiet}.stl"
        r = runner.invoke(app, ["repair", str(sphere_obj), "--out", str(out)] + (["--quiet"] if quiet else []))
        assert r.exit_code == 0, r.output
        assert r.stdout.strip() == str(out)  # stdout: the path only, for pipelines
        assert ("repairing" in buf.getvalue()) is expect_spinner


def test_thinnest_wall_on_shapes_with_known_thickness():
    from sculpt_cli.pipeline.solidify import thinnest_wall

    slab = trimesh.creation.box([10, 10, 2])
    assert thinnest_wall(slab.vertices, slab.faces) == pytest.approx(2.0, rel=1e-3)
    # the same slab far from the origin (CAD coordinates): the float32 ray caster is centred
    assert thinnest_wall(slab.vertices + 1e4, slab.faces) == pytest.approx(2.0, rel=1e-3)
    outer, inner = _sphere(4, 10.0), _sphere(4, 9.0)
    shell = _cat(outer, trimesh.Trimesh(inner.vertices, inner.faces[:, ::-1], process=False))
    assert thinnest_wall(shell.vertices, shell.faces) == pytest.approx(1.0, abs=0.02)
    ball = _sphere(4, 10.0)
    assert thinnest_wall(ball.vertices, ball.faces) == pytest.approx(20.0, rel=0.01)
    open_cap = (ball.vertices, ball.faces[10:])
    assert thinnest_wall(*open_cap) is None  # not a solid: no wall to speak of
    # a pin 0.3 mm across (a rod's far side looks back at its rays) is found as thin
    pin = trimesh.creation.cylinder(radius=0.15, height=20, sections=48)
    assert thinnest_wall(pin.vertices, pin.faces) == pytest.approx(0.3, rel=0.05)


def test_a_pyramid_s_sharp_edges_are_not_thin_walls():
    """Near a convex edge every inward ray is short (it leaves through the next face), though
    nothing there is a wall: a 50 mm triangular pyramid read 0.34 mm, and `sculpt check` told
    its maker most printers would leave it out. Its walls are now the distance through it."""
    from sculpt_cli.pipeline.solidify import check_file, thinnest_wall

    pyramid = trimesh.creation.cone(radius=25, height=50, sections=3)
    wall = thinnest_wall(pyramid.vertices, pyramid.faces)
    assert 5.0 < wall < 50.0
    cone = trimesh.creation.cone(radius=25, height=50, sections=64)
    assert 5.0 < thinnest_wall(cone.vertices, cone.faces) < 50.0
    # a thin plate standing on that pyramid's base is still a thin wall
    plate = trimesh.creation.box([40, 40, 0.2])
    both = _cat(pyramid, trimesh.Trimesh(plate.vertices - [0, 0, 0.3], plate.faces, process=False))
    assert thinnest_wall(both.vertices, both.faces) == pytest.approx(0.2, rel=0.05)


def test_ray_distances_both_ways_see_walls_and_gaps_against_brute_force():
    """Two 3 mm slabs 1 mm apart: inward rays see 3 mm walls; both ways, the facing sides
    see the 1 mm gap, whichever way their normals point (a soup's orientation is unknown)."""
    from sculpt_cli.printable.solid import surface_ray_distances

    lower = trimesh.creation.box([10, 10, 3])
    upper = trimesh.creation.box([10, 10, 3])
    upper.apply_translation([0, 0, 4])
    pair = _cat(lower, upper)
    inward = surface_ray_distances(pair.vertices, pair.faces, 512)
    both = surface_ray_distances(pair.vertices, pair.faces, 512, both_ways=True)
    flipped = surface_ray_distances(pair.vertices, pair.faces[:, ::-1], 512, both_ways=True)
    assert np.allclose(both, flipped)
    # brute force: the sample points' walls and gaps along z, from the same draws
    from sculpt_cli.geometry.sampling import SurfaceSampler

    face, w = SurfaceSampler(pair.vertices, pair.faces).barycentric(512, np.random.default_rng(0))
    z = np.einsum("nk,nk->n", w, pair.vertices[pair.faces[face]][:, :, 2])
    normal_z = np.abs(pair.face_normals[face][:, 2]) > 0.5
    assert normal_z.sum() > 100 and np.allclose(inward[normal_z], 3.0, atol=1e-3)
    expect = np.where(np.isclose(z, 1.5) | np.isclose(z, 2.5), 1.0, 3.0)  # facing sides: the gap
    assert np.allclose(both[normal_z], expect[normal_z], atol=1e-3)


def test_a_few_separate_folds_beyond_the_fraction_are_still_smoothed_in_place():
    """Several small folds on a coarse mesh: more crossing pairs than LOCAL_FRACTION of its
    faces, fewer than LOCAL_MIN_PAIRS. Blend frames of low-poly sources look like this, and
    smoothing keeps their triangles where a rebuild would replace them."""
    from sculpt_cli.printable import self_intersections
    from sculpt_cli.printable.repair import LOCAL_FRACTION, LOCAL_MIN_PAIRS

    s = _sphere(sub=3, r=50.0)
    v, f = np.array(s.vertices), np.asarray(s.faces)
    e = float(s.edges_unique_length.mean())
    for i in range(6):  # six of the icosahedron's original corners, far apart
        n = v[i] / np.linalg.norm(v[i])
        t = np.cross(n, [0.3, 0.5, 0.8])
        t /= np.linalg.norm(t)
        v[i] += 1.5 * e * t - 0.1 * e * n
    pairs = len(self_intersections(v, f))
    assert LOCAL_FRACTION * len(f) < pairs <= LOCAL_MIN_PAIRS
    out_v, out_f, rec = make_printable(v, f, 50_000)
    assert rec.after.printable
    assert np.array_equal(out_f, f)
    assert any("smoothed" in a for a in rec.actions)
    assert len(self_intersections(out_v, out_f)) == 0


def _dipped_lens(dip: float, subdivisions: int = 4):
    """A 40 x 40 x 2 lens whose upper side dips ``dip`` at the centre: past 2 it pokes out
    through the lower side, a thin part turned inside out (the tessellation is rotated so the
    two sides' vertices do not line up, as they do not in blend frames)."""
    from scipy.spatial.transform import Rotation

    s = _sphere(sub=subdivisions, r=20.0)
    v = np.asarray(s.vertices) @ Rotation.from_euler("xyz", [0.3, 0.5, 0.2]).as_matrix().T
    v[:, 2] *= 0.05
    top = v[:, 2] > 0
    v[top, 2] -= dip * np.exp(-(v[top, 0] ** 2 + v[top, 1] ** 2) / 30.0)
    return v, np.asarray(s.faces)


def test_wrong_side_tells_which_way_each_vertex_must_move():
    from sculpt_cli.printable.repair import _wrong_side

    ball = _sphere(sub=3, r=10.0)
    v, f = np.asarray(ball.vertices), np.asarray(ball.faces)
    sign, normal = _wrong_side(v, f, np.arange(len(v)), probe=0.1)
    assert not sign.any()  # a clean ball: every vertex on the right side
    assert np.allclose(normal, v / 10.0, atol=0.02)  # outward unit normals
    # two balls overlapping: the parts of each inside the other must move in
    two = _cat(ball, _sphere(sub=3, r=10.0, at=(12.0, 0, 0)))
    v, f = np.asarray(two.vertices), np.asarray(two.faces)
    sign, _ = _wrong_side(v, f, np.arange(len(v)), probe=0.1)
    gap = np.concatenate([np.linalg.norm(v[:len(ball.vertices)] - [12.0, 0, 0], axis=1),
                          np.linalg.norm(v[len(ball.vertices):], axis=1)]) - 10.0  # < 0: inside the other
    assert (gap < -0.5).any() and (sign[gap < -0.5] == -1).all() and not sign[gap > 0.5].any()
    assert not (sign == 1).any()
    # a lens whose top poked through its bottom: the poking vertices must move out (up),
    # and so must the bottom's vertices above them (down, along their own normals)
    v, f = _dipped_lens(2.4)
    sign, normal = _wrong_side(v, f, np.arange(len(v)), probe=0.05)
    poked = (v[:, 2] < -1.0) & (normal[:, 2] > 0)
    assert poked.any() and (sign[poked] == 1).all()
    assert ((sign == 1) & (normal[:, 2] < 0)).any()
    assert not (sign == -1).any()


def test_a_thin_part_turned_inside_out_is_pushed_apart_in_place():
    """More crossing pairs than smoothing is tried on: the vertices on the wrong side of the
    other sheet are pushed along their normals, a fraction of a millimetre, keeping the
    mesh's triangles where a rebuild would replace them all (and thicken the part)."""
    from sculpt_cli.printable import self_intersections
    from sculpt_cli.printable.repair import (
        LOCAL_FRACTION,
        LOCAL_MIN_PAIRS,
        PUSH_FRACTION,
    )

    v, f = _dipped_lens(2.4)
    pairs = len(self_intersections(v, f))
    assert max(LOCAL_MIN_PAIRS, LOCAL_FRACTION * len(f)) < pairs <= PUSH_FRACTION * len(f)
    out_v, out_f, rec = make_printable(v, f, 50_000)
    assert rec.after.printable and np.array_equal(out_f, f)
    assert any("pushed apart" in a for a in rec.actions), rec.actions
    assert len(self_intersections(out_v, out_f)) == 0
    moved = np.linalg.norm(out_v - v, axis=1)
    assert moved.max() < 0.5 and (moved > 0).sum() < 0.02 * len(v)


def test_a_pleat_left_after_pushing_apart_is_smoothed_in_place():
    """A thin part turned inside out (too many pairs to smooth first) with a few small pleats
    beside it: the push separates the sheets but not the pleats, which are then smoothed,
    and the mesh keeps its triangles (before, it was rebuilt; the README pair's last frame was
    such a case: 109 pairs, 1 left after pushing)."""
    from sculpt_cli.printable import self_intersections

    v, f = _dipped_lens(2.4)
    m = trimesh.Trimesh(v, f, process=False)
    e, normal = float(m.edges_unique_length.mean()), m.vertex_normals
    ring = np.flatnonzero((np.abs(np.linalg.norm(v[:, :2], axis=1) - 8.0) < 1.0) & (v[:, 2] > 0))[:3]
    for i in ring:  # three pleats on the upper side, beside the dip
        t = np.cross(normal[i], [0.3, 0.5, 0.8])
        v[i] += 3.0 * e * t / np.linalg.norm(t) - 0.1 * e * normal[i]
    assert len(self_intersections(v, f)) > len(self_intersections(*_dipped_lens(2.4)))
    out_v, out_f, rec = make_printable(v, f, 50_000)
    assert rec.after.printable and np.array_equal(out_f, f)
    assert any("pushed apart along the normals, then smoothed" in a for a in rec.actions), rec.actions
    assert len(self_intersections(out_v, out_f)) == 0
    assert np.linalg.norm(out_v - v, axis=1).max() < 3.0 * e


def test_many_pleats_left_after_pushing_apart_are_smoothed_too():
    """A thin part turned inside out with thirty pleats beside it: the push separates the
    sheets and leaves more pairs than smoothing is tried on first (the pleats' rims), which are
    smoothed all the same, and the mesh keeps its triangles. Before, only a few pairs left by
    a push were smoothed and this was rebuilt; mug -> torus knot's last frame was such a case
    (190 pairs, 48 after the push, 11 after smoothing, 0 after a second push)."""
    import sculpt_cli.printable.repair as repair
    from sculpt_cli.printable import self_intersections

    v, f = _dipped_lens(2.4)
    m = trimesh.Trimesh(v, f, process=False)
    e, normal = float(m.edges_unique_length.mean()), m.vertex_normals
    ring = np.flatnonzero((np.abs(np.linalg.norm(v[:, :2], axis=1) - 11.0) < 1.5) & (v[:, 2] > 0))
    angle = np.arctan2(v[ring, 1], v[ring, 0])
    for a in np.linspace(-np.pi, np.pi, 30, endpoint=False):  # thirty pleats around the dip
        i = ring[np.argmin(np.abs(np.angle(np.exp(1j * (angle - a)))))]
        t = np.cross(normal[i], [0.3, 0.5, 0.8])
        v[i] += 3.0 * e * t / np.linalg.norm(t) - 0.1 * e * normal[i]
    pairs = self_intersections(v, f)
    few = max(repair.LOCAL_MIN_PAIRS, repair.LOCAL_FRACTION * len(f))
    _, left = repair.untangle(v, f, rounds=repair.PUSH_ROUNDS, patience=1, pairs=pairs, smooth=0.0,
                              push=repair.PUSH_STEP, probe=repair.PUSH_PROBES[0])
    assert len(pairs) > few and len(left) > few  # too many to smooth, before the push and after it
    out_v, out_f, rec = make_printable(v, f, 50_000)
    assert rec.after.printable and np.array_equal(out_f, f), rec.actions
    assert "pushed apart along the normals, then smoothed" in rec.actions[0]
    assert len(self_intersections(out_v, out_f)) == 0
    assert np.linalg.norm(out_v - v, axis=1).max() < 3.0 * e


def test_a_pleat_in_a_thin_tube_is_smoothed_along_the_surface():
    """A patch of a mug -> torus knot frame (tests/data, 383 faces, 100 mm part): two pleats,
    3 crossing pairs, in a tube pressed thin where the knot crosses itself. Smoothing towards
    the neighbours' mean pulls the surface into the side behind it and never lowers the
    count; smoothing within each vertex's tangent plane clears them, moving no vertex more
    than half an edge. Before, that frame was rebuilt (1.2 s, the mug's triangles lost)."""
    from pathlib import Path

    import sculpt_cli.printable.repair as repair
    from sculpt_cli.printable import self_intersections

    d = np.load(Path(__file__).parent / "data" / "pleat_in_a_knotted_tube.npz")
    v, f = d["vertices"], d["faces"].astype(np.int64)
    pairs = self_intersections(v, f)
    assert len(pairs) == 3
    kw = dict(rounds=repair.LOCAL_ROUNDS, patience=repair.LOCAL_PATIENCE, pairs=pairs)
    _, left = repair.untangle(v, f, **kw)
    assert len(left) == 3  # the neighbours' mean: no better
    out, left = repair.untangle(v, f, tangential=True, **kw)
    assert len(left) == 0 and len(self_intersections(out, f)) == 0
    edge = float(np.linalg.norm(v[f[:, [1, 2, 0]]] - v[f], axis=2).mean())
    assert np.linalg.norm(out - v, axis=1).max() < 0.5 * edge
    _, left, how = repair._untangle_in_place(v, f, pairs)  # the ladder ends with it
    assert len(left) == 0 and how.endswith("smoothed along the surface"), how


def test_a_deeper_probe_is_tried_when_the_first_cannot_tell_the_sides(monkeypatch):
    """A lens poked far through itself: probes a tenth of an edge deep see nothing wrong on
    its 68 pairs, probes three tenths deep do, and what they leave is smoothed: the mesh
    keeps its triangles. With the shallow probe only it was rebuilt."""
    import sculpt_cli.printable.repair as repair
    from sculpt_cli.printable import self_intersections

    v, f = _dipped_lens(3.2)
    pairs = self_intersections(v, f)
    assert len(pairs) > repair.LOCAL_MIN_PAIRS
    shallow, _ = repair.untangle(v, f, rounds=repair.PUSH_ROUNDS, patience=1, pairs=pairs, smooth=0.0,
                                 push=repair.PUSH_STEP, probe=repair.PUSH_PROBES[0])
    assert np.array_equal(shallow, v)  # nothing moved
    out_v, out_f, rec = make_printable(v, f, 50_000)
    assert rec.after.printable and np.array_equal(out_f, f), rec.actions
    assert "pushed apart along the normals" in rec.actions[0]
    assert len(self_intersections(out_v, out_f)) == 0
    monkeypatch.setattr(repair, "PUSH_PROBES", repair.PUSH_PROBES[:1])
    _, again, rec = make_printable(v, f, 50_000)
    assert rec.actions[0].startswith("remeshed")


def test_two_bodies_that_overlap_a_little_are_fused_not_nudged_apart():
    """Parts of a model that sink slightly into each other (a CAD assembly exported as
    separate bodies) cross along a short curve, few pairs; the fix that prints as one piece
    is their union, even where the in-place fix would have separated them until they merely
    touch. The union is exact: the spheres' own triangles, cut where they meet."""
    a = _sphere(sub=4, r=10.0)
    b = _sphere(sub=4, r=10.0, at=(19.9, 0.3, 0.2))  # 0.1 deep into each other
    both = _cat(a, b)
    before = check_solid(both.vertices, both.faces)
    assert before.bodies == 2 and 0 < before.self_intersections <= 40
    v, f, rec = make_printable(both.vertices, both.faces, 50_000)
    assert rec.after.printable and rec.after.bodies == 1
    assert rec.actions[0].startswith("joined 2 overlapping bodies by their exact union"), rec.actions
    assert len(f) < 1.1 * len(both.faces)  # not a level set's 50k
    # every vertex of the union lies on one of the two spheres (within their facets' sag, 5e-3)
    gap = np.minimum(np.abs(np.linalg.norm(v, axis=1) - 10.0),
                     np.abs(np.linalg.norm(v - (19.9, 0.3, 0.2), axis=1) - 10.0))
    assert gap.max() < 1e-2


def _box(lo, hi):
    return trimesh.creation.box(bounds=np.array([lo, hi], dtype=float))


def test_an_assembly_of_overlapping_boxes_becomes_their_exact_union():
    """Three closed boxes pushed into each other (CAD bodies exported as one file) cross
    where they overlap; repair joins them by their exact union: the volume of the union to
    float precision, flat faces kept (tens of triangles, not a level set's thousands)."""
    parts = [_box((0, 0, 0), (10, 10, 10)), _box((5, 2, 2), (15, 8, 8)), _box((12, 3, 3), (20, 7, 7))]
    both = _cat(*parts)
    before = check_solid(both.vertices, both.faces)
    assert before.bodies == 3 and before.self_intersections > 0 and not before.printable
    v, f, rec = make_printable(both.vertices, both.faces, 50_000)
    assert rec.after.printable and rec.after.bodies == 1, rec.actions
    assert rec.actions[0].startswith("joined 3 overlapping bodies"), rec.actions
    union_volume = 1000 + 5 * 6 * 6 + 5 * 4 * 4  # the second box's part outside the first, the third's outside the second
    assert rec.after.volume == pytest.approx(union_volume, rel=1e-6)
    assert len(f) < 200


def test_overlapping_bodies_with_a_cavity_are_joined_keeping_the_cavity():
    """A hollow body (an inner wall wound inward) overlapped by another: the cavity belongs to
    the body enclosing it, so the exact union keeps it, filled only where the other body
    reaches into it (it was rebuilt as a level set while manifold3d's bodies left the cavity
    a body of its own)."""
    outer, inner = _box((0, 0, 0), (10, 10, 10)), _box((3, 3, 3), (7, 7, 7))
    inner.invert()
    for other, volume in ((_box((8, 2, 2), (14, 8, 8)), 1000 - 64 + 4 * 6 * 6),  # beside the cavity
                          (_box((5, 4, 4), (14, 6, 6)), 1000 - 64 + 4 * 2 * 2 + 2 * 2 * 2)):  # into it
        mesh = _cat(outer, inner, other)
        before = check_solid(mesh.vertices, mesh.faces)
        assert before.closed_outward and before.self_intersections > 0
        v, f, rec = make_printable(mesh.vertices, mesh.faces, 20_000)
        assert rec.after.printable and check_solid(v, f).printable
        assert rec.actions[0].startswith("joined 2 overlapping bodies"), rec.actions
        assert "(1 body left" in rec.actions[0], rec.actions
        assert rec.after.volume == pytest.approx(volume, rel=1e-9) and rec.after.bodies == 1
        assert np.isclose(v, 3.0).all(axis=1).any()  # the cavity's own corner is still there
        assert len(f) < 100


def test_a_body_inside_another_wound_the_same_way_is_not_printable_and_repair_joins_them():
    """A ball inside a ball, both wound outward, crosses nothing and passed the check as two
    bodies of 4.67 mm3 (the material between counted twice; slicers print it solid or hollow,
    each their own way). It is refused with a note, and repair keeps the outer ball alone: its
    own volume, one body. A hollow ball (the inner wall wound inward) and a ball loose in that
    hollow (winding number 0 around it) are not nested, and stay printable as they are."""
    outer, inner, core = _sphere(3, 1.0), _sphere(3, 0.5), _sphere(3, 0.25)
    nested = _cat(outer, inner)
    check = check_solid(nested.vertices, nested.faces)
    assert check.closed_outward and check.self_intersections == 0
    assert check.nested_bodies == 1 and not check.printable
    v, f, rec = make_printable(nested.vertices, nested.faces, 20_000)
    assert rec.actions[0].startswith("joined 2 overlapping bodies"), rec.actions
    after = check_solid(v, f)
    assert after.printable and after.bodies == 1 and after.nested_bodies == 0
    assert after.volume == pytest.approx(outer.volume, rel=1e-6)  # manifold3d: float32
    hollow = _cat(outer, trimesh.Trimesh(inner.vertices, inner.faces[:, ::-1], process=False))
    captive = _cat(hollow, core)
    for mesh, volume, bodies in ((hollow, outer.volume - inner.volume, 1),
                                 (captive, outer.volume - inner.volume + core.volume, 2)):
        c = check_solid(mesh.vertices, mesh.faces)
        assert c.printable and c.nested_bodies == 0 and c.bodies == bodies
        assert c.volume == pytest.approx(volume, rel=1e-9)
        v, f, rec = make_printable(mesh.vertices, mesh.faces, 20_000)
        assert rec.actions == [] and len(f) == len(mesh.faces)


def test_check_names_a_body_inside_another(tmp_path):
    path = tmp_path / "nested.stl"
    _cat(_sphere(3, 10.0), _sphere(3, 5.0)).export(path)
    report = check_file(path)
    assert not report["printable"]
    assert any(n.startswith("1 body inside another, wound the same way") for n in report["notes"]), report["notes"]


def test_repair_searches_crossings_only_where_they_decide_the_repair():
    """An open or inside-out mesh is rebuilt whatever crosses, so repair's first check skips
    the crossing search (the dearest part of a check on a large scan) and says so with None;
    a closed solid's crossings are counted, since they choose between fixing in place and
    rebuilding."""
    s = _sphere(sub=3, r=50.0)
    v, f = np.asarray(s.vertices).copy(), np.asarray(s.faces)
    _, _, rec_open = make_printable(v, f[5:], 20_000)  # a ball with a hole
    assert rec_open.before.self_intersections is None
    assert rec_open.before.as_dict()["self_intersections"] is None and not rec_open.before.printable
    assert rec_open.after.printable and rec_open.after.self_intersections == 0
    fold, e = v.copy(), float(s.edges_unique_length.mean())
    n = fold[0] / np.linalg.norm(fold[0])
    t = np.cross(n, [0.0, 0.0, 1.0])
    fold[0] += 1.5 * e * t / np.linalg.norm(t) - 0.1 * e * n  # tucked under its neighbours
    _, _, rec_closed = make_printable(fold, f, 20_000)
    assert rec_closed.before.self_intersections == len(self_intersections(fold, f)) > 0
    full = check_solid(fold, f)
    assert check_solid(fold, f, intersections="if_closed").self_intersections == full.self_intersections


def test_a_level_set_far_over_budget_goes_to_a_coarser_grid_at_once(monkeypatch):
    """An open wavy sheet thickened into a wall rebuilds two-sided: twice the area the grid
    was sized for, and more. Past OVERSIZE x the budget that level set is not cleaned,
    checked or decimated at all (on a raw range scan those took 6 of 17 s, for a mesh thrown
    away): the coarser grid comes next, and the result meets the budget."""
    from sculpt_cli.printable import repair

    x, y = np.meshgrid(np.linspace(-40, 40, 61), np.linspace(-40, 40, 61))
    z = 3 * np.sin(x / 6) * np.cos(y / 7)
    v = np.stack([x.ravel(), y.ravel(), z.ravel()], 1)
    idx = np.arange(61 * 61).reshape(61, 61)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    f = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])
    budget = 1500
    seen = []
    real = repair.simplify_checked

    def spy(v, f, target_faces, **kw):
        seen.append(len(f))
        return real(v, f, target_faces, **kw)

    # this sheet's 2 mm wall is under the budget's 4.8 mm cells, so a real repair now takes the
    # finer grid below (the test after this one); here the budget's grid is forced, to test
    # the oversized level set's path on its own
    monkeypatch.setattr(repair, "_wall_to_resolve", lambda *args: float("inf"))
    monkeypatch.setattr(repair, "simplify_checked", spy)
    # and that grid sized for the sheet's area alone (a pilot level set now sizes it for
    # about the budget: the test before)
    monkeypatch.setattr(repair, "_pilot_growth", lambda *args: 1.0)
    out_v, out_f, rec = repair.make_printable(v, f, budget, thicken=1.0)
    assert rec.after.printable and check_solid(out_v, out_f).printable
    assert len(out_f) <= repair.BUDGET_SLACK * budget
    coarser = [a for a in rec.actions if "coarser grid" in a]
    assert coarser and "over 2x the budget" in coarser[0], rec.actions
    assert all(n <= repair.OVERSIZE * budget for n in seen)  # the oversized level set was never decimated
    monkeypatch.undo()
    # the real repair: on the 9.3 mm cells of that coarser grid the 2 mm wall was lace (genus
    # 23, 5,135 mm3); on cells fine enough for it, one solid wall of its area times 2 mm
    out_v, out_f, rec = repair.make_printable(v, f, budget, thicken=1.0)
    check = check_solid(out_v, out_f)
    assert check.printable and check.genus == 0 and check.bodies == 1
    area = float(trimesh.Trimesh(v, f).area)
    assert 2.0 * area < check.volume < 1.25 * 2.0 * area  # with its rounded rim; the lace had 0.38x
    assert len(out_f) <= repair.BUDGET_SLACK * budget


def test_an_over_budget_solid_is_decimated_before_its_crossings_are_searched(monkeypatch):
    """Only the decimated mesh is written, so only it is searched for crossings: the full
    mesh's search (most of a large frame's check) is skipped when the decimation comes out a
    printable solid, with the same result as checking first; a folded mesh whose decimation
    still crosses falls back to the full path and is mended as before."""
    from sculpt_cli.printable import repair, solid
    from sculpt_cli.printable.solid import simplify_checked

    searched = []
    real = solid.self_intersections

    def spy(v, f):
        searched.append(len(f))
        return real(v, f)

    monkeypatch.setattr(solid, "self_intersections", spy)
    s = _sphere(sub=4, r=50.0)  # 5,120 faces
    v, f = np.asarray(s.vertices), np.asarray(s.faces)
    out_v, out_f, rec = repair.make_printable(v, f, 2000)
    assert rec.after.printable and len(out_f) <= 2000
    assert rec.before.self_intersections is None and rec.actions == [f"simplified to {len(out_f)} faces"]
    assert len(f) not in searched  # the full mesh was never searched
    ref_v, ref_f, _, _ = simplify_checked(v, f, 2000)
    np.testing.assert_array_equal(out_f, ref_f)
    np.testing.assert_array_equal(out_v, ref_v)
    # a dent pushed through the opposite wall (still outward, positive volume): its
    # decimation is no solid, so the full mesh is searched after all and the fold mended
    folded = v.copy()
    top = folded[:, 2] > 45
    folded[top, 2] -= 97
    folded[top, 0] += 0.7
    assert check_solid(folded, f).volume > 0
    searched.clear()
    out_v, out_f, rec = repair.make_printable(folded, f, 2000)
    assert len(f) in searched and rec.before.self_intersections > 0
    assert rec.after.printable and check_solid(out_v, out_f).printable
    assert len(out_f) <= 2000 * repair.BUDGET_SLACK


def test_a_flat_sheet_in_a_grid_plane_is_refused_cleanly_not_crashed(tmp_path):
    """A 1 x 1 x 0 plane: its rebuild's field came within rounding of the level along a grid
    plane, and manifold3d's level set died with SIGSEGV (no message, exit 139). Run as a
    real process, so a crash fails this test instead of the test run."""
    import subprocess
    import sys

    plane = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], [[0, 1, 2], [0, 2, 3]])
    plane = plane.subdivide().subdivide().subdivide()
    src = tmp_path / "plane.stl"
    plane.export(src)
    out = tmp_path / "plane_solid.stl"
    r = subprocess.run([sys.executable, "-m", "sculpt_cli", "repair", str(src), "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 3, (r.returncode, r.stderr[-500:])
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "plane.stl" in lines[0] and "encloses no volume" in lines[0]
    assert "--min-wall" in lines[0]  # says how to print it
    assert not out.exists()
    # with a wall it prints as a plate that thick (scaled back to 100 mm with its rim)
    r = subprocess.run([sys.executable, "-m", "sculpt_cli", "repair", str(src), "--out", str(out),
                        "--min-wall", "2"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, (r.returncode, r.stderr[-500:])
    plate = trimesh.load(out)
    assert check_solid(plate.vertices, plate.faces).printable
    assert np.ptp(plate.vertices, axis=0) == pytest.approx([100, 100, 2 * 100 / 102], rel=0.02)
    assert plate.volume == pytest.approx(100 * 100 * 2 * (100 / 102) ** 3, rel=0.05)


@pytest.mark.parametrize("thickness_mm", [0.2, 1.0])
def test_a_thin_plate_with_a_hole_rebuilds_as_a_solid_plate(tmp_path, thickness_mm):
    """A 100 x 100 mm plate thinner than the rebuild's grid cells, with a hole: manifold3d's
    level set moved none of its grid points onto the surface before its table filled, and
    read before the start of an array (SIGSEGV, exit 139); on coarser cells than the plate is
    thick it made lace (genus 1,681, 60 % of the 1 mm plate's volume). A real process, as
    above. The 1 mm plate is rebuilt on a grid fine enough for it; the 0.2 mm one, thinner
    than the finest grid allowed (a third of the budget's cells) keeps, is thickened until
    that grid keeps it, and says so."""
    import subprocess
    import sys

    box = trimesh.creation.box((100, 100, thickness_mm)).subdivide().subdivide().subdivide()
    src = tmp_path / "plate.stl"
    trimesh.Trimesh(box.vertices, box.faces[3:]).export(src)  # three triangles missing
    out = tmp_path / "plate_fixed.stl"
    r = subprocess.run([sys.executable, "-m", "sculpt_cli", "repair", str(src), "--out", str(out),
                        "--faces", "20000", "--size", "0", "--json"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, (r.returncode, r.stderr[-500:])
    actions = " ".join(json.loads(r.stdout)["repair"]["actions"])
    plate = trimesh.load(out)
    check = check_solid(plate.vertices, plate.faces)
    assert check.printable and check.genus == 0 and check.bodies == 1
    size = np.ptp(plate.vertices, axis=0)
    assert size[:2] == pytest.approx([100, 100], abs=1.5)
    if thickness_mm >= 1.0:
        assert "thickened" not in actions
        assert check.volume == pytest.approx(100 * 100 * thickness_mm, rel=0.03)
    else:
        assert "thickened" in actions and thickness_mm < size[2] < 1.2


def test_a_thin_part_whose_refined_rebuild_fails_is_rebuilt_thickened_on_the_budget_s_grid(monkeypatch):
    """Where every rung of the refined grid still crosses itself (robosuite's GR1 waist, thin CAD
    shells, was refused: "could not be made a printable solid"), the budget's coarser grid
    rebuilds it thickened by half its cell: a solid a little thicker than the file, not an
    error (nor the budget grid's unthickened fragments of the shells)."""
    import math

    from sculpt_cli.printable import repair

    real = repair._rebuild

    def refined_fails(v0, f0, target_faces, grid_faces, thicken, thicken_cells, oversize=None,
                      feature=math.inf):
        v, f, actions, after, simplify = real(v0, f0, target_faces, grid_faces, thicken, thicken_cells,
                                              oversize=oversize, feature=feature)
        if math.isfinite(feature):  # as if its crossings had not been undone
            after = repair.SolidCheck("NoError", True, after.volume, 1, after.volume, 0, len(f), 31)
        return v, f, actions, after, simplify

    monkeypatch.setattr(repair, "_rebuild", refined_fails)
    box = trimesh.creation.box((100, 100, 1.0)).subdivide().subdivide().subdivide()
    v, f, rec = make_printable(box.vertices, box.faces[3:], 20000)  # three triangles missing
    actions = " ".join(rec.actions)
    assert "grid refined" in actions and "rebuilt on the face budget's grid" in actions
    check = check_solid(v, f)
    assert rec.after.printable and check.printable and check.bodies == 1 and check.genus == 0
    edge = repair.grid_edge(box.vertices, box.faces, 20000)
    assert np.ptp(v, axis=0)[2] == pytest.approx(1.0 + edge, rel=0.15)  # half a cell on each side


def test_placing_a_repaired_mesh_undoes_crossings_its_stored_coordinates_have():
    """`repair` checked a rebuild in 64-bit coordinates before scaling it to --size, and
    `check` of the written file (32-bit) found crossing pairs: a tiago gripper finger's rebuild,
    scaled 98.98 -> 100 mm, wrote 4. Placing now checks the coordinates as stored and undoes
    such crossings in place (two balls just pushed into each other stand in for them here)."""
    from sculpt_cli.printable.repair import RepairRecord, place_repaired

    a = trimesh.creation.icosphere(3, radius=30)
    b = trimesh.creation.icosphere(3, radius=20)
    b.apply_translation((0, 0, 50 - 0.3))
    v = np.vstack([a.vertices, b.vertices]) * 0.99
    f = np.vstack([a.faces, b.faces + len(a.vertices)])
    stored = lambda x: x.astype(np.float32).astype(np.float64)  # noqa: E731
    rec = RepairRecord(after=check_solid(v, f, intersections=False))
    assert len(self_intersections(stored(place_repaired(v, RepairRecord(after=rec.after), 100.0)), f)) > 0
    placed = place_repaired(v, rec, 100.0, f)
    assert rec.after.printable and "32-bit coordinates" in " ".join(rec.actions)
    assert len(self_intersections(stored(placed), f)) == 0
    assert np.ptp(placed, axis=0).max() == pytest.approx(100.0, abs=0.01)


def test_the_level_set_s_seed_ball_never_reaches_the_result():
    """Every level set starts with a seed ball below the grid (so manifold3d moves a vertex
    before it meets a thin sheet); it is dropped, leaving exactly the mesh's own bodies."""
    from sculpt_cli.printable import repair

    ball = trimesh.creation.icosphere(subdivisions=3)
    v, f, edge = repair.winding_remesh(ball.vertices, ball.faces, 5000)
    assert v[:, 0].min() > ball.vertices[:, 0].min() - 2 * edge
    assert trimesh.Trimesh(v, f).body_count == 1
    assert trimesh.Trimesh(v, f).volume == pytest.approx(ball.volume, rel=0.02)


def test_a_decimation_s_few_crossings_are_smoothed_not_given_up():
    """A decimation that folds a few triangles through each other was thrown away for gentler
    ones, then for a rebuild on a coarser grid: the benchmark's folded 82k-face frame, rebuilt as
    blend rebuilds frames, decimated to its 50k budget with 10 crossing pairs and ended at 39k
    faces from a second level set, in 6 s instead of 4."""
    from sculpt_cli.printable.solid import MEND_MAX_MOVE, _mend_crossings

    ball = trimesh.creation.icosphere(4, radius=50)
    limit = MEND_MAX_MOVE * np.linalg.norm(np.ptp(ball.vertices, axis=0))
    for reach, mendable in ((1.6, True), (2.2, False)):  # a vertex pulled past its neighbour
        v = ball.vertices.copy()
        v[0] += (v[ball.vertex_neighbors[0][0]] - v[0]) * reach
        before = check_solid(v, ball.faces)
        assert before.closed_outward and before.self_intersections > 0
        v2, after, mended = _mend_crossings(v, ball.faces, before)
        if mendable:
            assert mended == before.self_intersections and after.printable
            assert len(self_intersections(v2, ball.faces)) == 0  # the brute-force search agrees
            assert np.linalg.norm(v2 - v, axis=1).max() <= limit
        else:  # mending would move a vertex too far: the decimation is left to fail as before
            assert mended == 0 and not after.printable and np.array_equal(v2, v)

    s = trimesh.creation.icosphere(subdivisions=6)
    folded = s.vertices * 50
    top = folded[:, 2] > 15
    folded[top, 2] -= 80
    folded[top, 0] += 1.5
    # its level set (81k faces) decimated to the budget, not rebuilt on a coarser grid: with
    # manifold3d 4 it was, until the decimations were freed of their degenerate triangles
    # (:func:`without_degenerates`) and the specks of void inside the fold were dropped
    out_v, out_f, rec = make_printable(folded, s.faces, 50_000, thicken=0.5, thicken_cells=0.5)
    assert rec.simplify["simplified"] and rec.simplify["from_faces"] > 50_000
    assert rec.after.printable and check_solid(out_v, out_f).printable
    assert rec.simplify.get("crossings_smoothed", 0) > 0
    assert not any("coarser grid" in a for a in rec.actions) and len(out_f) <= 50_000 * 1.05


def _hollow_ball(outer_r: float, inner_r: float, drop_faces: int = 0) -> trimesh.Trimesh:
    """A hollow ball as a hollowed print exports it: the cavity's wall faces inward; with
    ``drop_faces`` triangles missing from the outer wall."""
    outer, inner = _sphere(4, outer_r), _sphere(4, inner_r)
    shell = _cat(trimesh.Trimesh(outer.vertices, outer.faces[drop_faces:], process=False),
                 trimesh.Trimesh(inner.vertices, inner.faces[:, ::-1], process=False))
    return shell


def test_a_hollow_part_keeps_its_cavity():
    """Every closed body used to be turned outward, the cavity's wall too: a hollow ball read as
    two overlapping balls (1,020,260 mm3 for a 24,679 mm3 shell), and its repair dropped the
    cavity as a 'speck' of negative volume, printing a solid ball."""
    from sculpt_cli.geometry import load_mesh  # noqa: F401  (cleaning is load's)
    from sculpt_cli.geometry.clean import clean_mesh

    shell = _hollow_ball(50.0, 44.0)
    expect = _sphere(4, 50.0).volume - _sphere(4, 44.0).volume
    cleaned, report = clean_mesh(shell)
    assert report.flipped_faces == 0
    check = check_solid(cleaned.vertices, cleaned.faces)
    assert check.printable and check.volume == pytest.approx(expect, rel=1e-6)
    # an inside-out part is still turned outward when nothing holds it
    flipped, report = clean_mesh(trimesh.Trimesh(shell.vertices, shell.faces[:, ::-1], process=False))
    assert check_solid(flipped.vertices, flipped.faces).volume == pytest.approx(expect, rel=1e-6)
    # with holes in its outer wall it is rebuilt, and the rebuild keeps the hollow
    holed, _ = clean_mesh(_hollow_ball(50.0, 44.0, drop_faces=5))
    out_v, out_f, rec = make_printable(holed.vertices, holed.faces, 20_000)
    after = check_solid(out_v, out_f)
    assert rec.after.printable and after.printable
    assert after.volume == pytest.approx(expect, rel=0.1)  # a solid ball would be 4.3x that


def test_specks_of_void_inside_a_body_are_filled_and_loose_specks_dropped():
    """A thickened level set leaves tiny voids inside a fold. manifold3d 4's ``decompose``
    keeps a cavity with the body around it, so they were no longer bodies of their own: none
    was dropped, no decimation of the rebuild stayed a solid, and the benchmark's folded frame
    was rebuilt again on a coarser grid (13.7 s against 4.0 s). A real cavity stays."""
    from sculpt_cli.printable.repair import SPECK_FRACTION, drop_specks

    ball = _sphere(4, 50.0)
    void = _sphere(1, 1.0, (10.0, 0, 0))  # 4 mm3 against the ball's 523,000: a speck of void
    loose = _sphere(1, 1.0, (80.0, 0, 0))  # a speck outside
    cavity = _sphere(3, 30.0, (-5.0, 0, 0))  # a real hollow: 21 % of the ball
    assert void.volume < SPECK_FRACTION * ball.volume < cavity.volume
    mesh = _cat(ball, trimesh.Trimesh(void.vertices, void.faces[:, ::-1], process=False), loose,
                trimesh.Trimesh(cavity.vertices, cavity.faces[:, ::-1], process=False))
    v, f, dropped = drop_specks(mesh.vertices, mesh.faces)
    assert dropped == 2
    assert len(f) == len(ball.faces) + len(cavity.faces)
    after = check_solid(v, f)
    assert after.printable and after.volume == pytest.approx(ball.volume - cavity.volume, rel=1e-9)
    assert np.abs(v).max() <= 50.0 + 1e-9  # the loose speck's vertices went with it
    # nothing to drop: the mesh comes back as it was
    v2, f2, none = drop_specks(v, f)
    assert none == 0 and v2 is v and f2 is f


def _relief(n: int = 40) -> trimesh.Trimesh:
    """A height field: a hill and a ripple on an ``n`` x ``n`` grid, an open sheet."""
    x, y = np.meshgrid(np.linspace(-1, 1, n), np.linspace(-1, 1, n))
    z = 0.25 * np.exp(-((x - 0.3) ** 2 + (y + 0.2) ** 2) * 6) + 0.15 * np.sin(3 * x) * np.cos(2 * y)
    c = (np.arange(n - 1)[:, None] * n + np.arange(n - 1)[None, :]).ravel()
    faces = np.concatenate([np.stack([c, c + 1, c + n + 1], axis=1), np.stack([c, c + n + 1, c + n], axis=1)])
    return trimesh.Trimesh(np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1), faces)


def test_a_relief_is_refused_not_rebuilt_as_a_perforated_skin(tmp_path):
    """A relief (a height field, an open sheet that encloses nothing): its winding number is
    about 1/2 all along its back, so a level set made a "printable" skin riddled with holes
    (genus 136 at 60 x 60). Now it is refused with the way to print it, as a flat sheet is,
    and with --min-wall it prints as a solid wall of no genus; check says the same."""
    from sculpt_cli.errors import InputError

    src = tmp_path / "relief.stl"
    _relief().apply_scale(30.0).export(src)  # 60 mm across
    with pytest.raises(InputError, match="relief.stl: encloses no volume.*--min-wall"):
        repair_file(src, tmp_path / "out.stl")
    assert not (tmp_path / "out.stl").exists()
    result = repair_file(src, tmp_path / "wall.stl", min_wall_mm=2.0)
    wall = trimesh.load(tmp_path / "wall.stl")
    after = check_solid(wall.vertices, wall.faces)
    assert after.printable and after.genus == 0 and result["repair"]["after"]["bodies"] == 1
    [note] = check_file(src)["notes"]
    assert "open sheet with nothing to enclose" in note and "--min-wall" in note


def test_check_says_a_curved_sheet_is_filled_by_repair_and_how_to_keep_it_a_shell(tmp_path):
    """A bowl with no thickness (60 % of a sphere) is an open sheet whose repair fills what it
    curves around; check says so, and that --min-wall keeps the sheet itself."""
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=20.0)
    bowl = trimesh.Trimesh(sphere.vertices, sphere.faces[sphere.triangles_center[:, 2] < 4.0])
    bowl.remove_unreferenced_vertices()
    src = tmp_path / "bowl.stl"
    bowl.export(src)
    [note] = check_file(src)["notes"]
    assert "open sheet" in note and "fills what it curves around" in note and "--min-wall" in note
    holed = trimesh.Trimesh(sphere.vertices, sphere.faces[sphere.triangles_center[:, 2] < 18.0])
    holed.export(tmp_path / "holed.stl")  # a solid with a hole, not a sheet
    [note] = check_file(tmp_path / "holed.stl")["notes"]
    assert note.startswith("not a closed solid")


def test_a_simplified_solid_has_no_vertices_that_a_reader_welds_into_a_four_face_edge(monkeypatch):
    # a downloaded teapot's rebuild, simplified from 98k to 50k faces, came back with two pairs
    # of distinct vertices at one position: a reader welds them, and an edge has four faces.
    # Stand-in for that output: two cubes meeting along an edge, each with its own vertices there
    import sculpt_cli.printable.solid as solid
    from sculpt_cli.printable.solid import shared_edges, simplify_checked

    a = trimesh.creation.box(extents=[10, 10, 10])
    b = a.copy()
    b.apply_translation([10, 10, 0])
    pair = trimesh.util.concatenate([a, b])
    v, f = np.asarray(pair.vertices), np.asarray(pair.faces)
    assert shared_edges(v, f) == 1 and check_solid(v, f).printable  # manifold by index, not by position
    monkeypatch.setattr(solid.fast_simplification, "simplify",
                        lambda *a, **k: (v.astype(np.float32), f.astype(np.int32)))
    big = trimesh.creation.icosphere(subdivisions=4)
    v2, f2, record, checked = simplify_checked(big.vertices, big.faces, 1000)
    assert record["simplified"] and checked.printable
    as_read = v2.astype(np.float32).astype(np.float64)  # what an STL reader gets back
    assert shared_edges(as_read, f2) == 0
    assert check_solid(as_read, f2).printable


def test_crossings_the_level_set_leaves_are_untangled_instead_of_failing_every_rung(monkeypatch):
    # manifold3d's level set of a soup of 668 touching parts (a downloaded STL) left 9, 5 and 2
    # crossing pairs on the three rungs of the rebuild: each failed, and so did the repair.
    # Stand-in for such a level set: a closed ball with one vertex dragged over its neighbour
    import sculpt_cli.printable.repair as repair

    ball = trimesh.creation.icosphere(subdivisions=4, radius=50)
    v, f = np.array(ball.vertices), np.array(ball.faces)
    v[0] += 1.5 * (v[ball.vertex_neighbors[0][0]] - v[0])
    folded = check_solid(v, f)
    assert folded.closed_outward and folded.self_intersections == 4
    monkeypatch.setattr(repair, "winding_remesh", lambda *a, **k: (v.copy(), f.copy(), 2.0))
    holed = trimesh.creation.icosphere(subdivisions=3, radius=50)
    out_v, out_f, rec = make_printable(holed.vertices, holed.faces[1:], 50_000)  # open: rebuilt
    assert rec.after.printable and check_solid(out_v, out_f).printable
    assert "untangled 4 crossing triangle pair(s) the level set left" in rec.actions
    assert np.linalg.norm(out_v - v, axis=1).max() < 0.02 * np.linalg.norm(np.ptp(v, axis=0))


def test_an_open_mesh_wound_inside_out_is_turned_and_repaired_like_the_same_mesh_wound_outward(tmp_path):
    # a downloaded Utah teapot (open patches, every face wound inward: winding number -1 inside)
    # was refused by repair as "encloses no volume": cleaning turns only closed bodies by volume
    from sculpt_cli.geometry import load_mesh

    ball = trimesh.creation.icosphere(subdivisions=3, radius=20)
    open_faces = ball.faces[3:]  # a hole: no volume to turn it by
    outward = write_obj(tmp_path / "outward.obj", ball.vertices, open_faces)
    inward = write_obj(tmp_path / "inward.obj", ball.vertices, open_faces[:, ::-1])
    assert load_mesh(outward).report.flipped_faces == 0
    turned = load_mesh(inward)
    assert turned.report.flipped_faces == len(open_faces)
    # a sheet facing down at z = 1 (a negative signed volume, so it is asked) has no inside to face away from
    sheet = write_obj(tmp_path / "sheet.obj", [[0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], [[0, 2, 1], [0, 3, 2]])
    assert load_mesh(sheet).report.flipped_faces == 0
    volumes = []
    for src in (outward, inward):
        report = repair_file(src, tmp_path / f"{src.stem}.stl")
        assert report["repair"]["after"]["printable"]
        volumes.append(report["repair"]["after"]["volume"])
    assert volumes[1] == pytest.approx(volumes[0], rel=1e-6)
    # a third of its faces gone, the surface winds around an inward ball's points by about -0.35
    holey = open_faces[np.random.default_rng(0).random(len(open_faces)) > 0.33]
    out_report = repair_file(write_obj(tmp_path / "holey_out.obj", ball.vertices, holey), tmp_path / "ho.stl")
    in_src = write_obj(tmp_path / "holey_in.obj", ball.vertices, holey[:, ::-1])
    assert load_mesh(in_src).report.flipped_faces == len(holey)
    in_report = repair_file(in_src, tmp_path / "hi.stl")
    assert in_report["repair"]["after"]["volume"] == pytest.approx(out_report["repair"]["after"]["volume"], rel=1e-6)


def test_a_solid_kept_as_it_is_is_not_simplified_up_to_keep_up_to():
    ball = trimesh.creation.icosphere(subdivisions=4, radius=20)  # 5,120 faces, a printable solid
    v, f, rec = make_printable(ball.vertices, ball.faces, 1000)
    assert len(f) <= 1050 and rec.simplify["simplified"]
    v, f, rec = make_printable(ball.vertices, ball.faces, 1000, keep_up_to=len(ball.faces))
    assert len(f) == len(ball.faces) and not rec.simplify.get("simplified") and rec.after.printable
    v, f, rec = make_printable(ball.vertices, ball.faces, 1000, keep_up_to=2000)  # over it: to the budget
    assert len(f) <= 1050


def _pleated(mesh, R=5.0, k=0.45, h=0.6):
    """``mesh``'s vertices with a pleat pressed into each pole (a fold of the surface over
    itself, as decimation leaves across a thin wall): crossing pairs smoothing undoes."""
    v = np.array(mesh.vertices, dtype=np.float64)
    for sign in (1.0, -1.0):
        r = np.hypot(v[:, 0], v[:, 1])
        m = (sign * v[:, 2] > 0) & (r < R)
        w = np.cos(np.pi * r[m] / (2 * R)) ** 2
        v[m, 0] -= k * R * np.sin(np.pi * v[m, 0] / R) * w  # folded over along x ...
        v[m, 2] += sign * h * np.sin(np.pi * v[m, 0] / R) * w  # ... and its layers lifted apart
    return v


def test_a_decimation_with_more_than_forty_crossings_but_few_for_its_size_is_mended(monkeypatch):
    """Decimating the thin walls of a large rebuild (a warehouse shelf of 172 thin parts, in its
    own units: 105 crossing pairs in 49,426 faces) crossed at more pairs than the 40 mended in
    place, and every gentler decimation crossed too, so it ended at 270,228 faces against a 50k
    budget. Up to 0.5 % of the faces are now mended: here the decimation (stood in for by the
    sphere with two pleats, 54 pairs in 81,920 faces) is kept."""
    import fast_simplification

    from sculpt_cli.printable import solid

    sphere = _sphere(sub=6, r=50.0)
    pleated = _pleated(sphere)
    pairs = check_solid(pleated, sphere.faces).self_intersections
    assert 40 < pairs <= 0.005 * len(sphere.faces)
    monkeypatch.setattr(fast_simplification, "simplify", lambda v, f, **k: (pleated, np.asarray(sphere.faces)))
    v, f, record, checked = solid.simplify_checked(sphere.vertices, sphere.faces, len(sphere.faces) - 100)
    assert record["simplified"] and record["attempts"] == 1, record
    assert record["crossings_smoothed"] == pairs and checked.printable
    assert len(self_intersections(v, f)) == 0


def test_a_decimation_kept_only_gentler_than_asked_is_decimated_again_from_its_result(monkeypatch):
    """The kiva shelf's 274,082-face level set (repair at 100 mm, 50k budget) crossed itself at
    403 pairs when decimated to 50k at once, so only the gentler 145,356-face decimation was
    kept; from that result, 50k crossed far less, and three stages reached 44,904 faces. Here
    a decimation asked to remove more than half of a sphere's faces at once fails (stood in
    for by an open result), a gentler one works: one stage ends at 45k of an 80k sphere, the
    stages reach the 10k budget, close to the sphere."""
    import fast_simplification

    from sculpt_cli.printable import repair, solid

    real = fast_simplification.simplify

    def decimate(v, f, target_reduction, **k):
        if target_reduction > 0.5:  # too much at once: a broken result, as crossings make one
            return np.asarray(v), np.asarray(f)[1:]
        return real(v, f, target_reduction=target_reduction, **k)

    monkeypatch.setattr(fast_simplification, "simplify", decimate)
    sphere = _sphere(sub=6, r=50.0)
    v, f, record, checked = solid.simplify_checked(sphere.vertices, sphere.faces, 10_000)
    assert checked is not None and checked.printable and checked.bodies == 1 and checked.genus == 0
    assert len(f) <= 10_000 * 1.02 and record["stages"] > 1, record
    assert record["to_faces"] == len(f) and record["from_faces"] == len(sphere.faces)
    assert np.abs(np.linalg.norm(v, axis=1) - 50.0).max() < 0.5
    assert "in %d stages" % record["stages"] in repair.simplified_action(len(f), record)


def test_untangle_stops_where_its_moves_multiply_the_crossings(monkeypatch):
    """Smoothing a CAD gear ring of long slivers (348 pairs) raised its crossings to 1,374 and
    then 2,489, each search slower than the last (4-5 s), through every round its patience
    allowed: 76 s before the rebuild it needed anyway. Rounds that leave over three times
    the fewest crossings so far (at least 40 counted), two in a row, end the search."""
    from sculpt_cli.printable import intersect, repair

    ball = _sphere(sub=3, r=10.0)
    start = np.array([[i, i + 300] for i in range(50)])  # 50 pairs (faces far apart)
    calls = []

    def worse(v, f, hot, boxes=None):  # every round: four times as many crossing pairs
        calls.append(len(hot))
        return np.array([[i, i + 600] for i in range(200)])

    monkeypatch.setattr(intersect, "crossings_near", worse)
    v, left = repair.untangle(ball.vertices, ball.faces, rounds=40, patience=8, pairs=start)
    assert len(calls) == repair.UNTANGLE_BLOWUP_ROUNDS == 2 and len(left) == 50
    assert np.array_equal(v, ball.vertices)  # the best state, the one it started from, is returned


def test_untangle_goes_on_past_one_round_that_multiplies_the_crossings(monkeypatch):
    """The first round of smoothing a level set's fold can triple its crossings before they
    fall (the benchmark's folded 82k-face sphere: 120 -> 376 -> 235 -> ... -> 0). Stopped
    there, its rebuild's first rung failed and the thickened next one wrote 50,000 faces in
    6.1 s instead of 24,270 in 2.8 s."""
    from sculpt_cli.printable import intersect, repair

    ball = _sphere(sub=3, r=10.0)
    start = np.array([[i, i + 300] for i in range(50)])
    counts = iter([200, 120, 10, 0])  # a spike, then falling to none

    def spike(v, f, hot, boxes=None):
        n = next(counts)
        return np.array([[i, i + 600] for i in range(n)], dtype=np.int64).reshape(-1, 2)

    monkeypatch.setattr(intersect, "crossings_near", spike)
    v, left = repair.untangle(ball.vertices, ball.faces, rounds=40, patience=8, pairs=start)
    assert len(left) == 0 and not np.array_equal(v, ball.vertices)


def test_a_sliver_body_a_decimation_pinches_off_is_dropped_and_the_input_s_small_parts_kept(monkeypatch):
    """Decimating the 140k-face rebuild of Crytek's Sponza collapsed thin necks to points, and
    parting the points left tetrahedra of 1.7e-8 mm3 as bodies of their own, kept in the
    repaired source and in every frame blended from it. Such a sliver (here a 0.01 mm
    tetrahedron the stand-in decimation adds) is dropped; a small part of the input's own
    (a 3 mm ball beside a 50 mm one, 0.02 % of the volume) stays."""
    import fast_simplification

    from sculpt_cli.geometry.sampling import face_bodies
    from sculpt_cli.printable import repair, solid

    big, small = _sphere(sub=4, r=50.0), _sphere(sub=2, r=3.0, at=(60, 0, 0))
    both = _cat(big, small)
    tetra = trimesh.Trimesh(0.01 * np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]]) + [0, 0, 70],
                            [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    assert tetra.volume > 0  # wound outward: a valid body of its own
    decimated = _cat(both, tetra)
    assert check_solid(decimated.vertices, decimated.faces).printable  # nothing else would notice it
    monkeypatch.setattr(fast_simplification, "simplify",
                        lambda v, f, **k: (np.asarray(decimated.vertices), np.asarray(decimated.faces)))
    v, f, record, checked = solid.simplify_checked(both.vertices, both.faces, len(both.faces) - 100)
    assert record["simplified"] and record["pinched_off_bodies_dropped"] == 1, record
    assert checked.printable and checked.bodies == 2
    assert len(np.unique(face_bodies(len(v), f))) == 2 and len(f) == len(both.faces)
    assert checked.min_body_volume == pytest.approx(small.volume, rel=1e-6)
    assert "dropped 1 sliver body it pinched off" in repair.simplified_action(len(f), record)


def test_a_speck_body_gets_a_note_from_check_and_repair_drops_it(tmp_path):
    """A tetrahedron of 1.7e-7 mm3 beside a 50 mm ball (a decimation's leftover, a stray
    shell of a CAD export) passed `check` with nothing said, and `repair` kept it, the mesh
    being a printable solid; a print service counts it as a shell and no printer makes it.
    `check` now notes it, and `repair` drops it and keeps a 3 mm ball of the file's own."""
    big, small = _sphere(sub=4, r=50.0), _sphere(sub=2, r=3.0, at=(60, 0, 0))
    tetra = trimesh.Trimesh(0.01 * np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]]) + [0, 0, 70],
                            [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    specked = _cat(big, small, tetra)
    path = write_obj(tmp_path / "specked.obj", specked.vertices, specked.faces)
    report = check_file(path)
    assert report["printable"] and report["tiny_bodies"] == 1, report
    assert any("specks no printer makes" in n and "`sculpt repair` drops them" in n for n in report["notes"])
    r = runner.invoke(app, ["repair", str(path), "--out", str(tmp_path / "fixed.stl"), "--json"])
    assert r.exit_code == 0, r.output
    actions = json.loads(r.stdout)["repair"]["actions"]
    assert any(a.startswith("dropped 1 speck body") for a in actions), actions
    fixed = check_file(tmp_path / "fixed.stl")
    assert fixed["printable"] and fixed["tiny_bodies"] == 0 and len(fixed["body_volumes_mm3"]) == 2, fixed
    assert fixed["faces"] == len(big.faces) + len(small.faces)
    assert not any("specks" in n for n in fixed["notes"])
    both = _cat(big, small)
    plain = check_file(write_obj(tmp_path / "plain.obj", both.vertices, both.faces))
    assert plain["tiny_bodies"] == 0  # the 3 mm ball is a part, not a speck


def _twisted(mesh, angle, bulge=0.0):
    """``mesh``'s vertices turned about z by up to ``angle`` (radians) above z = 20, smoothly,
    and pushed outward by up to the fraction ``bulge`` there: the surface slid along itself
    (``bulge`` 0) or moved off it."""
    v = np.array(mesh.vertices, dtype=np.float64)
    s = np.clip((v[:, 2] - 20.0) / 30.0, 0.0, 1.0)
    s = s * s * (3 - 2 * s)
    a = angle * s
    x, y = v[:, 0].copy(), v[:, 1].copy()
    v[:, 0], v[:, 1] = np.cos(a) * x - np.sin(a) * y, np.sin(a) * x + np.cos(a) * y
    return v * (1.0 + bulge * s)[:, None]


@pytest.mark.parametrize("bulge, kept", [(0.0, True), (0.08, False)])
def test_a_mend_that_slides_vertices_far_along_the_surface_is_kept(monkeypatch, bulge, kept):
    """Sponza's 94,742-face decimation had its 180 crossing pairs smoothed away by moving one
    vertex 2.28 % of the diagonal, over the 2 % a mend may move one, so the rebuild stayed at
    116k faces; yet no moved vertex ended more than 0.26 % from the surface it was decimated
    from. A mend is now judged by how far the moved vertices end from the undecimated surface
    where their moves are longer: a twist of the top of a ball (vertices moved 3 % of the
    diagonal, along the ball) is kept, the same twist pushed 4 mm outward is not."""
    from sculpt_cli.printable import repair, solid

    ball = _sphere(sub=6, r=50.0)
    pleated = _pleated(ball)
    check = check_solid(pleated, ball.faces)
    assert check.self_intersections > 0
    mended = _twisted(ball, 0.25, bulge)
    diag = float(np.linalg.norm(np.ptp(pleated, axis=0)))
    assert np.linalg.norm(mended - ball.vertices, axis=1).max() > 1.5 * solid.MEND_MAX_MOVE * diag
    assert check_solid(mended, ball.faces).printable  # the mend itself is a clean solid
    monkeypatch.setattr(repair, "untangle", lambda v, f, pairs=None, **k: (mended, np.zeros((0, 2), int)))
    v, after, pairs = solid._mend_crossings(pleated, np.asarray(ball.faces), check,
                                            surface=(ball.vertices, ball.faces))
    assert (pairs == check.self_intersections and after.printable) if kept else pairs == 0
    assert np.array_equal(v, mended if kept else pleated)
    # without the undecimated surface, the move alone decides, as before
    assert solid._mend_crossings(pleated, np.asarray(ball.faces), check)[2] == 0


@pytest.mark.parametrize("script, expect, left", [
    # a push clears 395 -> 154 and smoothing nothing: more than any cycle that went on to clear
    # its pairs left (benchmark traces: 23 at most), so the try ends there
    ({("push", 395): 154}, [("push", 395), ("smooth", 154)], 154),
    # a cycle that leaves a few goes on, and what the pushes cannot part is smoothed along the surface
    ({("push", 395): 30, ("push", 30): 9}, [("push", 395), ("smooth", 30), ("push", 30), ("smooth", 9),
                                            ("push", 9), ("push", 9), ("tangential", 9)], 9),
    # nothing for a push among 901 pairs: no smoothing along the surface of that many either
    ({}, [("push", 901), ("push", 901)], 901),
])
def test_untangling_in_place_gives_up_where_a_cycle_leaves_many_pairs(monkeypatch, script, expect, left):
    """Each try of the in-place untangle on a large frame costs seconds (Sponza -> Suzanne's
    frame 4: 11 s, 8 of them after a first cycle that left 154 of 395 pairs, before its rebuild);
    past :data:`UNTANGLE_GIVE_UP` pairs after a cycle, or for the last smoothing, it stops."""
    from sculpt_cli.printable import repair

    s = trimesh.creation.icosphere(subdivisions=2)
    v, f = np.asarray(s.vertices), np.asarray(s.faces, dtype=np.int64)
    calls = []

    def scripted(v, f, rounds=40, patience=8, pairs=None, *, smooth=0.5, push=0.0, probe=0.1,
                 tangential=False, rings=None):
        kind = "tangential" if tangential else ("push" if push > 0 else "smooth")
        calls.append((kind, len(pairs)))
        if kind == "push" and probe != repair.PUSH_PROBES[0]:
            return v, pairs  # only the first probe depth ever moves anything here
        return v, pairs[:script.get((kind, len(pairs)), len(pairs))]

    monkeypatch.setattr(repair, "untangle", scripted)
    _, pairs_left, _ = repair._untangle_in_place(v, f, np.zeros((expect[0][1], 2), dtype=np.int64))
    assert calls == expect
    assert len(pairs_left) == left


def test_a_decimation_that_closes_holes_says_so():
    """Decimating a 60 mm plate with five through-holes (two of them 1.2 and 1.6 mm across)
    from 22,528 faces to a 5,000-face budget closes the two small holes: the solid is kept,
    but the repair must say its genus went 5 -> 3, in its action line and its record, rather
    than hand back a part with fewer holes unremarked."""
    import manifold3d

    plate = manifold3d.Manifold.cube([60, 60, 4], True)
    holes = [manifold3d.Manifold.cylinder(10, r, r, 16, True).translate([x, y, 0])
             for x, y, r in [(-20, -20, 0.6), (0, -20, 0.8), (20, -20, 1.0), (-20, 20, 6), (20, 20, 6)]]
    body = (plate - manifold3d.Manifold.batch_boolean(holes, manifold3d.OpType.Add)).refine(8)
    mesh = body.to_mesh()
    v, f = np.asarray(mesh.vert_properties[:, :3], float), np.asarray(mesh.tri_verts, np.int64)
    assert check_solid(v, f).genus == 5 and len(f) > 20_000
    v2, f2, rec = make_printable(v, f, 5000)
    assert rec.after.printable and len(f2) <= 5000
    assert rec.after.genus == 3 == rec.simplify["genus_to"] and rec.simplify["genus_from"] == 5
    assert any("genus 5 -> 3: it closed 2 holes" in a for a in rec.actions)
    # a decimation that keeps every hole says nothing of genus
    _, _, kept = make_printable(v, f, 15_000)
    assert kept.after.genus == 5 and "genus_from" not in kept.simplify
    assert not any("genus" in a for a in kept.actions)


def _surface_distances(points, v, f):
    from sculpt_cli.geometry.metrics import nearest_on_surface

    return nearest_on_surface(points, v, f)[0]


def test_a_rebuild_the_grid_thickened_is_settled_back_to_the_wall_asked():
    """A 60 x 60 x 2 mm plate rebuilt on a 2,000-face budget's grid (4.5 mm cells) is pushed
    out by half a cell, 2.2 mm a side, where 0.5 was asked; settled, every vertex is 0.5 mm
    from the plate and the volume that of the plate grown by a 0.5 mm ball (its Minkowski
    sum: 7,200 + 0.5 x 7,680 of faces + 488 mm of edges x pi 0.5^2 / 4 + a ball's, 11,136 mm3)."""
    plate = trimesh.creation.box((60, 60, 2))
    kw = dict(keep_if_valid=False, thicken=0.5, thicken_cells=0.5)
    _, _, thick = make_printable(plate.vertices, plate.faces, 2000, **kw)
    v, f, rec = make_printable(plate.vertices, plate.faces, 2000, settle=True, **kw)
    assert thick.after.printable and thick.after.volume > 2 * 11_136
    assert rec.after.printable and rec.after.genus == 0 and rec.after.bodies == 1
    assert rec.after.volume == pytest.approx(11_136, rel=0.02)
    assert check_solid(v, f).printable
    d = _surface_distances(v, plate.vertices, plate.faces)
    assert d.max() <= 0.5 + 1e-6 and np.median(d) == pytest.approx(0.5, abs=1e-6)
    assert rec.actions[-1].startswith("settled ")


def test_settling_keeps_a_washer_s_hole_and_a_folded_ball_a_solid():
    """The genus survives settling (the level set's triangles are kept), and a ball folded
    through itself, rebuilt as blend rebuilds a frame, comes out a printable solid with the
    same genus, nearer to the folded surface and enclosing less than unsettled."""
    ring = trimesh.creation.annulus(r_min=15, r_max=30, height=2, sections=64)
    _, _, rec = make_printable(ring.vertices, ring.faces, 3000, keep_if_valid=False, thicken=0.5,
                               thicken_cells=0.5, settle=True)
    assert rec.after.printable and rec.after.genus == 1 and rec.actions[-1].startswith("settled ")
    v, f = broken_cases()["self_intersecting_deformation"]
    v = v * 50.0  # a 100 mm ball, as a frame is placed
    kw = dict(thicken=0.5, thicken_cells=0.5)
    v0, f0, plain = make_printable(v, f, 10_000, **kw)
    v1, f1, settled = make_printable(v, f, 10_000, settle=True, **kw)
    assert plain.after.printable and settled.after.printable and check_solid(v1, f1).printable
    assert settled.after.genus == plain.after.genus and np.array_equal(f0, f1)
    assert settled.after.volume < 0.7 * plain.after.volume
    assert np.median(_surface_distances(v1, v, f)) == pytest.approx(0.5, abs=1e-3)
    assert np.median(_surface_distances(v0, v, f)) > 2.0


def test_settling_moves_nothing_it_would_collapse():
    """A 10 mm ball settled onto a 1 mm cube would shrink every face over tenfold: each one
    keeps the rebuild's position. Onto a 3 mm ball (faces 0.12 of their area) every vertex
    lands at 3.5 mm, the offset asked."""
    from sculpt_cli.printable.repair import settle_onto_offset

    big = trimesh.creation.icosphere(subdivisions=3, radius=10.0)
    cube = trimesh.creation.box((1, 1, 1))
    out, moved = settle_onto_offset(big.vertices, big.faces, cube.vertices, cube.faces, 0.5)
    assert moved == 0 and np.array_equal(out, big.vertices)
    ball = trimesh.creation.icosphere(subdivisions=3, radius=3.0)
    out, moved = settle_onto_offset(big.vertices, big.faces, ball.vertices, ball.faces, 0.5)
    assert moved == len(big.vertices)
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 3.5, atol=1e-9)


def _split_edge(v, f, a, c, t):
    """``v``, ``f`` with edge (a, c) split at ``a + t (c - a)``: its two faces become four."""
    b = len(v)
    v = np.vstack([v, v[a] + t * (v[c] - v[a])])
    out = []
    for tri in f:
        k = [list(tri).index(i) if i in tri else -1 for i in (a, c)]
        if min(k) < 0:
            out.append(tri)
            continue
        i, j = (k[0], k[1]) if (k[1] - k[0]) % 3 == 1 else (k[1], k[0])  # i -> j in the face's order
        o = tri[3 - i - j]
        out += [[tri[i], b, o], [b, tri[j], o]]
    return v, np.asarray(out)


def test_settling_keeps_a_short_edge_from_shrinking_into_a_weld():
    """Two rebuild vertices already closer than 1e-5 of the diagonal (a level set's sliver)
    that settling would bring closer than half that, towards the 1e-6 within which a reader of
    the file welds them (a chair -> airplane frame came out with collapsed faces that way),
    keep their places; the rest of the plate settles. The sliver is made here by splitting an
    edge across the plate's rounded rim just beside one end, where settling shrinks every
    distance to about 0.5 / 2.2 of itself."""
    from sculpt_cli.printable.repair import settle_onto_offset

    plate = trimesh.creation.box((60, 60, 2))
    v, f, _ = make_printable(plate.vertices, plate.faces, 2000, keep_if_valid=False, thicken=0.5,
                             thicken_cells=0.5)
    x, y, z = v.T
    on_rim = (x > 30.3) & (z < -1.3) & (np.abs(y) < 20)  # nearest the plate's edge x = 30, z = -1
    edges = np.vstack([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    edges = edges[on_rim[edges[:, 0]]]
    d = v[edges[:, 1]] - v[edges[:, 0]]
    a, c = edges[np.argmin(np.abs(d[:, 1]) / np.linalg.norm(d, axis=1))]  # from the rim, most across it
    diag = float(np.linalg.norm(np.ptp(v, axis=0)))
    v2, f2 = _split_edge(v, f, a, c, 5e-6 * diag / float(np.linalg.norm(v[c] - v[a])))
    assert check_solid(v2, f2).printable
    b = len(v)
    out, moved = settle_onto_offset(v2, f2, plate.vertices, plate.faces, 0.5)
    assert np.array_equal(out[[a, b]], v2[[a, b]])
    assert moved > 0.9 * len(v2)
    assert np.median(_surface_distances(out, plate.vertices, plate.faces)) == pytest.approx(0.5, abs=1e-6)
