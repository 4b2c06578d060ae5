"""The CLI: typer's CliRunner for behaviour, and once as a real subprocess."""

import json
import os
import subprocess
import sys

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


def test_blend_cli_writes_frames_and_json(tmp_path, sphere_obj, box_obj):
    out = tmp_path / "out"
    r = runner.invoke(app, ["blend", str(sphere_obj), str(box_obj), "--steps", "3", "--iterations", "60",
                            "--out", str(out), "--json"])
    assert r.exit_code == 0, r.output
    report = json.loads(r.stdout)
    assert [f["file"] for f in report["frames"]] == ["frame_01.stl", "frame_02.stl", "frame_03.stl"]
    assert (out / "blend.json").exists()
    # a second run refuses to overwrite, --force allows it
    r2 = runner.invoke(app, ["blend", str(sphere_obj), str(box_obj), "--steps", "3", "--iterations", "5",
                             "--out", str(out)])
    assert r2.exit_code == 3 and "--force" in r2.output
    r3 = runner.invoke(app, ["blend", str(sphere_obj), str(box_obj), "--steps", "3", "--iterations", "5",
                             "--out", str(out), "--force", "--format", "obj"])
    assert r3.exit_code == 0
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
    bad = subprocess.run([sys.executable, "-m", "sculpt_cli.cli", "blend", str(sphere_obj), str(tmp_path / "x.obj")],
                         capture_output=True, text=True, timeout=300)
    assert bad.returncode == 3
    assert "x.obj: no such file" in bad.stderr and "Traceback" not in bad.stderr
