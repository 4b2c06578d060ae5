"""sculpt batch: tables, stdin, all pairs, failures, resume, processes and Dask."""

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from sculpt_cli.cli import app
from sculpt_cli.config import BlendConfig, FitConfig
from sculpt_cli.errors import InputError
from sculpt_cli.pipeline.batch import MAX_NAME_BYTES, decode_table, pair_name, read_pairs, run_batch

runner = CliRunner()
FAST = ["--iterations", "20", "--steps", "2", "--faces", "5000"]


@pytest.fixture
def meshes(tmp_path, sphere_obj, box_obj):
    return tmp_path, sphere_obj, box_obj


def test_read_pairs_csv_and_jsonl(tmp_path):
    rows = read_pairs("source,target,steps,name\na.obj,b.obj,3,x\nb.obj,a.obj,,\n", "p.csv", tmp_path)
    assert [r.name for r in rows] == ["x", "b__a"]
    assert rows[0].steps == 3 and rows[1].steps is None
    assert rows[0].source == str(tmp_path / "a.obj")
    rows = read_pairs('{"source": "a.obj", "target": "b.obj", "seed": 4}\n\n', "p.jsonl", tmp_path)
    assert rows[0].seed == 4
    rows = read_pairs("source,target\nparts/a.stl.gz,thing.zip\n", "p.csv", tmp_path)
    assert rows[0].name == "a__thing"  # named without the archive extensions


def test_a_tilde_in_a_table_is_the_home_folder(tmp_path, monkeypatch):
    # "~/models/a.stl" in a hand-written table was read as a folder named "~" beside the table
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    rows = read_pairs("source,target\n~/a.obj,~no_such_user_here/b.obj\n", "p.csv", tmp_path / "t")
    assert rows[0].source == str(tmp_path / "home" / "a.obj")
    assert rows[0].target == str(tmp_path / "t" / "~no_such_user_here" / "b.obj")  # not a user: a name


def test_long_file_names_make_row_folders_the_file_system_takes(meshes):
    # two 150-character names joined went past the 255 bytes a name may have: the row failed
    # with an internal error, and an explicit name as long still fails, but in one line
    d, a, b = meshes
    long_a, long_b = d / ("a" * 150 + ".obj"), d / ("Stühle und Bänke " + "b" * 140 + ".obj")
    long_a.write_bytes(a.read_bytes())
    long_b.write_bytes(b.read_bytes())
    table = d / "pairs.csv"
    table.write_text(f"source,target,name\n{long_a},{long_b},\n{long_b},{long_a},\n{a},{b},{'n' * 300}\n",
                     encoding="utf-8")
    out = d / "out"
    r = runner.invoke(app, ["batch", str(table), "--out", str(out), "-j", "1", *FAST])
    report = json.loads((out / "batch.json").read_text())["rows"]
    assert [row["status"] for row in report] == ["ok", "ok", "failed"], report
    names = [row["name"] for row in report[:2]]
    assert names[0] != names[1] and all(len(n.encode()) <= MAX_NAME_BYTES for n in names)
    assert names[1].startswith("Stühle und Bänke") and (out / names[1] / "frame_02.stl").is_file()
    assert report[2]["error"].endswith(": File name too long") and "internal error" not in report[2]["error"]
    assert r.exit_code == 1
    assert pair_name("a", "b") == "a__b"


def test_tables_as_spreadsheets_save_them(tmp_path):
    # Excel's "CSV" where the comma is the decimal separator uses semicolons, its "Unicode text"
    # is UTF-16 with tabs, its "CSV UTF-8" has a byte-order mark, plain "CSV" is Windows-1252:
    # each was refused ("expected a CSV header") or lost its umlauts
    table = "Source;Target\r\nStühle.obj;b.obj\r\n"
    for data in (("\ufeff" + table).encode("utf-8"), table.encode("cp1252"),
                 table.replace(";", "\t").encode("utf-16")):
        rows = read_pairs(decode_table(data), "p.csv", tmp_path)
        assert [(Path(r.source).name, Path(r.target).name, r.name) for r in rows] == [
            ("Stühle.obj", "b.obj", "Stühle__b")]
    rows = read_pairs('source,target\n"a;1.obj",b.obj\n', "p.csv", tmp_path)  # commas win
    assert Path(rows[0].source).name == "a;1.obj"


@pytest.mark.parametrize("text,msg", [
    ("source,target\na.obj,\n", "missing 'target'"),
    ("source,target,steps\na.obj,b.obj,many\n", "steps='many'"),
    ("just some words\n", "CSV header"),
    ('{"source": "a.obj"\n', "not a JSON object"),
    ("source,target\na.obj,b.obj\na.obj,b.obj\n", "duplicate output names"),
    ("source,target\n", "no pairs"),
])
def test_read_pairs_errors_name_the_row(tmp_path, text, msg):
    with pytest.raises(InputError, match=msg):
        read_pairs(text, "pairs.csv", tmp_path)


def test_batch_failing_row_does_not_stop_others_and_resume_skips(meshes):
    d, a, b = meshes
    table = d / "pairs.csv"
    table.write_text(f"source,target,name\n{a},{b},good\n{a},{d / 'missing.obj'},bad\n")
    out = d / "out"
    r = runner.invoke(app, ["batch", str(table), "--out", str(out), "-j", "1", *FAST])
    assert r.exit_code == 1
    report = json.loads((out / "batch.json").read_text())
    status = {row["name"]: row["status"] for row in report["rows"]}
    assert status == {"good": "ok", "bad": "failed"}
    assert "missing.obj: no such file" in report["rows"][1]["error"]
    assert (out / "good" / "frame_02.stl").exists()
    before = (out / "good" / "frame_01.stl").stat().st_mtime_ns
    r2 = runner.invoke(app, ["batch", str(table), "--out", str(out), "--resume", "-j", "1", *FAST])
    assert r2.exit_code == 1
    report = json.loads((out / "batch.json").read_text())
    assert report["rows"][0]["status"] == "skipped"
    assert (out / "good" / "frame_01.stl").stat().st_mtime_ns == before
    assert str(out / "good" / "frame_01.stl") in r2.stdout


def test_batch_from_stdin_jsonl(meshes):
    d, a, b = meshes
    lines = json.dumps({"source": str(a), "target": str(b), "name": "s2b", "steps": 3}) + "\n"
    r = runner.invoke(app, ["batch", "-", "--out", str(d / "o"), "-j", "1", "--json", *FAST], input=lines)
    assert r.exit_code == 0, r.output
    report = json.loads(r.stdout)
    assert report["counts"]["ok"] == 1
    assert len(report["rows"][0]["files"]) == 3  # the row's own steps win


def test_batch_tries_fits_each_row_several_times(meshes):
    d, a, b = meshes
    lines = json.dumps({"source": str(a), "target": str(b), "name": "s2b", "seed": 4}) + "\n"
    r = runner.invoke(app, ["batch", "-", "--out", str(d / "o"), "-j", "1", "--tries", "2", "--far-refit", "2",
                            *FAST], input=lines)
    assert r.exit_code == 0, r.output
    written = json.loads((d / "o" / "s2b" / "blend.json").read_text())
    fit = written["fit"]
    assert [t["seed"] for t in fit["tries"]] == [4, 5]  # from the row's own seed
    best = min(fit["tries"], key=lambda t: t["chamfer"])
    assert fit["seed"] == best["seed"]
    # the closest try, if over 0.01, is fitted once more with --far-refit 2 = 40 iterations
    assert written["config"]["far_refit"] == 2
    if fit["far_refit"]:
        assert fit["far_refit"]["chamfer_quick"] == best["chamfer"] > 0.01
        assert fit["far_refit"]["chamfer"] > 0.01 and fit["far_refit"]["iterations"] == 40
    else:  # within 0.01 on the quick estimate, or on the report's measure of the same frame
        assert best["chamfer"] <= 0.01 or written["metrics"]["learned"]["final_chamfer"]["chamfer"] <= 0.01


def test_default_threads_follow_omp_num_threads(monkeypatch):
    from sculpt_cli.pipeline.device import default_threads, usable_cores

    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    assert default_threads() == 1  # whatever the cores: the same files on every machine
    monkeypatch.setenv("OMP_NUM_THREADS", "2")  # asked for
    assert default_threads() == min(2, usable_cores())
    monkeypatch.setenv("OMP_NUM_THREADS", "64")  # never more than the cores
    assert default_threads() == usable_cores()
    monkeypatch.setenv("OMP_NUM_THREADS", "lots")  # unreadable: as if unset
    assert default_threads() == 1


def test_all_pairs_names_are_unique_when_two_files_share_a_stem(tmp_path, sphere, box_obj):
    # cube.stl beside cube.obj (a model kept in two formats) both named cube__ball: one row's
    # folder would have held the other's frames
    import gzip

    from sculpt_cli.pipeline.batch import all_pairs

    folder = tmp_path / "meshes"
    folder.mkdir()
    sphere.export(folder / "ball.stl")
    (folder / "cube.obj").write_bytes(box_obj.read_bytes())
    (folder / "cube.stl.gz").write_bytes(gzip.compress(sphere.export(file_type="stl")))
    (folder / "notes.txt").write_text("not a mesh")
    names = sorted(r.name for r in all_pairs(folder))
    assert len(names) == 6 == len(set(names))
    assert "ball__cube.obj" in names and "cube.stl.gz__ball" in names


def test_batch_all_pairs_in_two_processes(tmp_path, sphere, box_obj):
    folder = tmp_path / "meshes"
    folder.mkdir()
    sphere.export(folder / "ball.stl")
    (folder / "box.obj").write_bytes(box_obj.read_bytes())
    r = runner.invoke(app, ["batch", str(folder), "--all-pairs", "--out", str(tmp_path / "o"), "-j", "2", *FAST])
    assert r.exit_code == 0, r.output
    report = json.loads((tmp_path / "o" / "batch.json").read_text())
    assert sorted(row["name"] for row in report["rows"]) == ["ball__box", "box__ball"]
    assert all(row["status"] == "ok" for row in report["rows"])
    # the cores are shared out: two workers never run more torch threads than there are cores
    from sculpt_cli.pipeline.device import usable_cores

    threads = [json.loads(Path(row["report"]).read_text())["fit"]["threads"] for row in report["rows"]]
    assert all(t == 1 <= usable_cores() for t in threads)


def test_sigterm_stops_a_batch_and_its_workers(meshes):
    # rows already handed to a worker are not begun, running ones unwind and remove their
    # temporary files, and the batch exits 130 within seconds (it used to wait for them)
    import signal
    import subprocess
    import sys
    import time

    d, a, b = meshes
    table = d / "pairs.csv"
    table.write_text("source,target,name\n" + "".join(f"{a},{b},row{i}\n" for i in range(4)))
    out = d / "out"
    proc = subprocess.Popen([sys.executable, "-m", "sculpt_cli", "batch", str(table), "--out", str(out),
                             "-j", "2", "--iterations", "5000", "--steps", "2"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None and \
            sum((out / f"row{i}").exists() for i in range(4)) < 2:
        time.sleep(0.1)
    time.sleep(1.0)
    sent = time.time()
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert time.time() - sent < 20
    left = [p.name for p in out.rglob("*")] if out.exists() else []
    assert not [n for n in left if n.endswith(".part")] and not [n for n in left if n.startswith("frame_")], left


def test_batch_on_a_dask_local_cluster(meshes):
    distributed = pytest.importorskip("distributed")
    d, a, b = meshes
    rows = read_pairs(f"source,target\n{a},{b}\n{b},{a}\n", "p.csv", d)
    cfg = BlendConfig(fit=FitConfig(steps=2, iterations=20), baseline=False)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        report = run_batch(rows, d / "dask", cfg, dask_address=cluster.scheduler_address)
    assert report["counts"] == {"ok": 2, "failed": 0, "skipped": 0, "pending": 0}
    assert (d / "dask" / "box__sphere" / "frame_02.stl").exists()


def test_batch_bad_table_is_exit_3(tmp_path):
    r = runner.invoke(app, ["batch", str(tmp_path / "nope.csv"), "--out", str(tmp_path / "o")])
    assert r.exit_code == 3 and "nope.csv" in r.output


def test_a_table_written_for_the_working_directory_is_refused_before_any_blend(tmp_path, sphere_obj,
                                                                                 monkeypatch):
    # meshes/ball.obj exists from the shell's folder, the table lies in tables/: every row would
    # fail with "no such file" after the batch started, so the table is refused at once
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "ball.obj").write_bytes(Path(sphere_obj).read_bytes())
    (tmp_path / "tables").mkdir()
    table = tmp_path / "tables" / "pairs.csv"
    table.write_text("source,target\nmeshes/ball.obj,meshes/ball.obj\n")
    monkeypatch.chdir(tmp_path)
    r = runner.invoke(app, ["batch", str(table), "--out", str(tmp_path / "o"), *FAST])
    assert r.exit_code == 3
    assert "pairs.csv:2: meshes/ball.obj" in r.output and "relative to the table's folder" in r.output
    assert not (tmp_path / "o").exists()
    # written relative to the table, the same row is read as before
    table.write_text("source,target\n../meshes/ball.obj,../meshes/ball.obj\n")
    rows = read_pairs(table.read_text(), str(table), table.parent)
    assert Path(rows[0].source).resolve() == (tmp_path / "meshes" / "ball.obj").resolve()
