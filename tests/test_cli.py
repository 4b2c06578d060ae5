"""The CLI: typer's CliRunner for behaviour, and once as a real subprocess."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from typer.testing import CliRunner

from sculpt_cli import __version__
from sculpt_cli.cli import app

runner = CliRunner()


def test_version():
    r = runner.invoke(app, ["--version"])
    assert r.exit_code == 0 and __version__ in r.output


def test_blend_help_shows_examples():
    r = runner.invoke(app, ["blend", "--help"])
    assert r.exit_code == 0
    assert "sculpt blend" in r.output and "--steps" in r.output


def test_help_keeps_option_names_and_brackets_whole_at_80_columns():
    # rich's boxed help cut long option names short at 80 columns ("--neighbourhood-…") and ate
    # "[default: ...]" written in help text as a style tag
    for command in ("blend", "check", "repair", "preview", "batch", "train"):
        r = runner.invoke(app, [command, "--help"], env={"COLUMNS": "80"}, terminal_width=80)
        assert r.exit_code == 0, r.output
        assert "…" not in r.output
        assert max(len(line) for line in r.output.splitlines()) <= 80
    out = runner.invoke(app, ["blend", "--help"], env={"COLUMNS": "80"}, terminal_width=80).output
    assert "--neighbourhood-weight" in out and "--min-source-faces" in out and "--no-baseline" in out
    assert "source,target[,steps," in runner.invoke(app, ["batch", "--help"], env={"COLUMNS": "240"}).output


def test_brackets_in_file_names_are_printed_not_read_as_markup(tmp_path, sphere_obj):
    # "scan [/final].obj" made rich raise MarkupError (a traceback); "[v2]" vanished from messages
    r = runner.invoke(app, ["check", str(tmp_path / "scan [/final].obj")])
    assert r.exit_code == 3 and "Traceback" not in r.output
    assert f"{tmp_path / 'scan [/final].obj'}: no such file" in r.stderr
    named = tmp_path / "part [v2].obj"
    named.write_bytes(sphere_obj.read_bytes())
    r = runner.invoke(app, ["check", str(named), str(tmp_path / "[red]gone.stl")])
    assert r.exit_code == 3
    assert f"{tmp_path / '[red]gone.stl'}: no such file" in r.stderr
    assert r.stdout.splitlines()[1].startswith(f"{named}\tyes")


@pytest.mark.parametrize("width", [80, 140])
def test_check_on_a_terminal_fits_its_width_and_keeps_names_and_notes_whole(tmp_path, monkeypatch, width):
    import io

    from rich.console import Console

    from sculpt_cli.cli import _check_table
    from sculpt_cli.pipeline.solidify import check_file

    from .conftest import write_obj

    monkeypatch.chdir(tmp_path)  # names as a user types them, short enough for a line
    holed = write_obj(Path("holed [copy 2].obj"), [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]],
                      [[0, 2, 1], [0, 1, 3], [0, 3, 2]])
    soup = dict(check_file(holed), file="soup.stl", self_intersections=None)  # too dense to count
    reports = [check_file(holed), {"file": "[x].stl", "printable": False, "error": "gone"}, soup]
    buf = io.StringIO()
    _check_table(Console(file=buf, width=width, force_terminal=True, color_system=None), reports)
    lines = buf.getvalue().splitlines()
    assert lines and max(len(line) for line in lines) <= width
    text = " ".join(" ".join(line.split()) for line in lines)  # words of wrapped lines rejoined
    for note in reports[0]["notes"]:
        assert " ".join(note.split()) in text
    if width < 100:  # one block per file: the name on a line of its own, whole
        assert any(line.startswith(f"{holed}  printable: no") for line in lines)
        assert any(line.startswith("[x].stl  printable: no") for line in lines)
        assert "crossings not counted" in text and "no crossings" not in text.split("soup.stl")[1]
    else:
        assert [line.split("│")[4].strip() for line in lines if line.startswith("│ soup.stl")] == ["-"]
        assert "printable" in lines[1] + lines[2] and "wall mm" in lines[1] + lines[2]
    assert "gone" not in text  # an unreadable file's error is on stderr, once


def test_blend_exits_1_when_a_frame_it_wrote_is_not_printable(tmp_path, sphere_obj, monkeypatch):
    # it exited 0 with a warning: `sculpt blend a b && slice ...` went on with an open frame
    import dataclasses

    import sculpt_cli.pipeline.blend as blend_module
    from sculpt_cli.printable import check_solid

    real = blend_module.make_printable

    def leaves_a_hole(v, f, budget, **kw):  # frames only (the source is repaired without thicken)
        v2, f2, rec = real(v, f, budget, **kw)
        if "thicken" in kw:
            f2 = f2[1:]
            rec = dataclasses.replace(rec, after=check_solid(v2, f2))
        return v2, f2, rec

    monkeypatch.setattr(blend_module, "make_printable", leaves_a_hole)
    r = runner.invoke(app, ["blend", str(sphere_obj), str(sphere_obj), "--iterations", "5", "--steps", "2",
                            "--no-baseline", "--out", str(tmp_path / "o")])
    assert r.exit_code == 1, r.output
    assert "2 frame(s) are not printable solids: frame_01.stl, frame_02.stl" in r.stderr
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == ["blend.json", "frame_01.stl", "frame_02.stl"]
    pairs = tmp_path / "pairs.csv"  # one row: batch runs it in this process
    pairs.write_text(f"source,target,name\n{sphere_obj},{sphere_obj},ball\n")
    r = runner.invoke(app, ["batch", str(pairs), "--iterations", "5", "--steps", "2", "--out", str(tmp_path / "b")])
    assert r.exit_code == 1, r.output
    assert "ball: 2 frame(s) are not printable solids: frame_01.stl, frame_02.stl" in r.stderr
    row = json.loads((tmp_path / "b" / "batch.json").read_text())["rows"][0]
    assert row["status"] == "ok" and row["unprintable"] == ["frame_01.stl", "frame_02.stl"]


def test_missing_file_is_one_red_line_exit_3(tmp_path, sphere_obj):
    r = runner.invoke(app, ["blend", str(sphere_obj), str(tmp_path / "cow.obj"), "--out", str(tmp_path / "o")])
    assert r.exit_code == 3
    assert "cow.obj: no such file" in r.output
    assert "Traceback" not in r.output
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


def test_bad_option_is_exit_2(tmp_path, sphere_obj):
    r = runner.invoke(app, ["blend", str(sphere_obj), str(sphere_obj), "--size", "-5", "--out", str(tmp_path)])
    assert r.exit_code == 2 and "--size" in r.output
    r = runner.invoke(app, ["blend", str(sphere_obj), str(sphere_obj), "--format", "dwg", "--out", str(tmp_path)])
    assert r.exit_code == 2 and "--format" in r.output
    r = runner.invoke(app, ["blend", str(sphere_obj), str(sphere_obj), "--fold-weight", "-1", "--out", str(tmp_path)])
    assert r.exit_code == 2 and "weights" in r.output


def test_blend_with_no_iterations_and_no_model_is_refused(tmp_path, sphere_obj, box_obj):
    # it wrote 8 frames of the source, stretched to the target's box, and called that a blend
    out = tmp_path / "out"
    r = runner.invoke(app, ["blend", str(sphere_obj), str(box_obj), "--iterations", "0", "--out", str(out)])
    assert r.exit_code == 2, r.output
    assert "--iterations 0" in r.output and len(r.output.strip().splitlines()) == 1
    assert not out.exists() or not any(out.iterdir())


@pytest.mark.parametrize("command", ["blend", "repair"])
def test_size_below_a_millimetre_is_refused_with_the_unit(tmp_path, sphere_obj, command):
    # --size 0.001 (metres meant) wrote a 1 um part; 0.1 (centimetres meant) a 0.1 mm one
    out = tmp_path / "out"
    args = [str(sphere_obj), str(sphere_obj)] if command == "blend" else [str(sphere_obj)]
    r = runner.invoke(app, [command, *args, "--size", "0.1", "--out", str(out)])
    assert r.exit_code == 2, r.output
    assert "--size" in r.output and "millimetres" in r.output and len(r.output.strip().splitlines()) == 1
    assert not out.exists() or not any(out.iterdir())


@pytest.mark.parametrize("option,value", [("--size", "inf"), ("--size", "nan"), ("--min-wall", "nan"),
                                          ("--seed", "-1"), ("--neighbourhood-weight", "nan"),
                                          ("--area-weight", "inf"), ("--coverage-facing", "nan"),
                                          ("--coverage-facing", "-0.1")])
def test_non_finite_or_negative_numbers_are_refused_before_any_work(tmp_path, sphere_obj, option, value):
    # --size inf wrote frames of infinite coordinates (exit 0); --seed -1 and a NaN weight
    # were internal errors
    out = tmp_path / "out"
    r = runner.invoke(app, ["blend", str(sphere_obj), str(sphere_obj), option, value, "--out", str(out)])
    assert r.exit_code == 2, r.output
    assert option in r.output and len(r.output.strip().splitlines()) == 1
    assert not out.exists() or not any(out.iterdir())


def test_blend_cli_writes_frames_and_json(tmp_path, sphere_obj, box_obj, monkeypatch):
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    out = tmp_path / "out"
    r = runner.invoke(app, ["blend", str(sphere_obj), str(box_obj), "--steps", "3", "--iterations", "60",
                            "--out", str(out), "--json"])
    assert r.exit_code == 0, r.output
    report = json.loads(r.stdout)
    assert [f["file"] for f in report["frames"]] == ["frame_01.stl", "frame_02.stl", "frame_03.stl"]
    assert report["fit"]["threads"] == 1  # one thread unless asked: other work on the cores costs it little
    assert (out / "blend.json").exists()
    # a second run refuses to overwrite, --force allows it
    r2 = runner.invoke(app, ["blend", str(sphere_obj), str(box_obj), "--steps", "3", "--iterations", "5",
                             "--out", str(out)])
    assert r2.exit_code == 3 and "--force" in r2.output
    r3 = runner.invoke(app, ["blend", str(sphere_obj), str(box_obj), "--steps", "3", "--iterations", "5",
                             "--out", str(out), "--force", "--format", "obj", "--fold-weight", "0",
                             "--area-weight", "0", "--threads", "1", "--refit-volume-weight", "0",
                             "--far-refit", "0", "--fold-retries", "0"])
    assert r3.exit_code == 0
    written = json.loads((out / "blend.json").read_text())
    fit = written["config"]["fit"]
    assert fit["fold_weight"] == 0 and fit["area_weight"] == 0  # the paper's loss, recorded
    assert written["config"]["refit_volume_weight"] == 0 and written["fit"]["inside_out_refit"] is None
    # 5 iterations end far from the box, but --far-refit 0 fits once
    assert written["config"]["far_refit"] == 0 and written["fit"]["far_refit"] is None
    assert written["config"]["fold_retries"] == 0 and written["fit"]["fold_retry"] is None
    assert written["fit"]["iterations"] == 5
    r4 = runner.invoke(app, ["blend", str(sphere_obj), str(box_obj), "--far-refit", "1", "--out", str(out), "--force"])
    assert r4.exit_code == 2 and "--far-refit must be 0" in r4.output and len(r4.output.strip().splitlines()) == 1
    r5 = runner.invoke(app, ["blend", str(sphere_obj), str(box_obj), "--long-edges", "0.5", "--out", str(out), "--force"])
    assert r5.exit_code == 2 and "--long-edges must be 0" in r5.output and len(r5.output.strip().splitlines()) == 1
    assert fit["threads"] == 1 and written["fit"]["threads"] == 1
    assert r3.stdout.split() == [str(out / f"frame_0{i}.obj") for i in (1, 2, 3)]


def test_real_subprocess(tmp_path, sphere_obj, box_obj):
    out = tmp_path / "sub"
    env = dict(os.environ)
    proc = subprocess.run(
        [sys.executable, "-m", "sculpt_cli.cli", "blend", str(sphere_obj), str(box_obj),
         "--steps", "2", "--iterations", "30", "--out", str(out)],
        capture_output=True, text=True, env=env, timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == [str(out / "frame_01.stl"), str(out / "frame_02.stl")]
    # the default --out (blends/ in the working folder) may already hold the README's blend:
    # a missing input must still be the error reported
    bad = subprocess.run([sys.executable, "-m", "sculpt_cli.cli", "blend", str(sphere_obj), str(tmp_path / "x.obj")],
                         capture_output=True, text=True, timeout=300)
    assert bad.returncode == 3
    assert "x.obj: no such file" in bad.stderr and "Traceback" not in bad.stderr


def test_sigterm_stops_a_blend_as_ctrl_c_does(tmp_path, sphere_obj, box_obj):
    # kill, a scheduler, docker stop: the run unwinds (its temporary files removed), exit 130
    import signal
    import time

    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "sculpt_cli", "blend", str(sphere_obj), str(box_obj),
                             "--iterations", "5000", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while not out.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.1)
    time.sleep(1.0)  # into the fit
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "interrupted" in stderr and "Traceback" not in stderr
    assert not out.exists() or list(out.iterdir()) == []


def _bad_inputs(tmp_path, sphere):
    """(name, path) of every kind of unusable input the CLI must refuse with exit 3."""
    from .conftest import write_obj

    cases = {}
    cases["missing"] = tmp_path / "missing.obj"
    (tmp_path / "folder.obj").mkdir()
    cases["folder"] = tmp_path / "folder.obj"
    (tmp_path / "empty.stl").write_bytes(b"")
    cases["empty"] = tmp_path / "empty.stl"
    rnd = bytes(range(256)) * 8
    (tmp_path / "random.obj").write_bytes(rnd)
    cases["random_obj"] = tmp_path / "random.obj"
    (tmp_path / "random.stl").write_bytes(rnd)
    cases["random_stl"] = tmp_path / "random.stl"
    (tmp_path / "text.obj").write_text("hello\nworld\n")
    cases["text"] = tmp_path / "text.obj"
    (tmp_path / "page.obj").write_text("<html><body>404</body></html>")
    cases["html"] = tmp_path / "page.obj"
    sphere.export(tmp_path / "cut.stl")
    data = (tmp_path / "cut.stl").read_bytes()
    (tmp_path / "cut.stl").write_bytes(data[: len(data) // 3])
    cases["truncated_stl"] = tmp_path / "cut.stl"
    for ext in ("ply", "glb", "off"):  # cut off inside what their headers declare
        data = sphere.export(file_type=ext)
        data = data.encode("ascii") if isinstance(data, str) else data
        (tmp_path / f"cut.{ext}").write_bytes(data[: len(data) // 2])
        cases[f"truncated_{ext}"] = tmp_path / f"cut.{ext}"
    text = write_obj(tmp_path / "whole.obj", sphere.vertices, sphere.faces).read_bytes()
    (tmp_path / "cut.obj").write_bytes(text[: text.rindex(b"\nf ") + 5])  # inside the last face
    cases["truncated_obj"] = tmp_path / "cut.obj"
    v = sphere.vertices.copy()
    v[0] = np.inf
    cases["inf"] = write_obj(tmp_path / "inf.obj", v, sphere.faces)
    (tmp_path / "range.off").write_text("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 9\n")
    cases["index_out_of_range"] = tmp_path / "range.off"
    (tmp_path / "cloud.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 1\n")
    cases["no_faces"] = tmp_path / "cloud.obj"
    cases["one_point"] = write_obj(tmp_path / "dot.obj", np.ones((3, 3)), [[0, 1, 2]])
    (tmp_path / "model.dwg").write_text("x")
    cases["unknown_extension"] = tmp_path / "model.dwg"
    return cases


def test_every_bad_input_is_one_line_exit_3_nothing_written(tmp_path, sphere, sphere_obj):
    for name, path in _bad_inputs(tmp_path, sphere).items():
        out = tmp_path / f"out_{name}"
        r = runner.invoke(app, ["blend", str(path), str(sphere_obj), "--out", str(out), "--iterations", "5"])
        assert r.exit_code == 3, (name, r.output)
        lines = [l for l in r.output.splitlines() if l.strip()]
        assert len(lines) == 1 and path.name in lines[0], (name, r.output)
        assert "Traceback" not in r.output
        assert not out.exists(), name


def test_a_flat_sheet_source_blends_as_a_plate_of_min_wall(tmp_path, sphere_obj):
    """A sheet encloses nothing, so it was refused as a source; it is now rebuilt as a wall of
    --min-wall (1 mm at the frames' 100 mm), and --min-wall 0 refuses it, saying so."""
    from .conftest import write_obj

    sheet = write_obj(tmp_path / "sheet.obj", [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], [[0, 1, 2], [0, 2, 3]])
    r = runner.invoke(app, ["blend", str(sheet), str(sphere_obj), "--out", str(tmp_path / "none"),
                            "--iterations", "5", "--min-wall", "0"])
    assert r.exit_code == 3 and "a --min-wall above 0" in r.output and not (tmp_path / "none").exists()
    out = tmp_path / "plate"
    r = runner.invoke(app, ["blend", str(sheet), str(sphere_obj), "--out", str(out), "--steps", "2",
                            "--iterations", "30", "--no-baseline", "--json"])
    assert r.exit_code == 0, r.output
    report = json.loads(r.output)
    assert "thickened" in " ".join(report["inputs"]["source_rebuilt"]["actions"])
    from sculpt_cli.geometry import load_mesh

    first = load_mesh(out / "frame_01.stl").mesh
    assert first.is_watertight and first.volume > 0


def test_too_large_and_unwritable_output(tmp_path, sphere_obj):
    r = runner.invoke(app, ["blend", str(sphere_obj), str(sphere_obj), "--max-faces", "100", "--out",
                            str(tmp_path / "o")])
    assert r.exit_code == 3 and "--max-faces" in r.output
    blocker = tmp_path / "file"
    blocker.write_text("x")
    r = runner.invoke(app, ["blend", str(sphere_obj), str(sphere_obj), "--out", str(blocker / "sub")])
    assert r.exit_code == 3 and "cannot write" in r.output
    # a name longer than the file system allows (255 bytes) was an internal error
    for args in (["blend", str(sphere_obj), str(sphere_obj), "--out", str(tmp_path / ("n" * 300))],
                 ["repair", str(sphere_obj), "--out", str(tmp_path / ("n" * 300 + ".stl"))],
                 ["check", str(tmp_path / ("n" * 300 + ".obj"))]):
        r = runner.invoke(app, args)
        assert r.exit_code == 3 and r.output.strip().endswith(f"{args[-1][-14:]}: File name too long"), r.output
        assert "internal error" not in r.output and len(r.output.strip().splitlines()) == 1


def test_a_disk_that_fills_while_writing_is_one_line_exit_3_nothing_left(tmp_path, sphere_obj, monkeypatch):
    import errno
    import pathlib

    real = pathlib.Path.write_bytes

    def full(self, data):
        if self.name.endswith(".part"):
            real(self, data[:10])  # what a full disk takes before it refuses
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(self, data)

    monkeypatch.setattr(pathlib.Path, "write_bytes", full)
    out = tmp_path / "prints"
    r = runner.invoke(app, ["repair", str(sphere_obj), "--out", str(out / "ball.stl")])
    assert r.exit_code == 3, r.output
    assert "ball.stl: could not be written (No space left on device)" in r.output
    assert "Traceback" not in r.output and len(r.output.strip().splitlines()) == 1
    assert not out.exists() or os.listdir(out) == []


def test_cli_and_check_do_not_import_torch(tmp_path, sphere_obj):
    """Shell pipelines call ``sculpt check`` per file: it must not pay for importing torch."""
    code = ("import sys; from typer.testing import CliRunner; from sculpt_cli.cli import app; "
            f"r = CliRunner().invoke(app, ['check', {str(sphere_obj)!r}]); "
            "assert r.exit_code == 0, r.output; assert 'torch' not in sys.modules, 'torch imported'")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr


def test_check_piped_prints_one_tab_separated_line_per_file(tmp_path, sphere_obj):
    from .conftest import write_obj

    holed = write_obj(tmp_path / "a_very_long_file_name_that_a_table_would_cut_short.obj",
                      [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], [[0, 2, 1], [0, 1, 3], [0, 3, 2]])
    r = runner.invoke(app, ["check", str(sphere_obj), str(holed)])  # CliRunner's stdout is no terminal
    assert r.exit_code == 1  # one file is not printable
    lines = r.stdout.strip().splitlines()
    assert lines[0].split("\t")[:2] == ["file", "printable"]
    rows = [line.split("\t") for line in lines[1:]]
    assert [(Path(f).name, ok) for f, ok, *_ in rows] == [
        (sphere_obj.name, "yes"), (holed.name, "no")]  # whole names, for grep and awk
    assert all(len(row) == len(lines[0].split("\t")) for row in rows)


def test_check_piped_escapes_tabs_and_line_breaks_in_file_names(tmp_path, sphere):
    """A file name with a tab or a line break (possible on Linux, and a download's name can be
    anything) split its line into more fields or two lines, so `awk -F'\\t'` read the wrong
    column; they are written as \\t and \\n (a backslash as \\\\), as `ls -b` does."""
    from .conftest import write_obj

    odd = write_obj(tmp_path / "scan\tv2\nfinal\\x.obj", sphere.vertices, sphere.faces)
    r = runner.invoke(app, ["check", str(odd)])
    assert r.exit_code == 0, r.output
    lines = r.stdout.strip().split("\n")
    header, row = lines[0].split("\t"), lines[1].split("\t")
    assert len(lines) == 2 and len(row) == len(header)
    assert row[0].endswith("scan\\tv2\\nfinal\\\\x.obj") and row[1] == "yes"


def test_check_reports_every_file_when_one_cannot_be_read(tmp_path, sphere_obj):
    # sculpt check prints/*.stl with one damaged file printed nothing for the others
    broken = tmp_path / "broken.stl"
    broken.write_bytes(b"\x00" * 10)
    r = runner.invoke(app, ["check", str(sphere_obj), str(broken), str(sphere_obj)])
    assert r.exit_code == 3, r.output
    rows = [line.split("\t") for line in r.stdout.strip().splitlines()[1:]]
    assert [(Path(f).name, ok) for f, ok, *_ in rows] == [(sphere_obj.name, "yes"), ("broken.stl", "no"),
                                                          (sphere_obj.name, "yes")]
    assert rows[1][-1].startswith(f"{broken}: ") and len(rows[1]) == len(rows[0])
    assert [line for line in r.stderr.splitlines() if line.strip()] == [f"error: {rows[1][-1]}"]
    reports = json.loads(runner.invoke(app, ["check", str(broken), str(sphere_obj), "--json"]).stdout)
    assert reports[0] == {"file": str(broken), "printable": False, "error": rows[1][-1]}
    assert reports[1]["printable"]


def test_check_of_a_folder_checks_its_mesh_files(tmp_path, sphere_obj):
    # sculpt check blends/ was "is a folder, not a mesh file"; preview already took folders
    prints = tmp_path / "prints"
    prints.mkdir()
    for name in ("b.obj", "a.obj"):
        (prints / name).write_bytes(sphere_obj.read_bytes())
    (prints / "notes.txt").write_text("not a mesh")
    r = runner.invoke(app, ["check", str(prints)])
    assert r.exit_code == 0, r.output
    assert [line.split("\t")[0] for line in r.stdout.strip().splitlines()[1:]] == [
        str(prints / "a.obj"), str(prints / "b.obj")]
    (tmp_path / "empty").mkdir()
    r = runner.invoke(app, ["check", str(tmp_path / "empty"), str(sphere_obj)])
    assert r.exit_code == 3 and "empty: no mesh files in this folder" in r.stderr


def test_check_says_what_mends_a_mesh_that_would_not_print(tmp_path, sphere):
    from .conftest import write_obj

    sphere_obj = write_obj(tmp_path / "ball.obj", sphere.vertices * 20, sphere.faces)  # 40 mm across

    holed = write_obj(tmp_path / "holed.obj", [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]],
                      [[0, 2, 1], [0, 1, 3], [0, 3, 2]])
    sheet = write_obj(tmp_path / "sheet.obj", [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], [[0, 1, 2], [0, 2, 3]])
    reports = json.loads(runner.invoke(app, ["check", str(holed), str(sheet), str(sphere_obj), "--json"]).stdout)
    notes = {Path(r["file"]).name: r["notes"] for r in reports}
    # three faces of a tetrahedron: an open corner, a sheet its repair fills and closes
    assert any("open sheet" in n and "`sculpt repair` fills" in n and "--min-wall" in n for n in notes["holed.obj"])
    assert any("flat sheet" in n and "--min-wall" in n for n in notes["sheet.obj"])
    assert notes[sphere_obj.name] == []  # a printable mesh gets no such note


def test_check_keeps_a_tiny_part_s_size_and_says_it_is_probably_in_other_units(tmp_path, sphere):
    from .conftest import write_obj

    tiny = write_obj(tmp_path / "in_metres.obj", sphere.vertices * 2e-5, sphere.faces)  # 40 micrometres
    r = runner.invoke(app, ["check", str(tiny), "--json"])
    report = json.loads(r.stdout)[0]
    assert abs(max(report["bbox_mm"]) - 4e-5) < 1e-6  # not rounded away to 0
    assert report["volume_mm3"] > 0
    assert len(report["notes"]) == 1 and "--size" in report["notes"][0]
    r = runner.invoke(app, ["check", str(tiny)])
    header, row = r.stdout.strip().splitlines()
    assert "4e-05" in row.split("\t")[header.split("\t").index("bbox mm")]


def test_check_asks_whether_a_part_two_millimetres_long_is_in_inches(tmp_path, sphere):
    """CAD in imperial units writes a 2 inch part as 2: read as 2 mm, it is no part anyone
    prints at that size. The note names the units that give a printable size, with the size."""
    from .conftest import write_obj

    inch = write_obj(tmp_path / "bracket.obj", sphere.vertices, sphere.faces)  # 2 across
    report = json.loads(runner.invoke(app, ["check", str(inch), "--json"]).stdout)[0]
    note = [n for n in report["notes"] if "longest side" in n]
    assert len(note) == 1 and "inches (50.8 mm)" in note[0] and "centimetres (20 mm)" in note[0], report["notes"]
    assert "metres (2e+03 mm)" not in note[0] and "--size" in note[0]
    dragon = write_obj(tmp_path / "scan.obj", sphere.vertices * 0.1, sphere.faces)  # 0.2 across: metres
    note = [n for n in json.loads(runner.invoke(app, ["check", str(dragon), "--json"]).stdout)[0]["notes"]
            if "longest side" in n]
    assert len(note) == 1 and "metres (200 mm)" in note[0] and "inches" not in note[0]


def test_check_says_a_part_two_metres_long_is_probably_in_other_units(tmp_path, sphere):
    from .conftest import write_obj

    huge = write_obj(tmp_path / "in_micrometres.obj", sphere.vertices * 25_000, sphere.faces)  # 50 m
    report = json.loads(runner.invoke(app, ["check", str(huge), "--json"]).stdout)[0]
    assert any("micrometres" in n and "--size" in n for n in report["notes"])
    normal = write_obj(tmp_path / "in_mm.obj", sphere.vertices * 50, sphere.faces)  # 100 mm
    report = json.loads(runner.invoke(app, ["check", str(normal), "--json"]).stdout)[0]
    assert not any("units" in n for n in report["notes"])


def test_check_asks_of_a_declared_unit_whether_the_coordinates_were_written_in_another(tmp_path, sphere):
    """A glTF's coordinates are metres by its specification; an exporter that writes a 100 mm
    model's numbers unscaled makes it 100 m long. The note named micrometres for it, a unit no
    such file can be in; it now says the file was read in the unit it declares and asks whether
    the coordinates were written in another (millimetres)."""
    glb = tmp_path / "unscaled.glb"
    glb.write_bytes((sphere.copy().apply_scale(50)).export(file_type="glb"))  # 100 "metres"
    report = json.loads(runner.invoke(app, ["check", str(glb), "--json"]).stdout)[0]
    note = [n for n in report["notes"] if "longest side" in n]
    assert len(note) == 1 and "as the file declares" in note[0] and "millimetres" in note[0], report["notes"]
    assert "micrometres" not in note[0] and "--size" in note[0]


def test_check_prints_an_absurdly_large_part_s_size_in_significant_figures(tmp_path, sphere):
    """A part 2e12 mm long (far past any printer, within the coordinate limit) printed its
    volume as a 37-digit number; lengths and volumes from 1e9 up are in significant figures."""
    from .conftest import write_obj

    huge = write_obj(tmp_path / "huge.obj", sphere.vertices * 1e12, sphere.faces)
    header, row = runner.invoke(app, ["check", str(huge)]).stdout.strip().splitlines()
    fields = dict(zip(header.split("\t"), row.split("\t")))
    assert fields["bbox mm"] == "2e+12 x 2e+12 x 2e+12"
    assert fields["volume mm3"].startswith("4.") and fields["volume mm3"].endswith("e+36")


def test_check_notes_a_wall_too_thin_to_print(tmp_path):
    import trimesh

    from .conftest import write_obj

    plate = trimesh.creation.box(extents=[40.0, 30.0, 0.05])  # a closed solid, 0.05 mm thick
    path = write_obj(tmp_path / "foil.obj", plate.vertices, plate.faces)
    report = json.loads(runner.invoke(app, ["check", str(path), "--json"]).stdout)[0]
    assert report["printable"]  # a valid solid: the note warns, it does not fail the file
    assert report["thinnest_wall_mm"] < 0.1
    assert any("thinnest wall" in n for n in report["notes"])


def test_a_missing_input_is_reported_before_an_existing_output(tmp_path, sphere_obj):
    """Mistyping an input next to an earlier blend's folder: the input is the problem."""
    out = tmp_path / "blends"
    out.mkdir()
    (out / "frame_01.stl").write_text("an earlier frame")
    r = runner.invoke(app, ["blend", str(sphere_obj), str(tmp_path / "typo.obj"), "--out", str(out)])
    assert r.exit_code == 3 and "typo.obj: no such file" in r.output
    r = runner.invoke(app, ["repair", str(tmp_path / "typo.obj"), "--out", str(out / "frame_01.stl")])
    assert r.exit_code == 3 and "typo.obj: no such file" in r.output
    assert (out / "frame_01.stl").read_text() == "an earlier frame"


def test_check_of_a_triangle_soup_too_dense_to_search_says_so_instead_of_failing(tmp_path):
    # 30,000 random triangles in a unit cube: more candidate pairs than the crossing search
    # holds, which `check` reported as an internal error (MemoryError) before
    import trimesh

    rng = np.random.default_rng(0)
    v = rng.random((90_000, 3)) * 50
    soup = tmp_path / "hairball.stl"
    trimesh.Trimesh(v, np.arange(len(v)).reshape(-1, 3), process=False).export(soup)
    r = runner.invoke(app, ["check", str(soup), "--json"])
    assert r.exit_code == 1, r.output
    report = json.loads(r.stdout)[0]
    assert report["printable"] is False and report["self_intersections"] is None
    assert any("count crossings" in n for n in report["notes"])


def test_preview_and_check_refuse_unusable_options(tmp_path, sphere_obj):
    # a contact sheet named .txt was written as a PNG anyway; --columns 0 and --max-faces 0
    # now say what is expected
    pics = tmp_path / "pics"
    for args, option in ((["preview", str(sphere_obj), "--out", str(pics / "sheet.txt")], "--out"),
                         (["preview", str(sphere_obj), "--out", str(pics / "s.png"), "--columns", "0"],
                          "--columns"),
                         (["check", str(sphere_obj), "--max-faces", "0"], "--max-faces")):
        r = runner.invoke(app, args)
        assert r.exit_code == 2 and option in r.output, r.output
    assert not pics.exists()


def test_repair_on_a_terminal_says_what_it_did(tmp_path, sphere, monkeypatch):
    # it printed only the output path: a user watching could not tell a rebuild from a copy
    import io

    from rich.console import Console

    import sculpt_cli.cli as cli

    from .conftest import write_obj

    screen = io.StringIO()
    monkeypatch.setattr(cli, "err", Console(file=screen, force_terminal=True, color_system=None, width=200))
    holed = write_obj(tmp_path / "holed [red].obj", sphere.vertices, sphere.faces[2:])
    r = runner.invoke(app, ["repair", str(holed), "--out", str(tmp_path / "fixed.stl")])
    assert r.exit_code == 0, r.output
    faces = json.loads(runner.invoke(app, ["check", str(tmp_path / "fixed.stl"), "--json"]).stdout)[0]["faces"]
    lines = [re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", line) for line in screen.getvalue().splitlines()]
    said = [line for line in lines if line.startswith("remeshed")]  # the rebuild grows to the face budget
    assert len(said) == 1 and said[0].endswith((f"; {faces:,} faces", f"simplified to {faces} faces")), lines
    write_obj(tmp_path / "whole.obj", sphere.vertices, sphere.faces)
    runner.invoke(app, ["repair", str(tmp_path / "whole.obj"), "--out", str(tmp_path / "same.stl")])
    assert f"its surface kept as is; {len(sphere.faces):,} faces" in screen.getvalue()


def test_repair_on_a_terminal_says_when_it_missed_the_face_budget(tmp_path, sphere, monkeypatch):
    """Where no simplification keeps the solid whole (thin walls crossing when decimated), the
    file keeps more faces than --faces asked for; the summary said only the count, as if the
    budget had been met."""
    import io

    import fast_simplification
    from rich.console import Console

    import sculpt_cli.cli as cli

    from .conftest import write_obj

    screen = io.StringIO()
    monkeypatch.setattr(cli, "err", Console(file=screen, force_terminal=True, color_system=None, width=200))
    # every decimation comes back open (its first face gone), so none is kept
    real = fast_simplification.simplify
    monkeypatch.setattr(fast_simplification, "simplify", lambda *a, **k: (lambda v, f: (v, f[1:]))(*real(*a, **k)))
    write_obj(tmp_path / "whole.obj", sphere.vertices, sphere.faces)
    r = runner.invoke(app, ["repair", str(tmp_path / "whole.obj"), "--out", str(tmp_path / "same.stl"),
                            "--faces", "100"])
    assert r.exit_code == 0, r.output
    said = screen.getvalue()
    assert f"{len(sphere.faces):,} faces (over the 100-face budget: simplifying further broke the solid)" in said
    seen = len(said)
    runner.invoke(app, ["repair", str(tmp_path / "whole.obj"), "--out", str(tmp_path / "kept.stl")])
    rest = screen.getvalue()[seen:]
    assert f"kept as is; {len(sphere.faces):,} faces" in rest and "over the" not in rest


def test_repair_never_overwrites_its_input_and_writes_into_a_folder(tmp_path, sphere_obj):
    # --out naming the input with --force replaced the user's original; an existing folder
    # as --out was an internal error (IsADirectoryError)
    before = sphere_obj.read_bytes()
    r = runner.invoke(app, ["repair", str(sphere_obj), "--out", str(sphere_obj), "--force"])
    assert r.exit_code == 3 and "is the input file" in r.output
    assert sphere_obj.read_bytes() == before
    folder = tmp_path / "fixed"
    folder.mkdir()
    r = runner.invoke(app, ["repair", str(sphere_obj), "--out", str(folder)])
    assert r.exit_code == 0, r.output
    assert (folder / f"{sphere_obj.stem}.stl").is_file()
    # a compressed input is named without its archive extension: ball.stl.gz -> ball.stl
    import gzip

    packed = tmp_path / "ball.obj.gz"
    packed.write_bytes(gzip.compress(sphere_obj.read_bytes()))
    r = runner.invoke(app, ["repair", str(packed), "--out", str(folder)])
    assert r.exit_code == 0, r.output
    assert (folder / "ball.stl").is_file() and not (folder / "ball.obj.stl").exists()
    # a folder that does not exist yet, said by its trailing slash, was written as a file
    r = runner.invoke(app, ["repair", str(sphere_obj), "--out", str(tmp_path / "new") + "/"])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "new" / f"{sphere_obj.stem}.stl").is_file()


def test_standard_input_in_a_shell_pipeline(tmp_path, sphere_obj):
    # cat ball.obj | sculpt check - ; ... | sculpt repair - --out prints/
    data = sphere_obj.read_bytes()
    check = subprocess.run([sys.executable, "-m", "sculpt_cli.cli", "check", "-"], input=data,
                           capture_output=True, timeout=120)
    assert check.returncode == 0, check.stderr
    assert check.stdout.decode().splitlines()[1].split("\t")[:2] == ["-", "yes"]
    r = runner.invoke(app, ["repair", "-", "--out", str(tmp_path / "prints") + "/"], input=data)
    assert r.exit_code == 0, r.output
    assert (tmp_path / "prints" / "stdin.stl").is_file()
    # ... | sculpt repair - --out - | next-tool: the mesh's bytes, nothing else, on stdout
    r = runner.invoke(app, ["repair", "-", "--out", "-", "--format", "3mf"], input=data)
    assert r.exit_code == 0, r.output
    piped = tmp_path / "piped.3mf"
    piped.write_bytes(r.stdout_bytes)
    from sculpt_cli.pipeline.solidify import check_file

    assert check_file(piped)["printable"]
    r = runner.invoke(app, ["repair", str(sphere_obj), "--out", "-", "--json"])
    assert r.exit_code == 2 and "--json cannot go there too" in r.output
    r = runner.invoke(app, ["check", "-"], input=b"no mesh here\n")
    assert r.exit_code == 3 and "<stdin>: cannot tell its mesh format" in r.output
    r = runner.invoke(app, ["blend", "-", "-", "--out", str(tmp_path / "b")], input=data)
    assert r.exit_code == 2 and "only one of the two meshes" in r.output
    assert not (tmp_path / "b").exists()


def test_library_warnings_stay_out_of_the_one_line_error(tmp_path):
    """numpy's RuntimeWarnings from inside a parser (a fuzzed file made trimesh cast invalid
    values) printed two lines of warning before sculpt's own error. A real process: pytest
    records warnings itself, so CliRunner never sees them."""
    (tmp_path / "x.obj").write_text("v 0 0 0\n")
    code = (
        "import sys, warnings\n"
        "import sculpt_cli.pipeline.solidify as s\n"
        "from sculpt_cli.errors import InputError\n"
        "def fake(path, **kw):\n"
        "    warnings.warn('invalid value encountered in cast', RuntimeWarning)\n"
        "    raise InputError(f'{path}: broken')\n"
        "s.load_mesh = fake\n"
        "from sculpt_cli.cli import app\n"
        "sys.argv = ['sculpt', 'check', sys.argv[1]] + sys.argv[2:]\n"
        "app()\n"
    )
    for extra, expect_warning in (([], False), (["--debug"], True)):
        r = subprocess.run([sys.executable, "-c", code, str(tmp_path / "x.obj"), *extra],
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 3, r.stderr
        assert ("RuntimeWarning" in r.stderr) == expect_warning, r.stderr
        if not expect_warning:
            assert r.stderr.strip().splitlines() == [f"error: {tmp_path / 'x.obj'}: broken"]
