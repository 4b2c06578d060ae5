"""Fuzzing: mutated mesh files give a SculptError or a result, never another exception."""

import gzip
import io
import zipfile

import numpy as np
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sculpt_cli.errors import SculptError
from sculpt_cli.geometry import load_mesh
from sculpt_cli.pipeline.solidify import repair_file


def _seeds() -> dict[str, bytes]:
    s = trimesh.creation.icosphere(subdivisions=1)
    out = {}
    for ext in ("obj", "stl", "ply", "off"):
        data = s.export(file_type=ext)
        out[ext] = data if isinstance(data, bytes) else data.encode()
    out["stl_ascii"] = trimesh.exchange.stl.export_stl_ascii(s).encode()
    out["glb"] = s.export(file_type="glb")
    out["3mf"] = s.export(file_type="3mf")
    archive = io.BytesIO()
    with zipfile.ZipFile(archive, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("part.stl", out["stl"])
    out["zip"] = archive.getvalue()
    out["stl.gz"] = gzip.compress(out["stl"])
    return out


SEEDS = _seeds()


@st.composite
def mutated_file(draw):
    kind = draw(st.sampled_from(sorted(SEEDS)))
    data = bytearray(SEEDS[kind])
    for _ in range(draw(st.integers(1, 6))):
        op = draw(st.sampled_from(["flip", "truncate", "insert", "delete", "dup_line", "nan"]))
        if not data:
            break
        pos = draw(st.integers(0, len(data) - 1))
        if op == "flip":
            data[pos] = draw(st.integers(0, 255))
        elif op == "truncate":
            del data[pos:]
        elif op == "insert":
            data[pos:pos] = draw(st.binary(min_size=1, max_size=40))
        elif op == "delete":
            del data[pos:pos + draw(st.integers(1, 200))]
        elif op == "dup_line":
            end = data.find(b"\n", pos)
            if end > pos:
                data[end:end] = data[pos:end]
        elif op == "nan":
            data[pos:pos] = b" nan inf -1e308 "
    ext = "stl" if kind == "stl_ascii" else kind
    return ext, bytes(data)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(mutated_file())
def test_loader_never_raises_anything_but_sculpt_error(tmp_path, case):
    ext, data = case
    p = tmp_path / f"fuzz.{ext}"
    p.write_bytes(data)
    try:
        m = load_mesh(p)
    except SculptError as e:
        assert str(p) in str(e)
        return
    assert np.isfinite(m.mesh.vertices).all() and len(m.mesh.faces) > 0


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(mutated_file())
def test_repair_pipeline_never_raises_anything_but_sculpt_error(tmp_path, case):
    ext, data = case
    p = tmp_path / f"fuzz.{ext}"
    p.write_bytes(data)
    out = tmp_path / "out.stl"
    try:
        repair_file(p, out, faces=2000, size_mm=20.0, force=True)
    except SculptError:
        return
    assert out.exists()
