"""End to end: a blend meets the quality bounds, beats naive interpolation, reproduces."""

import hashlib
from dataclasses import replace
import json

import numpy as np
import pytest
import trimesh

from sculpt_cli import BlendConfig, ExportConfig, FitConfig, blend
from sculpt_cli.errors import InputError, OutputError
from sculpt_cli.printable import check_solid


@pytest.fixture(scope="module")
def sphere_to_box(tmp_path_factory):
    from .conftest import write_obj

    d = tmp_path_factory.mktemp("pair")
    s = trimesh.creation.icosphere(subdivisions=3)
    v = s.vertices / np.linalg.norm(s.vertices, ord=6, axis=1, keepdims=True) * np.array([1.4, 0.8, 0.6])
    src = write_obj(d / "sphere.obj", s.vertices, s.faces)
    tgt = write_obj(d / "box.obj", v, s.faces)
    cfg = BlendConfig(fit=FitConfig(steps=6, seed=1))
    result = blend(src, tgt, d / "out", cfg)
    return src, tgt, d, result


def test_blend_meets_quality_bounds(sphere_to_box):
    _, _, _, result = sphere_to_box
    learned = result.report["metrics"]["learned"]
    naive = result.report["metrics"]["naive"]
    assert learned["final_chamfer"]["chamfer"] <= 0.01
    assert learned["max_flipped"] < 0.01
    assert learned["max_area_10x"] < 0.01
    # and clearly better than straight lines on the same pair
    assert learned["max_flipped"] < naive["max_flipped"]


def test_blend_writes_t_printable_frames_reusing_source_faces(sphere_to_box):
    src, _, d, result = sphere_to_box
    assert [p.name for p in result.files] == [f"frame_{i:02d}.stl" for i in range(1, 7)]
    refined = result.report["inputs"]["source_refined"]  # a 1,280-face ball is refined first
    assert refined["from_faces"] == len(trimesh.load(src).faces) == 1280
    for p in result.files:
        m = trimesh.load(p)
        assert len(m.faces) == refined["to_faces"]  # no remeshing: the (refined) source's own triangles
        c = check_solid(m.vertices, m.faces)
        assert c.printable and c.volume > 0 and c.genus == 0
        assert np.ptp(m.vertices, axis=0).max() == pytest.approx(100.0, rel=1e-5)
        assert m.vertices[:, 2].min() == pytest.approx(0.0, abs=1e-4)


def test_blend_json_records_config_inputs_and_frames(sphere_to_box):
    _, _, d, result = sphere_to_box
    report = json.loads(result.report_path.read_text())
    assert report["config"]["fit"]["steps"] == 6
    assert report["config"]["fit"]["seed"] == 1
    assert report["config"]["refit_volume_weight"] == 1.0
    assert report["fit"]["inside_out_refit"] is None  # a sphere made a box encloses its volume: one fit
    assert len(report["inputs"]["source"]["sha256"]) == 64
    assert len(report["frames"]) == 6
    assert all(f["check"]["printable"] for f in report["frames"])
    assert report["versions"]["torch"]


def test_same_seed_gives_identical_files(sphere_to_box, tmp_path, monkeypatch):
    from sculpt_cli.pipeline import blend as blend_module

    src, tgt, d, first = sphere_to_box
    # and one frame at a time gives the same files as the default thread pool, with the
    # target's metrics computed after the fit instead of during it (as beside a fit that
    # takes every core)
    monkeypatch.setattr(blend_module, "_fit_leaves_a_core", lambda config: False)
    again = blend(src, tgt, tmp_path / "again", BlendConfig(fit=FitConfig(steps=6, seed=1),
                                                            export=ExportConfig(workers=1)))
    for a, b in zip(first.files, again.files):
        assert hashlib.sha256(a.read_bytes()).digest() == hashlib.sha256(b.read_bytes()).digest()
    assert again.report["metrics"] == first.report["metrics"]


def _cuda() -> bool:
    import torch

    return torch.cuda.is_available()


@pytest.mark.skipif(not _cuda(), reason="needs a CUDA device")
def test_a_blend_on_cuda_meets_the_same_bounds_and_reproduces(sphere_to_box, tmp_path):
    """`--device cuda` end to end (no GPU is lent to most sessions, so this runs wherever the
    suite meets one): the fit, the frames and the report on the GPU, the same quality bounds
    as on the CPU, closeness within 0.002 of the CPU fit's, and the same seed giving the same
    files again on the same device."""
    src, tgt, _, on_cpu = sphere_to_box
    cfg = BlendConfig(fit=FitConfig(steps=6, seed=1, device="cuda"))
    first = blend(src, tgt, tmp_path / "gpu", cfg)
    assert first.report["device"].startswith("cuda")
    learned = first.report["metrics"]["learned"]
    assert learned["final_chamfer"]["chamfer"] <= 0.01
    assert learned["max_flipped"] < 0.01 and learned["max_area_10x"] < 0.01
    cpu_chamfer = on_cpu.report["metrics"]["learned"]["final_chamfer"]["chamfer"]
    assert abs(learned["final_chamfer"]["chamfer"] - cpu_chamfer) < 0.002
    for f in first.files:
        m = trimesh.load(f, force="mesh")
        assert m.is_watertight and m.volume > 0
    again = blend(src, tgt, tmp_path / "gpu_again", cfg)
    for a, b in zip(first.files, again.files):
        assert a.read_bytes() == b.read_bytes(), a.name


def test_refuses_to_overwrite_without_force(sphere_to_box):
    src, tgt, d, _ = sphere_to_box
    before = {p: p.stat().st_mtime_ns for p in (d / "out").iterdir()}
    with pytest.raises(OutputError, match="--force"):
        blend(src, tgt, d / "out", BlendConfig(fit=FitConfig(steps=6, iterations=5)))
    assert before == {p: p.stat().st_mtime_ns for p in (d / "out").iterdir()}


def test_a_blend_that_fails_while_writing_leaves_the_earlier_run_whole(tmp_path, sphere_obj, box_obj,
                                                                        monkeypatch):
    # the frames written before a full disk stopped the export stayed beside the earlier
    # run's blend.json; now the frames and the report appear together or not at all
    import errno
    import os
    import pathlib

    out = tmp_path / "out"
    fast = BlendConfig(fit=FitConfig(steps=4, iterations=20), baseline=False)
    blend(sphere_obj, box_obj, out, fast)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    real, written = pathlib.Path.write_bytes, []

    def fills_up(self, data):
        if self.name.endswith(".part"):
            written.append(self.name)
            if len(written) == 3:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(self, data)

    monkeypatch.setattr(pathlib.Path, "write_bytes", fills_up)
    again = replace(fast, fit=replace(fast.fit, seed=5), export=replace(fast.export, force=True))
    with pytest.raises(OutputError, match="could not be written"):
        blend(sphere_obj, box_obj, out, again)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # no .part left, nothing replaced
    with pytest.raises(OutputError, match="could not be written"):
        written.clear()
        blend(sphere_obj, box_obj, tmp_path / "fresh", again)
    assert not (tmp_path / "fresh").exists()


def test_bad_input_writes_nothing(tmp_path, sphere_obj):
    bad = tmp_path / "bad.obj"
    bad.write_text("v 0 0 0\n")
    with pytest.raises(InputError, match="bad.obj"):
        blend(sphere_obj, bad, tmp_path / "out")
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_small_source_large_target(tmp_path):
    """A 162-vertex source and a 40,962-vertex target: any counts on either side."""
    from .conftest import write_obj

    small = trimesh.creation.icosphere(subdivisions=2)
    big = trimesh.creation.icosphere(subdivisions=6)
    src = write_obj(tmp_path / "small.obj", small.vertices, small.faces)
    tgt = write_obj(tmp_path / "big.obj", big.vertices * [1.0, 1.0, 0.5], big.faces)
    r = blend(src, tgt, tmp_path / "out", BlendConfig(fit=FitConfig(steps=3, iterations=150), baseline=False))
    assert r.report["metrics"]["learned"]["final_chamfer"]["chamfer"] < 0.02
    assert len(r.files) == 3


def test_low_poly_source_is_refined_so_it_can_take_the_targets_shape(tmp_path):
    """A 12-triangle cube cannot become a ball with its 8 vertices; refined first, it can."""
    from .conftest import write_obj

    cube = trimesh.creation.box()
    ball = trimesh.creation.icosphere(subdivisions=4)
    src = write_obj(tmp_path / "cube.obj", cube.vertices, cube.faces)
    tgt = write_obj(tmp_path / "ball.obj", ball.vertices, ball.faces)
    chamfer = {}
    for min_faces in (0, 2000):
        cfg = BlendConfig(fit=FitConfig(steps=3, iterations=150), baseline=False, min_source_faces=min_faces)
        r = blend(src, tgt, tmp_path / f"out{min_faces}", cfg)
        chamfer[min_faces] = r.report["metrics"]["learned"]["final_chamfer"]["chamfer"]
        refined = r.report["inputs"]["source_refined"]
        if min_faces:
            assert refined["from_faces"] == 12 and refined["to_faces"] >= 2000
            kept = [f for f in r.report["frames"] if f["source_faces_kept"]]
            assert kept and all(f["faces"] == refined["to_faces"] for f in kept)
        else:
            assert refined is None
        assert all(f["check"]["printable"] for f in r.report["frames"])
    assert chamfer[2000] < 0.015
    assert chamfer[2000] < 0.5 * chamfer[0]


def test_a_sources_few_large_triangles_are_split_before_fitting(tmp_path):
    """A box with a fine ball on one face: over ``min_source_faces`` triangles, but the box's
    twelve are far longer than the rest, and a flat triangle stays flat in every frame. Its
    edges over ``long_edges`` times the even mesh's are split first, on its own surface, and
    every frame reuses the split triangles; 0 leaves it as it is."""
    import manifold3d

    from .conftest import write_obj

    box = manifold3d.Manifold.cube([2.0, 2.0, 2.0], center=True)
    ball = manifold3d.Manifold.sphere(0.6, 96).translate([0.0, 0.0, 1.0])
    out = (box + ball).to_mesh()
    v, f = np.asarray(out.vert_properties[:, :3], dtype=np.float64), np.asarray(out.tri_verts, dtype=np.int64)
    assert len(f) > 1000
    src = write_obj(tmp_path / "lump.obj", v, f)
    target = trimesh.creation.icosphere(subdivisions=3)
    tgt = write_obj(tmp_path / "ball.obj", target.vertices, target.faces)
    for k in (1.5, 0.0):
        cfg = BlendConfig(fit=FitConfig(steps=2, iterations=30), baseline=False, min_source_faces=1000, long_edges=k)
        r = blend(src, tgt, tmp_path / f"out{k}", cfg)
        refined = r.report["inputs"]["source_refined"]
        if k:
            assert refined["from_faces"] == len(f) and refined["to_faces"] > len(f) and refined["long_edges"] == k
            kept = [fr for fr in r.report["frames"] if fr["source_faces_kept"]]
            assert kept and all(fr["faces"] == refined["to_faces"] for fr in kept)
        else:
            assert refined is None
        assert all(fr["check"]["printable"] for fr in r.report["frames"])


def test_frames_rebuilt_with_a_wall_are_still_size_mm_long(tmp_path):
    """A flat target: the last frames are paper-thin, rebuilt thickened by half the minimum
    wall on each side, and scaled back so every file is exactly --size long."""
    from sculpt_cli.geometry import load_mesh

    from .conftest import write_obj

    ball = trimesh.creation.icosphere(subdivisions=3)
    sheet = trimesh.creation.box(extents=[1.0, 0.8, 0.001])
    src = write_obj(tmp_path / "ball.obj", ball.vertices, ball.faces)
    tgt = write_obj(tmp_path / "sheet.obj", sheet.vertices, sheet.faces)
    cfg = BlendConfig(fit=FitConfig(steps=3, iterations=120), baseline=False, export=ExportConfig(size_mm=60.0))
    r = blend(src, tgt, tmp_path / "out", cfg)
    frames = r.report["frames"]
    assert any(not f["source_faces_kept"] for f in frames)  # something was rebuilt with a wall
    for f, path in zip(frames, r.files):
        m = load_mesh(path).mesh
        assert np.ptp(m.vertices, axis=0).max() == pytest.approx(60.0, abs=1e-3)
        assert m.vertices[:, 2].min() == pytest.approx(0.0, abs=1e-4)
        assert f["check"]["printable"] and f["volume_mm3"] == pytest.approx(m.volume, rel=1e-3)


def test_same_scale_keeps_the_frames_sizes_relative_to_each_other(sphere_to_box, tmp_path):
    src, tgt, _, result = sphere_to_box
    cfg = BlendConfig(fit=FitConfig(steps=6, seed=1), export=ExportConfig(same_scale=True))
    same = blend(src, tgt, tmp_path / "same", cfg)
    sizes = [float(np.ptp(trimesh.load(p).vertices, axis=0).max()) for p in same.files]
    # the largest frame gets --size, the others one common factor: the ball (longest side
    # 0.58 of its diagonal) grows into the box (0.81), so the first frame is about 0.7 of the last
    assert max(sizes) == pytest.approx(100.0, rel=1e-5)
    assert sizes[0] < 0.8 * sizes[-1]
    assert [f["size_mm"] for f in same.report["frames"]] == pytest.approx(sizes, abs=1e-3)
    # the same fit as without the option: each frame is the other run's, scaled by its size
    for p, q, size in zip(same.files, result.files, sizes):
        a, b = trimesh.load(p).vertices, trimesh.load(q).vertices
        assert np.allclose(a * (100.0 / size), b, atol=2e-3)
    assert same.report["config"]["export"]["same_scale"] is True


def test_the_pacing_term_spaces_the_frames_evenly(sphere_to_box, tmp_path):
    src, tgt, _, _ = sphere_to_box
    lag, chamfer = {}, {}
    for w in (0.0, 0.1):
        cfg = BlendConfig(fit=FitConfig(steps=6, seed=1, iterations=200, pace_weight=w), baseline=False)
        r = blend(src, tgt, tmp_path / f"pace{w}", cfg)
        m = r.report["metrics"]["learned"]
        assert m["progress"][-1] == pytest.approx(1.0) and len(m["progress"]) == 6
        lag[w], chamfer[w] = m["max_progress_lag"], m["final_chamfer"]["chamfer"]
    # frame t has gone about t/T of the way, where the fit alone leaves more to the last steps
    assert lag[0.1] < 0.1 and lag[0.1] < 0.5 * lag[0.0], lag
    assert chamfer[0.1] <= 0.01


def test_progress_metric_measures_the_lag_behind_an_even_pace():
    from sculpt_cli.pipeline.blend import frame_metrics

    s = trimesh.creation.icosphere(subdivisions=2)
    v, f = np.asarray(s.vertices), np.asarray(s.faces)
    d = np.random.default_rng(0).normal(size=v.shape)
    share = np.arange(1, 5)[:, None, None] / 4
    even = frame_metrics(v, v + share * d, f)  # straight lines at an even pace, as naive frames are
    assert even["progress"] == pytest.approx([0.25, 0.5, 0.75, 1.0]) and even["max_progress_lag"] == 0.0
    late = frame_metrics(v, v + share ** 2 * d, f)  # most of the way in the last steps
    assert late["progress"] == pytest.approx([0.0625, 0.25, 0.5625, 1.0], abs=1e-4)
    assert late["max_progress_lag"] == pytest.approx(0.25, abs=1e-4)
    still = frame_metrics(v, np.stack([v] * 4), f)  # nothing moves: nothing lags
    assert still["max_progress_lag"] == 0.0


def test_topology_notes_say_what_the_sources_surface_cannot_become():
    """A ball cannot become a torus (genus 0 -> 1): the last frame spans the hole with a sheet;
    a torus keeps its hole; two parts stay one. Nothing is said where the topologies agree,
    or where the target is not a closed solid (its genus means nothing then)."""
    from sculpt_cli.pipeline.blend import topology_notes

    def check(mesh):
        return check_solid(mesh.vertices, mesh.faces, intersections=False)

    ball = check(trimesh.creation.icosphere(subdivisions=3))
    torus = check(trimesh.creation.torus(major_radius=1.0, minor_radius=0.3))
    assert (ball.genus, torus.genus) == (0, 1)
    two = trimesh.util.concatenate([trimesh.creation.icosphere(subdivisions=2),
                                    trimesh.creation.icosphere(subdivisions=2).apply_translation([3, 0, 0])])
    assert check(two).bodies == 2
    [n] = topology_notes(ball, torus)
    assert "the target has 1 hole(s) through it and the source 0" in n and "sheet" in n
    [n] = topology_notes(torus, ball)
    assert "the source has 1 hole(s)" in n
    [n] = topology_notes(ball, check(two))
    assert "the target is 2 separate parts and the source 1" in n
    assert topology_notes(ball, ball) == [] and topology_notes(torus, torus) == []
    open_box = trimesh.creation.box()
    open_check = check_solid(open_box.vertices, open_box.faces[2:], intersections=False)
    assert not open_check.watertight and topology_notes(ball, open_check) == []


def test_sheet_notes_say_how_an_open_target_is_covered():
    from sculpt_cli.pipeline.blend import sheet_notes

    assert sheet_notes(None) == [] and sheet_notes(0.0) == []
    [note] = sheet_notes(0.25)
    assert note.startswith("25 % of the target is an open sheet") and "both sides" in note


def test_refit_notes_say_what_the_second_fit_enclosed_and_which_was_written():
    from sculpt_cli.pipeline.blend import refit_notes

    assert refit_notes({}) == []
    [kept] = refit_notes({"kept": True, "volume_share": 0.022, "volume_share_refit": 0.9871})
    assert kept.startswith("the first fit's last frame enclosed 2 % of the target's volume")
    assert "enclosed 99 %, and is the one written" in kept and "--refit-volume-weight 0" in kept
    [first] = refit_notes({"kept": False, "volume_share": 0.0016, "volume_share_refit": 0.401})
    assert "enclosed 0 %" in first and "enclosed 40 %; the first is written" in first


def test_closeness_notes_flag_a_fit_no_closer_than_the_baseline():
    from sculpt_cli.pipeline.blend import closeness_notes

    assert closeness_notes({"chamfer": 0.0069}, {"chamfer": 0.0637}, 1) == []
    assert closeness_notes({"chamfer": 0.0069}, None, 1) == []  # --no-baseline: nothing to compare
    # close to the target either way (a pair of near-identical shapes): nothing to say
    assert closeness_notes({"chamfer": 0.0081}, {"chamfer": 0.0070}, 1) == []
    [note] = closeness_notes({"chamfer": 0.0137}, {"chamfer": 0.0127}, 1)
    assert "(Chamfer 0.0137 against 0.0127)" in note and "--tries 4" in note and "--seed" in note
    [note] = closeness_notes({"chamfer": 0.02}, {"chamfer": 0.02}, 4)
    assert "--tries 8" in note


def test_blend_json_carries_the_topology_notes(sphere_to_box, tmp_path):
    """The ball -> rounded box pair agrees (no note); a ball -> torus blend says why its last
    frame cannot follow the hole, in blend.json."""
    from .conftest import write_obj

    _, _, _, result = sphere_to_box
    assert result.report["notes"] == []
    src, _, _, _ = sphere_to_box
    t = trimesh.creation.torus(major_radius=1.0, minor_radius=0.35)
    tgt = write_obj(tmp_path / "torus.obj", t.vertices, t.faces)
    # (far_refit 0: a 20-iteration fit ends far, and its longer second fit has a note of its own)
    cfg = BlendConfig(fit=FitConfig(steps=2, seed=0, iterations=20), baseline=False, far_refit=0)
    r = blend(src, tgt, tmp_path / "out", cfg)
    report = json.loads(r.report_path.read_text())
    assert len(report["notes"]) == 1 and "hole(s) through it" in report["notes"][0]
    # one iteration leaves the flow near the identity: the last frame is still the ball, and
    # the baseline's straight lines end on the torus, so the report says the fit fell short
    cfg = BlendConfig(fit=FitConfig(steps=2, seed=0, iterations=1), far_refit=0)
    r = blend(src, tgt, tmp_path / "short", cfg)
    notes = json.loads(r.report_path.read_text())["notes"]
    assert len(notes) == 2 and "no closer to the target than straight-line interpolation" in notes[1], notes


def test_tries_keeps_the_closest_of_several_fits_and_its_files_are_that_seeds(sphere_to_box, tmp_path):
    """--tries 3 fits seeds 5, 6, 7 and keeps the one whose last frame is closest to the
    target; the files are byte for byte those of a single fit with the chosen seed."""
    from sculpt_cli.errors import UsageError

    src, tgt, _, _ = sphere_to_box
    fit = FitConfig(steps=2, seed=5, iterations=25)
    r = blend(src, tgt, tmp_path / "best", BlendConfig(fit=fit, tries=3, baseline=False))
    tries = r.report["fit"]["tries"]
    assert [t["seed"] for t in tries] == [5, 6, 7]
    chosen = min(tries, key=lambda t: t["chamfer"])["seed"]
    assert r.report["fit"]["seed"] == chosen
    assert len({t["chamfer"] for t in tries}) > 1  # the seeds do fit differently
    single = blend(src, tgt, tmp_path / "single",
                   BlendConfig(fit=FitConfig(steps=2, seed=chosen, iterations=25), baseline=False))
    assert single.report["fit"]["tries"] == []
    for a, b in zip(r.files, single.files):
        assert a.read_bytes() == b.read_bytes()
    with pytest.raises(UsageError, match="--tries must be at least 1"):
        BlendConfig(tries=0).validate()
    with pytest.raises(UsageError, match="--tries needs a fit"):
        BlendConfig(tries=2, model="models/default.pt").validate()
    for bad in (-1.0, float("nan")):
        with pytest.raises(UsageError, match="refit_volume_weight must be a finite number >= 0"):
            BlendConfig(refit_volume_weight=bad).validate()
    with pytest.raises(UsageError, match="volume_floor must be in"):
        FitConfig(volume_floor=0.0).validate()


def test_facing_coverage_lets_a_ball_become_a_cup():
    """A solid ball fitted to a cup: with plain nearest-point coverage the cup's inside is
    "covered" by the outside of a lump just behind its wall and the fit stays a lump; with
    ``coverage_facing`` the inside pulls in surface facing it and the ball hollows out."""
    import manifold3d as m3

    from sculpt_cli.geometry.metrics import surface_chamfer
    from sculpt_cli.geometry.normalize import normalize_frame
    from sculpt_cli.pipeline.fit import fit_flow

    cylinder = m3.Manifold.cylinder
    cup = (cylinder(1.2, 0.5, 0.6, 48) - cylinder(1.2, 0.45, 0.55, 48).translate([0, 0, 0.1])).to_mesh()
    cv, cf = np.asarray(cup.vert_properties[:, :3], np.float64), np.asarray(cup.tri_verts, np.int64)
    ball = trimesh.creation.icosphere(subdivisions=3)
    sv = normalize_frame(ball.vertices).to_normalized(np.asarray(ball.vertices))
    tv = normalize_frame(cv).to_normalized(cv)

    def chamfer(facing):
        fit = fit_flow(sv, ball.faces, tv, cf, FitConfig(iterations=250, coverage_facing=facing, threads=1))
        assert not fit.facing_fallback  # hollowing out brings the plain Chamfer term down, not up
        return surface_chamfer(fit.frames(sv)[-1], ball.faces, tv, cf, samples=4000, reference_samples=40_000)

    plain, facing = chamfer(0.0), chamfer(0.2)
    assert facing["chamfer"] < 0.6 * plain["chamfer"]
    assert facing["chamfer"] < 0.01
    assert facing["b_to_a"] < 0.7 * plain["b_to_a"]  # the cup's inside is what gets covered


def test_a_needle_grows_into_a_ball_without_its_fit_blowing_up(tmp_path):
    """A source much thinner than its target (a needle 25x longer than wide, box-stretched 8x
    across its axis for the fit) draws batches whose gradient is tens of times the usual
    one. Unclipped, the first of them threw this fit (seed 0) off: it stopped at 81 of 120
    iterations, Chamfer 0.063 (0.0047-0.017 at seeds 1-5). Clipped to 5x the running
    average: 0.0043-0.0065 at seeds 0-5."""
    from .conftest import EXAMPLES
    from sculpt_cli.geometry import load_mesh
    from sculpt_cli.geometry.metrics import surface_chamfer
    from sculpt_cli.geometry.normalize import normalize_frame
    from sculpt_cli.pipeline.blend import frame_metrics, learned_frames

    trimesh.creation.cylinder(radius=0.02, height=1.0, sections=32).subdivide_to_size(0.02).export(
        tmp_path / "needle.obj")
    needle, ball = load_mesh(tmp_path / "needle.obj").mesh, load_mesh(EXAMPLES / "ball.obj").mesh
    sv = normalize_frame(needle.vertices).to_normalized(np.asarray(needle.vertices))
    tv = normalize_frame(ball.vertices).to_normalized(np.asarray(ball.vertices))
    faces = np.asarray(needle.faces, dtype=np.int64)
    frames, fit, _ = learned_frames(sv, faces, tv, ball.faces, BlendConfig(fit=FitConfig(iterations=120, threads=1)))
    assert fit.clipped > 0 and fit.iterations == 120
    assert surface_chamfer(frames[-1], faces, tv, ball.faces, samples=4000, reference_samples=40_000)["chamfer"] < 0.01
    assert frame_metrics(sv, frames, faces)["max_flipped"] < 0.01


@pytest.mark.parametrize("grad_clip", [5.0, 0.5])
def test_a_fit_pulled_apart_by_facing_goes_on_as_if_it_had_been_off(monkeypatch, grad_clip):
    """Where facing-aware coverage leaves the plain Chamfer term higher than it found it, the
    fit goes back to where the term began and on without it: the same network and frames,
    bit for bit, as a fit with the term off, and a history as long as its iterations. Forced
    here by a rise limit of 0 (every fit's plain term is above 0 times its start). A clip at
    half the average gradient norm acts on every iteration: its average is put back too."""
    import sculpt_cli.pipeline.fit as fit_module

    ball = trimesh.creation.icosphere(subdivisions=2)
    box = trimesh.creation.box(extents=[1.0, 0.6, 0.4])
    config = FitConfig(iterations=90, coverage_facing_start=40, frame_area_start=30, frame_area_every=10,
                       threads=1, seed=5, grad_clip=grad_clip)
    off = fit_module.fit_flow(ball.vertices, ball.faces, box.vertices, box.faces, replace(config, coverage_facing=0.0))
    kept = fit_module.fit_flow(ball.vertices, ball.faces, box.vertices, box.faces, config)
    assert not off.facing_fallback and not kept.facing_fallback
    monkeypatch.setattr(fit_module, "FACING_FALLBACK_RISE", 0.0)
    back = fit_module.fit_flow(ball.vertices, ball.faces, box.vertices, box.faces, config)
    assert back.facing_fallback and back.iterations == off.iterations == 90
    assert all(len(v) == 90 for v in back.history.values())
    assert np.array_equal(back.frames(ball.vertices), off.frames(ball.vertices))
    assert not np.array_equal(kept.frames(ball.vertices), off.frames(ball.vertices))  # the term did act
    assert back.clipped == off.clipped and (off.clipped > 40) == (grad_clip < 1)


def test_pulled_apart_compares_the_plain_term_before_and_after():
    from sculpt_cli.pipeline.fit import _pulled_apart

    before, after = [1.0] * 25, [1.0] * 50
    assert not _pulled_apart(before + after, 25)
    assert _pulled_apart(before + after[:25] + [1.1] * 25, 25)
    assert not _pulled_apart(before + [0.5] * 50, 25)
    assert not _pulled_apart(before + [2.0] * 10, 25)  # too few iterations since to judge


def test_sheet_targets_are_covered_from_both_sides():
    """A ball fitted to a bowl with no thickness (60 % of a sphere, wound outward): as wound,
    the ball's underside already faces the way the bowl does and its top is left spanning the
    rim like a lid; told that the bowl is a sheet (``coverage_sheets``), every other bowl point
    pulls in surface facing the other way, and the ball folds into the bowl as a double layer."""
    from sculpt_cli.geometry.metrics import surface_chamfer
    from sculpt_cli.geometry.normalize import normalize_frame
    from sculpt_cli.pipeline.fit import fit_flow

    sphere = trimesh.creation.icosphere(subdivisions=3)
    bowl = trimesh.Trimesh(sphere.vertices, sphere.faces[sphere.triangles_center[:, 2] < 0.2])
    bowl.remove_unreferenced_vertices()
    sv = normalize_frame(sphere.vertices).to_normalized(np.asarray(sphere.vertices))
    tv = normalize_frame(bowl.vertices).to_normalized(np.asarray(bowl.vertices))

    def chamfer(sheets):
        fit = fit_flow(sv, sphere.faces, tv, bowl.faces, FitConfig(iterations=250, coverage_sheets=sheets, threads=1))
        assert fit.target_sheets == (1.0 if sheets else None)
        return surface_chamfer(fit.frames(sv)[-1], sphere.faces, tv, bowl.faces, samples=4000,
                               reference_samples=40_000)

    as_wound, sheet = chamfer(False), chamfer(True)
    assert sheet["chamfer"] < 0.4 * as_wound["chamfer"]
    assert sheet["chamfer"] < 0.008
    assert sheet["a_to_b"] < 0.3 * as_wound["a_to_b"]  # no lid across the rim


def test_frames_do_not_retry_a_simplification_their_source_s_rebuild_could_not_reach(tmp_path, monkeypatch):
    # Sponza's rebuild stopped at 114,708 faces over the 50k budget; each frame then tried again
    # (8-17 s a frame) and stopped at 98-107k: the export took 41 of the blend's 62 s
    import sculpt_cli.pipeline.blend as blend_module

    real = blend_module.make_printable
    calls = []

    def source_rebuild_over_budget(v, f, budget, **kw):
        if "thicken_cells" not in kw:  # the source's rebuild: as if no simplification kept it a solid
            budget = 20_000
        out = real(v, f, budget, **kw)
        calls.append((kw.get("keep_up_to", 0), len(out[1])))
        return out

    monkeypatch.setattr(blend_module, "make_printable", source_rebuild_over_budget)
    ball = trimesh.creation.icosphere(subdivisions=4, radius=1.0)
    from .conftest import write_obj

    src = write_obj(tmp_path / "open.obj", ball.vertices, ball.faces[2:])  # open: rebuilt before the fit
    config = BlendConfig(fit=FitConfig(steps=2, iterations=20), export=ExportConfig(faces=3000), baseline=False)
    r = blend(src, src, tmp_path / "o", config)
    source_faces = calls[0][1]
    assert source_faces > 3000  # over the budget, as Sponza's was
    assert [keep for keep, _ in calls[1:]] == [source_faces] * 2
    kept = [fr for fr in r.report["frames"] if fr["source_faces_kept"]]
    assert kept and all(fr["faces"] == source_faces and fr["check"]["printable"] for fr in kept)


def _corner_tetrahedron(faces: int):
    """A corner tetrahedron (corners at the origin and the three unit points), refined to
    about ``faces`` faces: ``(vertices (V, 3), faces (F, 3))``, wound outward."""
    from sculpt_cli.printable import refine_to_faces

    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=np.float64)
    f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], dtype=np.int64)
    v, f, _ = refine_to_faces(v, f, faces)
    return v, f


def test_a_tetrahedron_inflates_into_a_ball_instead_of_wrapping_it_inside_out():
    """A corner tetrahedron boxed onto a ball lies off the ball's centre, which is outside it:
    its slanted face is nearest to the ball's far side, behind the opposite corner. Fitted
    from there it folds onto the other faces into a two-layer cup that wraps the ball partly
    inside out: a last frame on the ball's surface that encloses a few % of its volume (the
    first fit's share in the record, which must stay under the bound: the failure the refit
    mends). ``blend`` sees that and fits again with the volume term, where every frame grows
    towards the ball's volume without crossing itself."""
    from .conftest import EXAMPLES
    from sculpt_cli.geometry import load_mesh
    from sculpt_cli.geometry.metrics import surface_chamfer
    from sculpt_cli.geometry.normalize import normalize_frame
    from sculpt_cli.pipeline.blend import INSIDE_OUT_VOLUME, enclosed_share, learned_frames
    from sculpt_cli.printable.intersect import self_intersections

    v, faces = _corner_tetrahedron(1000)
    ball = load_mesh(EXAMPLES / "ball.obj").mesh
    sv = normalize_frame(v).to_normalized(v)
    tv = normalize_frame(ball.vertices).to_normalized(np.asarray(ball.vertices))
    frames, fit, _ = learned_frames(sv, faces, tv, ball.faces, BlendConfig(fit=FitConfig(threads=1)))
    shares = [enclosed_share(f, faces, tv, ball.faces) for f in frames]
    record = fit.refit
    assert record["kept"] and record["volume_share"] < INSIDE_OUT_VOLUME
    assert record["volume_share_refit"] == pytest.approx(shares[-1], abs=1e-4)
    assert np.all(np.diff(shares) > 0) and shares[-1] > 0.9
    assert max(len(self_intersections(f, faces)) for f in frames) == 0
    chamfer = surface_chamfer(frames[-1], faces, tv, ball.faces, samples=4000, reference_samples=40_000)
    assert chamfer["chamfer"] < 0.01
    assert fit.iterations == 400 and fit.seconds > 0


def test_a_fit_ending_far_is_fitted_again_longer_and_the_closer_written(sphere_to_box, tmp_path):
    """Ball -> rounded box at 10 iterations ends over the 0.01 bound: the blend fits it again
    from scratch with 3x the iterations and writes that fit, byte for byte the files of one
    30-iteration fit; blend.json and a note say so, and the progress bar runs on over both
    fits. With far_refit 0 there is one fit."""
    src, tgt, _, _ = sphere_to_box
    seen = []

    def progress(stage, done, total, info):
        if stage == "fit":
            seen.append((done, total))

    short = BlendConfig(fit=FitConfig(steps=2, seed=3, iterations=10), baseline=False)
    r = blend(src, tgt, tmp_path / "far", short, progress=progress)
    record = r.report["fit"]["far_refit"]
    assert record["chamfer"] > 0.01 and record["chamfer_refit"] < record["chamfer"] and record["kept"]
    assert record["iterations"] == record["iterations_run"] == 30 and r.report["fit"]["iterations"] == 30
    assert record["iterations_first"] == 10
    # both fits are measured as the report measures the written frame
    final = r.report["metrics"]["learned"]["final_chamfer"]["chamfer"]
    assert final == pytest.approx(record["chamfer_refit"], abs=1e-6)
    assert record["chamfer_quick"] > 0.01
    assert any("a second fit with 3x the iterations (30)" in n and "is the one written" in n
               for n in r.report["notes"]), r.report["notes"]
    assert [d for d, _ in seen] == list(range(1, 41)) and seen[-1] == (40, 40)
    once = blend(src, tgt, tmp_path / "long", replace(short, fit=replace(short.fit, iterations=30), far_refit=0))
    assert once.report["fit"]["far_refit"] is None and not any("--far-refit" in n for n in once.report["notes"])
    for a, b in zip(r.files, once.files):
        assert a.read_bytes() == b.read_bytes()
    off = blend(src, tgt, tmp_path / "off", replace(short, far_refit=0))
    assert off.report["fit"]["far_refit"] is None and off.report["fit"]["iterations"] == 10
    assert off.report["metrics"]["learned"]["final_chamfer"]["chamfer"] > final
    from sculpt_cli.errors import UsageError

    for bad in (-1, 1):
        with pytest.raises(UsageError, match="--far-refit must be 0"):
            BlendConfig(far_refit=bad).validate()


def test_a_longer_refit_that_ends_no_closer_or_wraps_the_target_is_not_written(monkeypatch):
    """The far refit's choice: the first fit stays where the longer one is no closer, or where
    the longer one newly covers the target inside out (under a tenth of its volume); and
    there is no second fit where the quick estimate reads over 0.01 but the report's
    measure of the same frame is within it."""
    from sculpt_cli.pipeline import blend as blend_module

    s = trimesh.creation.icosphere(subdivisions=2)
    sv, sf = np.asarray(s.vertices), np.asarray(s.faces)
    tv = sv * [1.2, 0.9, 0.7]
    # no inside-out check of the first fit, so the patched share is only the far refit's
    cfg = BlendConfig(fit=FitConfig(steps=2, iterations=5), baseline=False, refit_volume_weight=0.0)
    monkeypatch.setattr(blend_module, "_quick_chamfer", lambda *a: 0.0105)
    for measured, shares, kept in (([0.02, 0.03], [0.9, 0.9], False), ([0.02, 0.015], [0.9, 0.05], False),
                                   ([0.02, 0.015], [0.05, 0.06], True), ([0.02, 0.015], [0.9, 0.9], True),
                                   ([0.0098], [], None)):
        m, sh = iter(measured), iter(shares[::-1])  # the refit's share is asked first
        monkeypatch.setattr(blend_module, "_report_chamfer", lambda *a, m=m: next(m))
        monkeypatch.setattr(blend_module, "enclosed_share", lambda *a, sh=sh: next(sh))
        frames, fit, _ = blend_module.learned_frames(sv, sf, tv, sf, cfg)
        if kept is None:  # the report would show 0.0098: one fit
            assert fit.far_refit == {} and fit.iterations == 5
            continue
        assert fit.far_refit["kept"] is kept and fit.iterations == (15 if kept else 5)
        assert fit.far_refit["chamfer"] == measured[0] and fit.far_refit["chamfer_refit"] == measured[1]
        assert fit.far_refit["chamfer_quick"] == 0.0105


def test_far_refit_notes_say_how_close_each_fit_ended():
    from sculpt_cli.pipeline.blend import far_refit_notes

    assert far_refit_notes({}) == []
    [kept] = far_refit_notes({"kept": True, "chamfer": 0.0117, "chamfer_refit": 0.00942, "iterations": 1200,
                              "iterations_run": 1200, "factor": 3, "iterations_first": 400})
    assert kept.startswith("the first fit's last frame ended 0.0117 from the target (over the 0.01 bound)")
    assert "3x the iterations (1200) reached 0.0094, and is the one written" in kept and "--far-refit 0" in kept
    [first] = far_refit_notes({"kept": False, "chamfer": 0.0145, "chamfer_refit": 0.015, "iterations": 1200,
                               "iterations_run": 1200, "factor": 3, "iterations_first": 400})
    assert "reached 0.0150; the first is written" in first


def test_folded_share_counts_the_middle_frames_turned_over_or_grown_tenfold():
    from sculpt_cli.pipeline.blend import folded_share

    s = trimesh.creation.icosphere(subdivisions=2)
    v, f = np.asarray(s.vertices), np.asarray(s.faces)
    still = np.stack([v, v * 1.5, v * 2.0])
    assert folded_share(v, still, f) == 0.0
    # frame 2 mirrored through the xy plane: a face's normal (x, y, z) becomes (-x, -y, z), turned
    # over more than 90 degrees where |z| < 1/sqrt(2); the last frame (the mirror again) does not count
    mirrored = v * [1.0, 1.0, -1.0]
    turned = (np.abs(s.face_normals[:, 2]) < np.sqrt(0.5)).mean()
    assert 0.5 < turned < 0.9
    assert folded_share(v, np.stack([v, mirrored, mirrored]), f) == pytest.approx(turned)
    assert folded_share(v, np.stack([v, v, mirrored]), f) == 0.0
    # one vertex pulled far out grows its faces tenfold: their share of all faces
    grown = v.copy()
    grown[0] *= 40.0
    share = np.isin(f, [0]).any(axis=1).mean()
    assert folded_share(v, np.stack([grown, grown]), f) == pytest.approx(share)
    assert folded_share(v, still[:1], f) == 0.0
    # against the two measures it stands for, frame by frame, on frames crumpled at random
    from sculpt_cli.geometry.metrics import area_change_fraction, flipped_face_fraction

    rng = np.random.default_rng(0)
    frames = np.stack([v + rng.normal(scale=0.05 * t, size=v.shape) for t in range(1, 6)])
    prevs = np.concatenate([v[None], frames[:-1]])
    reference = max(max(flipped_face_fraction(p, q, f), area_change_fraction(v, q, f))
                    for p, q in zip(prevs[:-1], frames[:-1]))
    assert reference > 0.05 and folded_share(v, frames, f) == reference


def test_a_fit_whose_middle_frames_fold_is_fitted_again_with_the_next_seed(sphere_to_box, tmp_path, monkeypatch):
    """Where the first seed's middle frames fold (here: said so by a patched measure), the
    blend fits the next seed and writes it: byte for byte the files of a fit with that seed;
    blend.json and a note say so, and the progress bar runs on over both fits. A retry that
    folds more keeps the first, and the note says it still folds."""
    from sculpt_cli.pipeline import blend as blend_module

    src, tgt, _, _ = sphere_to_box
    cfg = BlendConfig(fit=FitConfig(steps=3, seed=0, iterations=10), baseline=False, far_refit=0)
    shares = iter([0.05, 0.0])
    monkeypatch.setattr(blend_module, "folded_share", lambda *a: next(shares))
    seen = []
    r = blend(src, tgt, tmp_path / "folded", cfg,
              progress=lambda stage, done, total, info: seen.append(done) if stage == "fit" else None)
    retry = r.report["fit"]["fold_retry"]
    assert [x["seed"] for x in retry] == [0, 1] and [x["folded"] for x in retry] == [0.05, 0.0]
    assert r.report["fit"]["seed"] == 1 and seen == list(range(1, 21))
    assert any("fit at seed 0 folded (5.0 %" in n and "seed 1's is the one written" in n for n in r.report["notes"])
    monkeypatch.undo()
    plain = blend(src, tgt, tmp_path / "seed1", replace(cfg, fit=replace(cfg.fit, seed=1), fold_retries=0))
    assert plain.report["fit"]["fold_retry"] is None
    for a, b in zip(r.files, plain.files):
        assert a.read_bytes() == b.read_bytes()
    shares = iter([0.05, 0.08])
    monkeypatch.setattr(blend_module, "folded_share", lambda *a: next(shares))
    worse = blend(src, tgt, tmp_path / "worse", cfg)
    assert worse.report["fit"]["seed"] == 0 and len(worse.report["fit"]["fold_retry"]) == 2
    [note] = [n for n in worse.report["notes"] if "folded" in n]
    assert "the first is written and still folds" in note and "--fold-retries 0" in note
    # with --tries 2 each retry is two more tries from the next unused seed: seeds 2-3, then 4-5
    shares = iter([0.05, 0.04, 0.03])
    monkeypatch.setattr(blend_module, "folded_share", lambda *a: next(shares))
    tried = blend(src, tgt, tmp_path / "tries", replace(cfg, tries=2, fold_retries=2))
    seeds = [x["seed"] for x in tried.report["fit"]["fold_retry"]]
    assert seeds[0] in (0, 1) and seeds[1] in (2, 3) and seeds[2] in (4, 5)
    assert [t["seed"] for t in tried.report["fit"]["tries"]] == [4, 5] and tried.report["fit"]["seed"] == seeds[2]
    from sculpt_cli.errors import UsageError

    with pytest.raises(UsageError, match="--fold-retries must be >= 0"):
        BlendConfig(fold_retries=-1).validate()


def test_a_cube_made_into_the_vase_writes_middle_frames_that_do_not_fold(tmp_path):
    """A 12-triangle CAD cube -> the vase: at seed 0 the first fit's middle frames folded (3.5 %
    of frame 5's faces turned over, the frames overshooting the vase); the written blend's
    do not, whichever seed it took, and its last frame is within the bound."""
    from sculpt_cli.pipeline.blend import FOLDED_BOUND

    from .conftest import EXAMPLES

    cube = tmp_path / "cube.stl"
    trimesh.creation.box((1.0, 1.0, 1.0)).export(cube)
    r = blend(cube, EXAMPLES / "vase.obj", tmp_path / "out", BlendConfig(baseline=False))
    learned = r.report["metrics"]["learned"]
    assert max(learned["max_flipped_intermediate"], learned["max_area_10x_intermediate"]) < FOLDED_BOUND
    assert learned["final_chamfer"]["chamfer"] <= 0.01 and learned["max_progress_lag"] < 0.2
    retry = r.report["fit"]["fold_retry"]
    if retry:  # a first seed that folded, and the one written
        assert retry[0]["folded"] >= FOLDED_BOUND and r.report["fit"]["seed"] != retry[0]["seed"]
    assert all(f["check"]["printable"] for f in r.report["frames"])


def test_fold_notes_say_which_seed_was_written():
    from sculpt_cli.pipeline.blend import fold_notes

    assert fold_notes([], 0) == []
    fits = [{"seed": 0, "folded": 0.0347, "chamfer": 0.0095}, {"seed": 1, "folded": 0.001, "chamfer": 0.006}]
    [note] = fold_notes(fits, 1)
    assert note.startswith("a middle frame of the fit at seed 0 folded (3.5 % of its faces turned over")
    assert "fitted again at seed 1 0.1 %: seed 1's is the one written" in note and "still folds" not in note


def test_naive_pairing_is_each_vertex_s_nearest_sample_even_far_from_the_target():
    from sculpt_cli.geometry.sampling import sample_surface
    from sculpt_cli.pipeline.naive import naive_frames, naive_pairing

    box = trimesh.creation.box(extents=(2.0, 1.0, 0.2))
    # a small sphere well inside the slab's box, far from its surface, as in the blends
    # whose pairing was slow, and one straddling the surface
    for centre, radius in (((0.0, 0.0, 0.0), 0.05), ((0.9, 0.0, 0.1), 0.3)):
        ball = trimesh.creation.icosphere(subdivisions=3, radius=radius)
        sv = ball.vertices + np.asarray(centre)
        partners = naive_pairing(sv, box.vertices, box.faces, seed=3)
        samples = sample_surface(box.vertices, box.faces, len(sv), 3)
        d = ((sv[:, None, :] - samples[None, :, :]) ** 2).sum(-1)
        best = d.min(axis=1)
        got = ((sv - partners) ** 2).sum(-1)
        np.testing.assert_allclose(got, best, rtol=0, atol=1e-15)  # exactly a nearest sample
        frames = naive_frames(sv, partners, 4)
        np.testing.assert_allclose(frames[-1], partners)
        np.testing.assert_allclose(frames[1], 0.5 * (sv + partners))
