"""Bad input gets one clear error naming the file; nothing half-written is left."""

import io
import os
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from sculpt_cli.errors import InputError, OutputError
from sculpt_cli.geometry import load_mesh, write_atomic
from sculpt_cli.geometry.io import check_writable_dir

from .conftest import write_obj


def _expect(path, pattern, **kw):
    with pytest.raises(InputError, match=pattern) as info:
        load_mesh(path, **kw)
    assert str(path) in str(info.value)
    assert "\n" not in str(info.value)


def test_missing_file(tmp_path):
    _expect(tmp_path / "nope.obj", "no such file")


def test_folder(tmp_path):
    d = tmp_path / "dir.obj"
    d.mkdir()
    _expect(d, "is a folder")


def test_empty_file(tmp_path):
    p = tmp_path / "empty.stl"
    p.write_bytes(b"")
    _expect(p, "empty file")


@pytest.mark.parametrize("name", ["noise.obj", "noise.stl", "noise.ply", "noise.off"])
def test_random_bytes(tmp_path, name):
    p = tmp_path / name
    p.write_bytes(np.random.default_rng(0).integers(0, 256, 3000, dtype=np.uint8).tobytes())
    with pytest.raises(InputError) as info:
        load_mesh(p)
    assert str(p) in str(info.value)


def test_text_that_is_not_a_mesh(tmp_path):
    p = tmp_path / "notes.obj"
    p.write_text("shopping list\neggs\nmilk\n")
    _expect(p, "no faces")


def test_html_saved_as_obj(tmp_path):
    p = tmp_path / "page.obj"
    p.write_text("<!DOCTYPE html><html><head><title>404</title></head><body>Not found</body></html>")
    _expect(p, "HTML")


def test_truncated_binary_stl(tmp_path, sphere):
    p = tmp_path / "cut.stl"
    sphere.export(p)
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError) as info:
        load_mesh(p)
    assert str(p) in str(info.value)


def test_nan_coordinates(tmp_path, sphere):
    v = sphere.vertices.copy()
    v[3] = np.nan
    _expect(write_obj(tmp_path / "nan.obj", v, sphere.faces), "NaN or infinite")


def test_face_index_out_of_range(tmp_path):
    p = tmp_path / "bad.off"
    p.write_text("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n")
    with pytest.raises(InputError) as info:
        load_mesh(p)
    assert str(p) in str(info.value)
    obj = tmp_path / "bad.obj"
    obj.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 7\n")
    # numpy's "index 6 is out of bounds for axis 0 with size 3" told a user nothing: in the file's numbering
    with pytest.raises(InputError, match=r"a face refers to vertex 7, but the file's vertices are 1\.\.3\)") as info:
        load_mesh(obj)
    assert str(obj) in str(info.value)


def test_vertices_without_faces(tmp_path):
    p = tmp_path / "cloud.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    _expect(p, "no faces")


_PLY_HEAD = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"


@pytest.mark.parametrize("name,text", [
    ("curves.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\ncstype bspline\ndeg 2\ncurv 0 1 1 2 3\nend\n"),
    ("polyline.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nl 1 2 3\n"),
    ("edges.ply", _PLY_HEAD + "element edge 2\nproperty int vertex1\nproperty int vertex2\nend_header\n"
                  "0 0 0\n1 0 0\n0 1 0\n0 1\n1 2\n"),
])
def test_lines_without_faces_are_named_as_lines(tmp_path, name, text):
    # COMPAS's curve-network OBJ samples were "no faces (a point cloud?)"
    p = tmp_path / name
    p.write_text(text)
    _expect(p, r"no faces \(only lines or curves")


def test_points_without_faces_stay_a_point_cloud(tmp_path):
    p = tmp_path / "points.ply"
    p.write_text(_PLY_HEAD + "end_header\n0 0 0\n1 0 0\n0 1 0\n")
    _expect(p, r"no faces \(a point cloud\?\)")


def test_all_vertices_at_one_point(tmp_path):
    p = write_obj(tmp_path / "dot.obj", np.zeros((3, 3)), [[0, 1, 2]])
    _expect(p, "one point")


def test_unknown_extension(tmp_path):
    p = tmp_path / "model.xyz"
    p.write_text("1 2 3\n")
    _expect(p, "unknown mesh extension '.xyz', and its bytes are no mesh format sculpt knows")


@pytest.mark.parametrize("fmt", ["stl", "obj", "ply", "off", "glb", "3mf", "stl.gz"])
def test_a_file_named_without_its_extension_reads_by_its_bytes(tmp_path, sphere, fmt):
    # a browser's or wget's second copy (part.stl.1), a download saved without its extension
    import gzip

    data = sphere.export(file_type=fmt.removesuffix(".gz"))
    data = data.encode() if isinstance(data, str) else data
    p = tmp_path / "download.1"
    p.write_bytes(gzip.compress(data) if fmt.endswith(".gz") else data)
    loaded = load_mesh(p)
    assert len(loaded.mesh.faces) == len(sphere.faces) and loaded.mesh.is_watertight


@pytest.mark.parametrize("fmt", ["obj", "off", "ply", "stl"])
def test_classic_mac_line_ends_read_as_lines(tmp_path, sphere, fmt):
    # CR alone ended the lines of old Mac OS exports: the whole file read as one line, "no faces"
    import trimesh

    data = trimesh.exchange.stl.export_stl_ascii(sphere) if fmt == "stl" else \
        sphere.export(file_type=fmt, **({"encoding": "ascii"} if fmt == "ply" else {}))
    data = data.encode() if isinstance(data, str) else data
    p = tmp_path / f"old_mac.{fmt}"
    p.write_bytes(data.replace(b"\n", b"\r"))
    loaded = load_mesh(p)
    assert len(loaded.mesh.faces) == len(sphere.faces) and loaded.mesh.is_watertight


class _Stdin:
    def __init__(self, data: bytes):
        self.buffer = io.BytesIO(data)


def test_standard_input_reads_by_its_bytes_and_is_named_stdin(monkeypatch, sphere):
    monkeypatch.setattr(sys, "stdin", _Stdin(sphere.export(file_type="stl")))
    loaded = load_mesh("-")
    assert len(loaded.mesh.faces) == len(sphere.faces) and loaded.label == "<stdin>"
    for data, pattern in [(b"", "<stdin>: empty file"), (b"hello\n", "<stdin>: cannot tell its mesh format"),
                          (b"solid x\n  facet normal 0 0 1\n", "<stdin>: ")]:
        monkeypatch.setattr(sys, "stdin", _Stdin(data))
        with pytest.raises(InputError, match=pattern) as info:
            load_mesh("-")
        assert "\n" not in str(info.value)
    class _Terminal(io.BytesIO):
        def isatty(self):
            return True

    terminal = _Stdin(b"")
    terminal.buffer = _Terminal(b"")
    monkeypatch.setattr(sys, "stdin", terminal)  # nothing piped in: refused, not waited on
    with pytest.raises(InputError, match="<stdin>: is a terminal, not a mesh; pipe one in"):
        load_mesh("-")
    monkeypatch.setattr(sys, "stdin", _Stdin(b"v 0 0 0\n" * 200_000))
    with pytest.raises(InputError, match="<stdin>: over 1 MB, too large"):
        load_mesh("-", max_faces=1000)


def test_a_pipe_is_read_once(tmp_path, sphere):
    # process substitution, <(gunzip -c part.stl.gz): a pipe gives its bytes only once
    import threading

    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    data = sphere.export(file_type="stl")
    writer = threading.Thread(target=fifo.write_bytes, args=(data,), daemon=True)
    writer.start()
    try:
        assert len(load_mesh(fifo).mesh.faces) == len(sphere.faces)
    finally:
        if writer.is_alive():  # the load refused the pipe unread: drain it, so the writer ends
            fifo.read_bytes()
        writer.join(timeout=10)


@pytest.mark.parametrize("name, data, pattern", [
    ("bracket.step", b"ISO-10303-21;\nHEADER;\n", "a STEP CAD model, not a mesh sculpt reads; export it"),
    ("bracket.download", b"ISO-10303-21;\nHEADER;\n", "a STEP CAD model"),  # told by its bytes
    ("figure.blend", b"BLENDER-v300", "a Blender file"),
    ("part.gcode", b"G28\nG1 X10\n", "sliced G-code, .*use the STL or 3MF it was sliced from"),
    ("ring.3dm", b"3D Geometry File Format       2", "a Rhino model, .*export it"),
    ("vase.wrl", b"#VRML V2.0 utf8\nShape {}", "a VRML scene, .*export it as GLB"),
    ("vase.x3d", b'<?xml version="1.0"?>\n<X3D></X3D>', "an X3D scene"),
    ("head.ztl", b"\x00\x01ZBrush", "a 3D program's own file"),
])
def test_files_makers_have_that_are_not_meshes_say_what_to_export(tmp_path, name, data, pattern):
    p = tmp_path / name
    p.write_bytes(data)
    _expect(p, pattern)
    _zip(tmp_path / "download.zip", {"README.txt": "x", f"files/{name}": data})  # such a download, zipped
    if Path(name).suffix != ".download":
        _expect(tmp_path / "download.zip", rf"download.zip \(files/{name}\): {pattern}")


def _amf(objects, unit: str | None = "inch", instances=()) -> bytes:
    """An AMF document of ``objects`` (id -> trimesh), placed by ``instances`` ((objectid,
    (dx, dy, dz), (rx, ry, rz) degrees), ...) in a constellation where given."""
    out = ['<?xml version="1.0" encoding="UTF-8"?>', f'<amf{f" unit={chr(34)}{unit}{chr(34)}" if unit else ""}>',
           "<!-- written by a test -->"]
    for oid, m in objects.items():
        out.append(f'<object id="{oid}"><mesh><vertices>')
        out += [f"<vertex><coordinates><x>{x}</x><y>{y}</y><z>{z}</z></coordinates></vertex>" for x, y, z in m.vertices]
        out.append("</vertices><volume>")
        out += [f"<triangle><v1>{a}</v1><v2>{b}</v2><v3>{c}</v3></triangle>" for a, b, c in m.faces]
        out.append("</volume></mesh></object>")
    if instances:
        out.append('<constellation id="9">')
        for oid, (dx, dy, dz), (rx, ry, rz) in instances:
            out.append(f'<instance objectid="{oid}"><deltax>{dx}</deltax><deltay>{dy}</deltay><deltaz>{dz}</deltaz>'
                       f"<rx>{rx}</rx><ry>{ry}</ry><rz>{rz}</rz></instance>")
        out.append("</constellation>")
    out.append("</amf>")
    return "\n".join(out).encode()


def test_an_amf_file_is_read_in_its_unit_with_its_instances(tmp_path):
    """AMF, the XML print format PrusaSlicer and Slic3r wrote before 3MF: objects of vertices
    and triangles, a unit, and a constellation placing each object's instances."""
    import trimesh

    bar = trimesh.creation.box([2.0, 1.0, 1.0])  # inches
    path = tmp_path / "bracket.amf"
    path.write_bytes(_amf({"0": bar}))
    m = load_mesh(path)
    assert m.units == "inches" and abs(m.mesh.volume - 2.0 * 25.4 ** 3) < 1e-6 * 25.4 ** 3
    assert np.allclose(m.mesh.extents, [50.8, 25.4, 25.4])
    # two instances of the bar, the second turned a quarter about z and moved 10 in along x
    path.write_bytes(_amf({"0": bar}, unit="millimeter", instances=[("0", (0, 0, 0), (0, 0, 0)),
                                                                    ("0", (10, 0, 0), (0, 0, 90))]))
    m = load_mesh(path)
    assert m.units is None and m.report.bodies == 2
    assert np.allclose(m.mesh.bounds, [[-1, -1, -0.5], [10.5, 1, 0.5]], atol=1e-9)
    # zipped, as the AMF specification allows (the same file, compressed)
    _zip(tmp_path / "zipped.amf", {"bracket.amf": _amf({"0": bar})})
    assert np.allclose(load_mesh(tmp_path / "zipped.amf").mesh.extents, [50.8, 25.4, 25.4])
    # a PrusaSlicer project's modifier volume (a region given other settings) is not the part
    box = trimesh.creation.box([50.0, 50.0, 50.0])
    doc = _amf({"0": bar}, unit="millimeter").decode()
    extra = "".join(f"<vertex><coordinates><x>{x}</x><y>{y}</y><z>{z}</z></coordinates></vertex>" for x, y, z in box.vertices)
    tris = "".join(f"<triangle><v1>{a + 8}</v1><v2>{b + 8}</v2><v3>{c + 8}</v3></triangle>" for a, b, c in box.faces)
    doc = doc.replace("</vertices>", extra + "</vertices>").replace(
        "</volume>", '</volume><volume><metadata type="slic3r.volume_type">ParameterModifier</metadata>' + tris + "</volume>")
    path.write_bytes(doc.encode())
    assert np.allclose(load_mesh(path).mesh.extents, [2, 1, 1])
    # told by its bytes where its name does not say
    (tmp_path / "bracket.download").write_bytes(_amf({"0": bar}))
    assert abs(load_mesh(tmp_path / "bracket.download").mesh.volume - 2.0 * 25.4 ** 3) < 1e-3


def test_a_broken_amf_gets_one_line(tmp_path):
    import trimesh

    bar = trimesh.creation.box([2.0, 1.0, 1.0])
    data = _amf({"0": bar})
    (tmp_path / "cut.amf").write_bytes(data[: len(data) // 2])
    _expect(tmp_path / "cut.amf", r"ends inside its XML \(a truncated file\?\)")
    (tmp_path / "bad.amf").write_bytes(data.replace(b"<v1>0</v1>", b"<v1>99</v1>", 1))
    _expect(tmp_path / "bad.amf", r"a triangle of object 0 refers to vertex 99, but the object's vertices are 0\.\.7")
    (tmp_path / "nan.amf").write_bytes(data.replace(b"<v1>0</v1>", b"<v1>zero</v1>", 1))
    _expect(tmp_path / "nan.amf", r"not a readable AMF file")
    (tmp_path / "empty.amf").write_bytes(b'<?xml version="1.0"?><amf unit="millimeter"></amf>')
    _expect(tmp_path / "empty.amf", r"no faces")
    (tmp_path / "many.amf").write_bytes(data)
    _expect(tmp_path / "many.amf", r"over 10 faces, the limit", max_faces=10)
    bomb = (b'<?xml version="1.0"?><!DOCTYPE amf [<!ENTITY a "aaaaaaaaaa"><!ENTITY b "&a;&a;&a;&a;&a;&a;">]>'
            b"<amf><object id='0'><mesh><vertices><vertex><coordinates><x>&b;</x></coordinates></vertex>"
            b"</vertices></mesh></object></amf>")
    (tmp_path / "bomb.amf").write_bytes(bomb)  # entities are not expanded
    _expect(tmp_path / "bomb.amf", r"bomb\.amf: ")


def _usd_cube(folder, name: str = "scan") -> Path:
    """A USD text scene of a 2-unit cube of quads, centimetres per unit (USD's default unit),
    moved 10 units along x by its parent, beside an invisible 50-unit box and a guide box
    (neither is part of what a viewer shows); packed into ``name.usdz`` as a scanner writes it."""
    import trimesh
    from pxr import Gf, Usd, UsdGeom, UsdUtils, Vt

    stage = Usd.Stage.CreateNew(str(folder / f"{name}.usda"))
    UsdGeom.SetStageMetersPerUnit(stage, 0.01)
    UsdGeom.Xform.Define(stage, "/root").AddTranslateOp().Set(Gf.Vec3d(10, 0, 0))
    quads = np.array([[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]])
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype="f4")
    for path, scale, hidden, guide in (("/root/cube", 1, False, False), ("/root/hidden", 25, True, False),
                                       ("/root/guide", 25, False, True)):
        mesh = UsdGeom.Mesh.Define(stage, path)
        mesh.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(corners * scale))
        mesh.GetFaceVertexCountsAttr().Set([4] * 6)
        mesh.GetFaceVertexIndicesAttr().Set(quads.ravel().tolist())
        if hidden:
            mesh.MakeInvisible()
        if guide:
            mesh.GetPurposeAttr().Set(UsdGeom.Tokens.guide)
    stage.GetRootLayer().Save()
    assert trimesh.Trimesh(corners, np.vstack([quads[:, :3], quads[:, [0, 2, 3]]])).is_winding_consistent
    UsdUtils.CreateNewUsdzPackage(str(folder / f"{name}.usda"), str(folder / f"{name}.usdz"))
    return folder / f"{name}.usdz"


def test_a_usdz_scan_is_read_in_its_units(tmp_path):
    """Apple's Object Capture and scanning apps write USDZ (a zip holding a USD scene). Its
    visible meshes are read, placed by their transforms, polygons cut into triangles, in the
    stage's unit (centimetres here: 2 units = 20 mm)."""
    pytest.importorskip("pxr")
    usdz = _usd_cube(tmp_path)
    for path in (usdz, tmp_path / "scan.usda"):
        m = load_mesh(path)
        assert m.units == "centimeters" and len(m.mesh.faces) == 12, path
        assert np.allclose(m.mesh.bounds, [[90, -10, -10], [110, 10, 10]]) and abs(m.mesh.volume - 8000) < 1e-6
    (tmp_path / "scan.download").write_bytes(usdz.read_bytes())  # told by its bytes
    assert len(load_mesh(tmp_path / "scan.download").mesh.faces) == 12
    (tmp_path / "cut.usdz").write_bytes(usdz.read_bytes()[:300])
    _expect(tmp_path / "cut.usdz", r"USDZ \(a zip archive\) without the directory that ends it")
    (tmp_path / "bad.usdc").write_bytes(b"PXR-USDC garbage")
    _expect(tmp_path / "bad.usdc", r"not a readable USD scene \(File too small")


def test_a_zip_download_under_another_name_is_still_read_as_one(tmp_path, sphere):
    """A browser saves a zip as ``part.zip.download`` or ``part (1)``: read as what its bytes are,
    a download archive, like any zip (a zip is refused by name only where its extension says
    what it is: a Fusion archive, a USDZ without usd-core)."""
    buf = io.BytesIO()
    sphere.export(buf, file_type="stl")
    _zip(tmp_path / "part.zip.download", {"part.stl": buf.getvalue()})
    assert len(load_mesh(tmp_path / "part.zip.download").mesh.faces) == len(sphere.faces)
    _zip(tmp_path / "bracket.f3z", {"bracket.f3d": b"fusion"})
    _expect(tmp_path / "bracket.f3z", r"a CAD file, .*export it")


def test_a_skinned_usd_mesh_is_read_in_the_pose_its_skeleton_gives_it(tmp_path):
    """An animated USDZ (Apple's AR gallery, a rigged character) stores its meshes in their bind
    pose and poses them with a skeleton (UsdSkel). The same arm as the glTF test: two bars bound
    straight, the skeleton's rest pose bending the elbow a quarter turn about z."""
    pytest.importorskip("pxr")
    import trimesh
    from pxr import Gf, Usd, UsdGeom, UsdSkel, Vt

    stage = Usd.Stage.CreateNew(str(tmp_path / "arm.usda"))
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    root = UsdSkel.Root.Define(stage, "/arm")
    skel = UsdSkel.Skeleton.Define(stage, "/arm/skel")
    skel.GetJointsAttr().Set(["shoulder", "shoulder/elbow"])
    elbow = Gf.Matrix4d().SetTranslate(Gf.Vec3d(1, 0, 0))
    skel.GetBindTransformsAttr().Set(Vt.Matrix4dArray([Gf.Matrix4d(1), elbow]))
    bent = Gf.Matrix4d().SetRotate(Gf.Rotation(Gf.Vec3d(0, 0, 1), 90)) * elbow  # row vectors: turn, then move
    skel.GetRestTransformsAttr().Set(Vt.Matrix4dArray([Gf.Matrix4d(1), bent]))
    bars = [trimesh.creation.box([1.0, 0.2, 0.2], trimesh.transformations.translation_matrix([x, 0, 0]))
            for x in (0.5, 1.5)]
    v, f = np.vstack([b.vertices for b in bars]), np.vstack([bars[0].faces, bars[1].faces + 8])
    mesh = UsdGeom.Mesh.Define(stage, "/arm/mesh")
    mesh.GetPointsAttr().Set(Vt.Vec3fArray.FromNumpy(v.astype("f4")))
    mesh.GetFaceVertexCountsAttr().Set([3] * len(f))
    mesh.GetFaceVertexIndicesAttr().Set(f.ravel().tolist())
    binding = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
    binding.CreateSkeletonRel().SetTargets([skel.GetPath()])
    binding.CreateJointIndicesPrimvar(False, 1).Set([0] * 8 + [1] * 8)
    binding.CreateJointWeightsPrimvar(False, 1).Set([1.0] * 16)
    binding.CreateGeomBindTransformAttr().Set(Gf.Matrix4d(1))
    UsdSkel.BindingAPI.Apply(root.GetPrim()).CreateSkeletonRel().SetTargets([skel.GetPath()])
    stage.GetRootLayer().Save()
    stored = (tmp_path / "arm.usda").read_bytes()
    m = load_mesh(tmp_path / "arm.usda").mesh  # metres: 1 unit = 1000 mm
    assert np.allclose(m.bounds / 1e3, [[0, -0.1, -0.1], [1.1, 1.0, 0.1]], atol=1e-5)
    assert abs(m.volume / 1e9 - 2 * 0.04) < 1e-4  # both bars, nothing stretched
    assert (tmp_path / "arm.usda").read_bytes() == stored  # posed in memory, the file untouched


def test_a_usd_scene_without_usd_core_names_the_package(tmp_path, monkeypatch):
    _zip(tmp_path / "scan.usdz", {"scan.usdc": b"PXR-USDC\x00\x00", "0/texture.png": b"\x89PNG"})
    monkeypatch.setitem(sys.modules, "pxr", None)  # as if usd-core were not installed
    _expect(tmp_path / "scan.usdz", r"scan\.usdz: a USD scene .* needs the usd-core package \(pip install usd-core\)")


def test_too_many_faces(tmp_path, sphere_obj):
    _expect(sphere_obj, "over the limit", max_faces=100)


@pytest.mark.parametrize("ext", ["stl", "ply", "off"])
def test_header_face_count_over_the_limit_is_refused_before_reading(tmp_path, sphere, ext, monkeypatch):
    path = tmp_path / f"ball.{ext}"
    sphere.export(path)
    monkeypatch.setattr("pathlib.Path.read_bytes", lambda self: pytest.fail("read the whole file"))
    _expect(path, f"{len(sphere.faces):,} faces is over the limit of 100", max_faces=100)


def test_huge_binary_stl_is_refused_at_once(tmp_path):
    path = tmp_path / "scan.stl"  # a sparse 500 MB file: 10M triangles declared
    with open(path, "wb") as fh:
        fh.write(b"solid exported".ljust(80) + (10_000_000).to_bytes(4, "little"))
        fh.truncate(84 + 50 * 10_000_000)
    _expect(path, "10,000,000 faces is over the limit of 2,000,000")


def test_file_far_too_large_for_the_limit_is_refused_by_size(tmp_path):
    path = tmp_path / "scan.obj"
    with open(path, "wb") as fh:
        fh.write(b"v 0 0 0\n")
        fh.truncate(2_000_000)  # 2 MB for at most 1,000 faces
    _expect(path, "2 MB is too large for the limit of 1,000 faces", max_faces=1000)


def test_textured_obj_with_seams_loads_as_one_closed_mesh(tmp_path, sphere):
    # every face gets its own UVs (worst-case seams) and a material library that is missing
    lines = ["mtllib missing.mtl", "usemtl skin"]
    lines += [f"v {x} {y} {z}" for x, y, z in sphere.vertices]
    lines += [f"vt {i / 3000:.5f} 0.5" for i in range(len(sphere.faces) * 3)]
    for k, (a, b, c) in enumerate(sphere.faces):
        lines.append(f"f {a + 1}/{3 * k + 1} {b + 1}/{3 * k + 2} {c + 1}/{3 * k + 3}")
    p = tmp_path / "textured.obj"
    p.write_text("\n".join(lines) + "\n")
    m = load_mesh(p)
    assert len(m.mesh.vertices) == len(sphere.vertices)
    assert m.report.watertight


def test_write_atomic_leaves_nothing_on_failure(tmp_path):
    target = tmp_path / "out.stl"
    target.write_bytes(b"good")
    with pytest.raises(RuntimeError):
        with write_atomic(target) as tmp:
            tmp.write_bytes(b"half")
            raise RuntimeError("boom")
    assert target.read_bytes() == b"good"
    assert os.listdir(tmp_path) == ["out.stl"]


def test_write_atomic_turns_a_full_disk_into_an_output_error(tmp_path):
    import errno

    target = tmp_path / "out.stl"
    target.write_bytes(b"good")
    with pytest.raises(OutputError, match=r"out.stl: could not be written \(No space left on device\)"):
        with write_atomic(target) as tmp:
            tmp.write_bytes(b"half")
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    assert target.read_bytes() == b"good"
    assert os.listdir(tmp_path) == ["out.stl"]


def test_write_atomic_refuses_existing_without_force(tmp_path):
    target = tmp_path / "out.stl"
    target.write_bytes(b"good")
    with pytest.raises(OutputError, match="--force"):
        with write_atomic(target, force=False):
            pass


@pytest.mark.skipif(os.geteuid() == 0, reason="root can write anywhere")
def test_unwritable_folder_non_root(tmp_path):
    d = tmp_path / "ro"
    d.mkdir()
    d.chmod(0o500)
    with pytest.raises(OutputError, match="cannot write"):
        check_writable_dir(d)


def test_output_folder_that_is_a_file(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(OutputError, match="not a folder"):
        check_writable_dir(f)
    with pytest.raises(OutputError, match="cannot write"):
        check_writable_dir(f / "sub")


def _ascii_ply(v, f, vertex_extra="", face_line=None, face_props="property list uchar int vertex_indices"):
    head = ["ply", "format ascii 1.0", "comment made by a test", f"element vertex {len(v)}",
            "property float x", "property float y", "property float z"]
    head += [f"property {t} {n}" for t, n in (x.split(":") for x in vertex_extra.split())]
    head += [f"element face {len(f)}", face_props, "end_header"]
    extra = len(vertex_extra.split())
    rows = [" ".join(f"{c:.6g}" for c in p) + " 1" * extra for p in v]
    rows += [face_line(x) if face_line else "3 " + " ".join(map(str, x)) for x in f]
    return ("\n".join(head + rows) + "\n").encode()


@pytest.mark.parametrize("case", ["plain", "normals and colours", "quads", "face colours"])
def test_ascii_ply_loads_as_trimesh_would(tmp_path, sphere, case):
    """ASCII PLY triangle files take a one-pass parser (scans are shared this way, and
    trimesh reads them line by line, 9x slower); every other layout falls back to trimesh.
    Both must give the same mesh."""
    import io

    import trimesh

    from sculpt_cli.geometry.io import _ascii_ply_triangles

    v, f = np.asarray(sphere.vertices), np.asarray(sphere.faces)
    kw = {}
    if case == "normals and colours":
        kw = {"vertex_extra": "float:nx float:ny float:nz uchar:red"}
    elif case == "quads":  # two triangles of each pair written as one quad: trimesh splits them
        f = f[: len(f) // 2 * 2]
        kw = {"face_line": lambda x: "4 " + " ".join(map(str, x)) + f" {x[0]}"}
    elif case == "face colours":
        kw = {"face_props": "property list uchar int vertex_indices\nproperty uchar red",
              "face_line": lambda x: "3 " + " ".join(map(str, x)) + " 200"}
    data = _ascii_ply(v, f, **kw)
    assert (_ascii_ply_triangles(data) is not None) == (case in ("plain", "normals and colours"))
    p = tmp_path / "scan.ply"
    p.write_bytes(data)
    got = load_mesh(p)
    ref = trimesh.load(io.BytesIO(data), file_type="ply", force="mesh", process=False)
    assert got.raw_faces == len(ref.faces) and got.raw_vertices == len(ref.vertices)
    if case != "quads":
        fast = _ascii_ply_triangles(data) or ref
        np.testing.assert_array_equal(np.asarray(fast.vertices), np.asarray(ref.vertices))
        np.testing.assert_array_equal(np.asarray(fast.faces), np.asarray(ref.faces))
        assert got.mesh.is_watertight and got.mesh.volume > 0


@pytest.mark.parametrize("fault, pattern", [
    ("index", "face indices out of range"),
    ("nan", "NaN or infinite coordinates"),
    ("truncated", r"PLY declaring [\d,]+ (vertices|faces) holds [\d,]+ \(a truncated file\?\)"),
])
def test_broken_ascii_ply_gets_a_one_line_error(tmp_path, sphere, fault, pattern):
    v, f = np.asarray(sphere.vertices, dtype=np.float64).copy(), np.asarray(sphere.faces).copy()
    if fault == "index":
        f[5, 1] = len(v) + 7
    if fault == "nan":
        v[3, 0] = np.nan
    data = _ascii_ply(v, f)
    if fault == "truncated":
        data = data[: len(data) // 2]
    p = tmp_path / "scan.ply"
    p.write_bytes(data)
    _expect(p, pattern)


def _binary_ply(vertices, polygons, *, faces_first=False, endian="<"):
    """A binary PLY of ``vertices`` (float32) and ``polygons`` (lists of any length), the
    face element first if ``faces_first`` (legal PLY: the order is the writer's choice)."""
    import struct

    kind = "little" if endian == "<" else "big"
    vert = (f"element vertex {len(vertices)}\nproperty float x\nproperty float y\nproperty float z\n",
            b"".join(struct.pack(f"{endian}3f", *p) for p in vertices))
    face = (f"element face {len(polygons)}\nproperty list uchar int vertex_indices\n",
            b"".join(struct.pack(f"{endian}B{len(q)}i", len(q), *q) for q in polygons))
    parts = [face, vert] if faces_first else [vert, face]
    header = f"ply\nformat binary_{kind}_endian 1.0\n" + "".join(h for h, _ in parts) + "end_header\n"
    return header.encode("ascii") + b"".join(body for _, body in parts)


def _off(vertices, faces) -> bytes:
    lines = [f"OFF\n{len(vertices)} {len(faces)} 0"] + [" ".join(f"{x:.6f}" for x in p) for p in vertices]
    return ("\n".join(lines + ["3 " + " ".join(map(str, q)) for q in faces]) + "\n").encode("ascii")


@pytest.mark.parametrize("kind, keep, pattern", [
    ("binary ply", ("faces", 100), "PLY declaring 1,280 faces holds 100 (a truncated file?)"),
    ("binary ply", ("vertices", 300), "PLY declaring 642 vertices holds 300 (a truncated file?)"),
    ("off", ("faces", 100), "OFF declaring 642 vertices and 1,280 faces ends inside its faces (a truncated file?)"),
    ("off", ("vertices", 300), "OFF declaring 642 vertices and 1,280 faces ends inside its vertices"),
    ("modelnet off", ("faces", 100), "OFF declaring 642 vertices and 1,280 faces ends inside its faces"),
    ("glb", None, r"GLB declaring [\d,]+ bytes holds [\d,]+ \(a truncated file\?\)"),
])
def test_a_file_cut_short_of_what_its_header_declares_says_so(tmp_path, sphere, kind, keep, pattern):
    """A download cut off: trimesh read the faces before the cut of an OFF file as if they were
    all (an "open sheet" of 100 faces), none of an ASCII PLY's ("a point cloud?"), and failed on
    a binary PLY or GLB with "PLY is unexpected length" or "chunk was not expected length". The
    whole file loads as it was; each cut file is refused, saying what its header declares."""
    v, f = np.asarray(sphere.vertices), np.asarray(sphere.faces)
    if kind == "binary ply":
        data = _binary_ply(v, f.tolist())
        start = data.index(b"end_header\n") + len(b"end_header\n")
        part, n = keep
        cut = start + (12 * n + 5 if part == "vertices" else 12 * len(v) + 13 * n + 6)
        ext = ".ply"
    elif kind.endswith("off"):
        data = _off(v, f) if kind == "off" else _off(v, f).replace(b"OFF\n", b"OFF", 1)  # "OFF642 1280 0"
        lines = data.split(b"\n")
        part, n = keep
        whole = 2 + n + (len(v) if part == "faces" else 0)
        cut = len(b"\n".join(lines[:whole])) + 4  # into the next line's first number
        ext = ".off"
    else:
        data = sphere.export(file_type="glb")
        cut = len(data) // 2
        ext = ".glb"
    whole_file = tmp_path / f"whole{ext}"
    whole_file.write_bytes(data)
    assert load_mesh(whole_file).raw_faces == len(f)
    p = tmp_path / f"cut{ext}"
    p.write_bytes(data[:cut])
    _expect(p, re.escape(pattern) if kind != "glb" else pattern)


@pytest.mark.parametrize("kind", ["obj face", "obj vertex", "gzip", "zip", "3mf"])
def test_a_cut_off_obj_gzip_or_zip_says_it_is_truncated(tmp_path, sphere, kind):
    """An OBJ cut inside a face record read as the faces before the cut (an open sheet), a
    gzip cut off was "not a readable gzip file (Compressed file ended before ...)" and a zip
    or 3MF cut off "File is not a zip file"; each now says it looks truncated. The whole OBJ without
    its last newline, as some exporters end it, still loads."""
    import gzip
    import zipfile

    from .conftest import write_obj

    obj = write_obj(tmp_path / "whole.obj", sphere.vertices, sphere.faces).read_bytes().rstrip(b"\n")
    (tmp_path / "whole.obj").write_bytes(obj)
    assert load_mesh(tmp_path / "whole.obj").raw_faces == len(sphere.faces)
    if kind.startswith("obj"):
        record = b"\nf " if kind == "obj face" else b"\nv "
        at = obj.index(record, len(obj) // 2 if kind == "obj face" else 0) + len(record)
        data, name, pattern = obj[:at + obj[at:].index(b" ") + 2], "cut.obj", "OBJ whose last line stops part-way"
    elif kind == "gzip":
        packed = gzip.compress(obj)
        data, name, pattern = packed[:len(packed) // 2], "cut.obj.gz", "gzip file that ends before its end-of-stream"
    elif kind == "zip":
        buffer = io.BytesIO()
        with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
            archive.writestr("part.obj", obj)
        packed = buffer.getvalue()
        data, name, pattern = packed[:len(packed) // 2], "cut.zip", "zip archive without the directory that ends it"
    else:  # a 3MF is a zip archive too; trimesh said "File is not a zip file"
        packed = sphere.export(file_type="3mf")
        (tmp_path / "whole.3mf").write_bytes(packed)
        assert load_mesh(tmp_path / "whole.3mf").raw_faces == len(sphere.faces)
        data, name, pattern = packed[:len(packed) // 2], "cut.3mf", "3MF .a zip archive. without the directory"
    p = tmp_path / name
    p.write_bytes(data)
    _expect(p, pattern + r".*\(a truncated file\?\)")


@pytest.mark.parametrize("faces_first, endian", [(False, "<"), (True, "<"), (False, ">")])
def test_binary_ply_of_quads_and_triangles_loads(tmp_path, faces_first, endian):
    """Modelling tools write binary PLY with quads beside triangles; trimesh's reader takes
    the first face's corner count for all and refused such files ("PLY is unexpected length"),
    and files whose faces come before their vertices. They load, polygons fanned into
    triangles: a unit cube of five quads and one quad split in two is closed, volume 1."""
    corners = [(x, y, z) for x in (0, 1) for y in (0, 1) for z in (0, 1)]
    quads = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4]]
    polygons = quads + [[1, 5, 7], [1, 7, 3]]  # the z = 1 side as two triangles
    p = tmp_path / "cube.ply"
    p.write_bytes(_binary_ply(corners, polygons, faces_first=faces_first, endian=endian))
    got = load_mesh(p)
    assert len(got.mesh.faces) == 12
    assert got.mesh.is_watertight and got.mesh.volume == pytest.approx(1.0)


def test_a_binary_ply_cut_short_still_gets_a_one_line_error(tmp_path):
    corners = [(x, y, z) for x in (0, 1) for y in (0, 1) for z in (0, 1)]
    data = _binary_ply(corners, [[0, 1, 3, 2], [4, 6, 7, 5], [1, 5, 7]])
    p = tmp_path / "cut.ply"
    p.write_bytes(data[:-7])
    _expect(p, re.escape("cut.ply: PLY declaring 3 faces holds 2 (a truncated file?)"))


@pytest.mark.parametrize("fmt", ["obj", "off", "stl_ascii", "ply_ascii", "ply_binary"])
def test_names_and_comments_in_latin1_do_not_stop_a_file_loading(tmp_path, sphere, fmt):
    # exporters write names and comments in the user's own encoding; trimesh's parsers then
    # failed ("No module named 'charset_normalizer'", or a UnicodeDecodeError on a PLY header)
    import trimesh

    mesh = trimesh.Trimesh(sphere.vertices, sphere.faces, process=False)
    ext, kind = (fmt.split("_") + [""])[:2]
    if ext == "ply":
        data = mesh.export(file_type="ply", encoding="binary" if kind == "binary" else "ascii")
        data = data.replace(b"ply\n", "ply\ncomment modèle café\n".encode("latin-1"), 1)
    elif ext == "stl":
        data = mesh.export(file_type="stl_ascii").replace("solid", "solid café", 1).encode("latin-1")
    else:
        text = mesh.export(file_type=ext)
        head = "# modèle café" if ext == "obj" else "OFF\n# modèle café"
        text = head + "\n" + (text if ext == "obj" else text.split("\n", 1)[1])
        data = text.encode("latin-1")
    with pytest.raises(UnicodeDecodeError):
        data.decode("utf-8")  # the file really is not UTF-8
    p = tmp_path / f"latin1.{ext}"
    p.write_bytes(data)
    m = load_mesh(p)
    assert len(m.mesh.faces) == len(sphere.faces)
    assert m.report.watertight
    assert abs(m.mesh.volume - sphere.volume) < 1e-3 * sphere.volume


def test_binary_stl_whose_bytes_are_not_text_is_left_as_it_is(tmp_path, sphere):
    # the text fix above must not touch a binary STL, even one whose header starts "solid"
    import trimesh

    data = bytearray(trimesh.Trimesh(sphere.vertices, sphere.faces).export(file_type="stl"))
    header = b"solid made by CAD \xe9\xe8"
    data[:len(header)] = header  # the same length: only the 80-byte header changes
    p = tmp_path / "binary.stl"
    p.write_bytes(bytes(data))
    m = load_mesh(p)
    assert len(m.mesh.faces) == len(sphere.faces)
    assert abs(m.mesh.volume - sphere.volume) < 1e-3 * sphere.volume


@pytest.mark.parametrize("fmt", ["obj", "off", "ply", "stl_ascii"])
def test_a_utf8_byte_order_mark_does_not_lose_geometry(tmp_path, sphere, fmt):
    # Windows editors start text files with EF BB BF; an OBJ whose first line was then
    # "\ufeffv ..." lost its first vertex and failed on the last face's index
    import trimesh

    mesh = trimesh.Trimesh(sphere.vertices, sphere.faces, process=False)
    ext = fmt.split("_")[0]
    data = mesh.export(file_type=fmt, **({"encoding": "ascii"} if ext == "ply" else {}))
    data = data if isinstance(data, bytes) else data.encode()
    if ext == "obj":  # a vertex on the first line, as many exporters write it
        data = b"\n".join(line for line in data.splitlines() if not line.startswith(b"#"))
    p = tmp_path / f"bom.{ext}"
    p.write_bytes(b"\xef\xbb\xbf" + data)
    m = load_mesh(p)
    assert len(m.mesh.faces) == len(sphere.faces) and m.raw_vertices >= len(sphere.vertices)
    assert abs(m.mesh.volume - sphere.volume) < 1e-3 * sphere.volume


@pytest.mark.parametrize("variant", ["tabs", "utf16", "comments"])
def test_obj_with_tabs_or_in_utf16_loads(tmp_path, sphere, variant):
    # tab-separated fields (valid OBJ) and Notepad's "Unicode" (UTF-16) both read "no faces";
    # a comment after a line's data ("v 1 2 3 # corner") made trimesh refuse the whole file
    import trimesh

    text = trimesh.Trimesh(sphere.vertices, sphere.faces, process=False).export(file_type="obj")
    if variant == "comments":
        text = "\n".join(f"{line}  # {line[:1]}{i}" if line[:1] in "vf" else line
                         for i, line in enumerate(text.splitlines()))
    data = text.replace(" ", "\t").encode() if variant == "tabs" else text.encode(
        "utf-16" if variant == "utf16" else "utf-8")
    p = tmp_path / f"{variant}.obj"
    p.write_bytes(data)
    m = load_mesh(p)
    assert len(m.mesh.faces) == len(sphere.faces)
    assert abs(m.mesh.volume - sphere.volume) < 1e-3 * sphere.volume


@pytest.mark.parametrize("fault", ["count 0", "trailing bytes", "solid header, count 0"])
def test_binary_stl_whose_count_disagrees_with_its_size_reads(tmp_path, sphere, fault):
    # some exporters leave the triangle count 0, or pad the file: trimesh took such files for
    # ASCII and failed ("No module named 'charset_normalizer'")
    import trimesh

    data = trimesh.exchange.stl.export_stl(sphere)
    zero = (0).to_bytes(4, "little")
    data = {"count 0": data[:80] + zero + data[84:], "trailing bytes": data + bytes(37),
            "solid header, count 0": b"solid exported by CAD".ljust(80) + zero + data[84:]}[fault]
    p = tmp_path / "part.stl"
    p.write_bytes(data)
    m = load_mesh(p)
    assert len(m.mesh.faces) == len(sphere.faces) and m.mesh.is_watertight


def test_truncated_binary_stl_says_so(tmp_path, sphere):
    import trimesh

    p = tmp_path / "cut.stl"
    p.write_bytes(trimesh.exchange.stl.export_stl(sphere)[:-500])
    _expect(p, f"binary STL declaring {len(sphere.faces):,} triangles holds {len(sphere.faces) - 10:,}")


def _ascii_stl(mesh) -> str:
    import trimesh

    return trimesh.Trimesh(mesh.vertices, mesh.faces).export(file_type="stl_ascii")


@pytest.mark.parametrize("cut", ["endloop", "vertex", "outer loop", "facet normal"])
def test_truncated_ascii_stl_says_it_is_truncated(tmp_path, sphere, cut):
    # a download cut inside a facet: the whole facets before it are not the whole part
    text = _ascii_stl(sphere)
    p = tmp_path / "cut.stl"
    p.write_text(text[:text.rindex(cut, 0, len(text) // 2) + len(cut) + 3])
    _expect(p, "stops inside a facet, before its 'endsolid'")


def test_ascii_stl_cut_inside_its_second_solid_says_so(tmp_path, sphere):
    import trimesh

    # the first solid is whole and closed; trimesh alone would read it as all there is
    second = _ascii_stl(sphere)
    p = tmp_path / "cut.stl"
    p.write_text(_ascii_stl(trimesh.creation.box()) + second[:second.rindex("vertex", 0, len(second) // 2) + 10])
    _expect(p, "stops inside a facet")


@pytest.mark.parametrize("body, pattern", [
    (b"\0" * 80, r"80 bytes, shorter than a binary STL's 80-byte header and triangle count"),  # robosuite's
    (b"exported by CAD".ljust(40), "40 bytes, shorter than a binary STL's"),
    (b"\0" * 80 + (0).to_bytes(4, "little"), "binary STL of 0 triangles"),
    (b"solid empty\nendsolid empty\n", "ASCII STL with no facets"),
])
def test_stl_with_no_triangles_says_which_kind(tmp_path, body, pattern):
    # an 80-byte header alone was called "an ASCII STL that stops before its 'endsolid'", and a
    # binary file of 0 triangles "a point cloud?"
    p = tmp_path / "empty.stl"
    p.write_bytes(body)
    _expect(p, pattern)


def test_ascii_stl_with_whole_facets_and_no_endsolid_is_read(tmp_path, sphere):
    # some exporters never write the closing line (OpenMesh's own test cube has none)
    text = _ascii_stl(sphere)
    p = tmp_path / "open.stl"
    p.write_text(text.rsplit("endsolid", 1)[0])
    loaded = load_mesh(p)
    assert len(loaded.mesh.faces) == len(sphere.faces)
    assert loaded.mesh.is_watertight
    with pytest.raises(InputError, match="stops before its 'endsolid'"):
        (tmp_path / "bare.stl").write_text("solid part\n")
        load_mesh(tmp_path / "bare.stl")


def test_gltf_reads_the_buffers_beside_it_and_names_a_missing_one(tmp_path, sphere):
    # a .gltf keeps its geometry in .bin files next to it; they were never found (read from
    # memory without a resolver), so every such file failed with "'NoneType' object ..."
    import trimesh

    files = trimesh.Scene(trimesh.Trimesh(sphere.vertices, sphere.faces)).export(file_type="gltf")
    for name, data in files.items():
        (tmp_path / name).write_bytes(data)
    m = load_mesh(tmp_path / "model.gltf")
    assert len(m.mesh.faces) == len(sphere.faces)
    mm3 = 1000.0 ** 3  # a glTF is in metres; sculpt reads millimetres
    assert abs(m.mesh.volume - sphere.volume * mm3) < 1e-3 * sphere.volume * mm3
    missing = next(name for name in files if name.endswith(".bin"))
    # the recorded digest covers the geometry in the buffer, not only the .gltf's JSON
    buffer = bytearray(files[missing])
    buffer[0] ^= 1
    (tmp_path / missing).write_bytes(bytes(buffer))
    assert load_mesh(tmp_path / "model.gltf").sha256 != m.sha256
    (tmp_path / missing).unlink()
    _expect(tmp_path / "model.gltf", f"refers to {missing}, which is not beside it")


def _draco_glb(mesh) -> bytes:
    import trimesh
    from trimesh.exchange.gltf import export_glb

    data = export_glb(trimesh.Scene(mesh), extension_draco=True)
    assert b"KHR_draco_mesh_compression" in data  # really compressed
    return data


def test_draco_compressed_glb_reads_as_its_mesh(tmp_path, sphere):
    # most GLBs on the web are Draco-compressed: without DracoPy trimesh left placeholder
    # zeros and sculpt read "all vertices are at one point"
    (tmp_path / "web.glb").write_bytes(_draco_glb(sphere))
    m = load_mesh(tmp_path / "web.glb")
    assert len(m.mesh.faces) == len(sphere.faces)
    assert m.mesh.is_watertight
    mm3 = 1000.0 ** 3  # a glTF is in metres; sculpt reads millimetres
    assert abs(m.mesh.volume - sphere.volume * mm3) < 1e-3 * sphere.volume * mm3  # 14-bit quantised positions


def test_draco_glb_without_dracopy_or_damaged_gets_one_line(tmp_path, sphere, monkeypatch):
    import importlib.util
    import subprocess
    import sys

    good = _draco_glb(sphere)
    (tmp_path / "web.glb").write_bytes(good)
    find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "DracoPy" else find_spec(name, *a))
    _expect(tmp_path / "web.glb", "Draco-compressed, which needs the DracoPy package")
    monkeypatch.undo()
    # the compressed buffer zeroed: trimesh cannot decode it, and says so in warnings that
    # the CLI keeps out of its one line (a real process: pytest captures logging itself)
    start = good.index(b"BIN\x00") + 4
    (tmp_path / "bad.glb").write_bytes(good[:start] + bytes(len(good) - start))
    _expect(tmp_path / "bad.glb", "could not be decoded")
    r = subprocess.run([sys.executable, "-m", "sculpt_cli.cli", "check", str(tmp_path / "bad.glb")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 3
    lines = [x for x in (r.stdout + r.stderr).splitlines() if x.strip()]
    assert len(lines) == 1 and "could not be decoded" in lines[0], r.stdout + r.stderr
    # nor do `sculpt batch`'s worker processes print them (they quiet trimesh as the CLI does)
    (tmp_path / "rows.csv").write_text(f"source,target,name\n{tmp_path / 'bad.glb'},{tmp_path / 'web.glb'},a\n"
                                       f"{tmp_path / 'bad.glb'},{tmp_path / 'web.glb'},b\n")
    r = subprocess.run([sys.executable, "-m", "sculpt_cli.cli", "batch", str(tmp_path / "rows.csv"),
                        "--out", str(tmp_path / "out"), "--workers", "2"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 1 and "could not be decoded" in r.stdout + r.stderr, r.stdout + r.stderr
    assert "failed to process" not in r.stdout + r.stderr


def _glb(doc: dict, binary: bytes) -> bytes:
    import json
    import struct

    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    binary += bytes(-len(binary) % 4)
    return (b"glTF" + struct.pack("<II", 2, 28 + len(js) + len(binary)) + struct.pack("<I", len(js)) + b"JSON"
            + js + struct.pack("<I", len(binary)) + b"BIN\x00" + binary)


@pytest.mark.parametrize("required", ["EXT_meshopt_compression", "EXT_made_up"])
def test_glb_that_requires_an_unreadable_extension_is_named(tmp_path, required):
    # gltfpack's meshopt compression: trimesh read "list index out of range"
    doc = {"asset": {"version": "2.0"}, "extensionsUsed": [required], "extensionsRequired": [required],
           "buffers": [{"byteLength": 64}, {"byteLength": 96, "extensions": {required: {"fallback": True}}}],
           "bufferViews": [{"buffer": 1, "byteOffset": 0, "byteLength": 48,
                            "extensions": {required: {"buffer": 0, "byteOffset": 0, "byteLength": 32,
                                                      "byteStride": 12, "mode": "ATTRIBUTES", "count": 4}}}],
           "accessors": [{"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3"},
                         {"bufferView": 1, "componentType": 5125, "count": 12, "type": "SCALAR"}],
           "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}],
           "nodes": [{"mesh": 0}], "scenes": [{"nodes": [0]}], "scene": 0}
    (tmp_path / "packed.glb").write_bytes(_glb(doc, b"\x01" * 64))
    if required == "EXT_meshopt_compression":
        _expect(tmp_path / "packed.glb", "compressed with EXT_meshopt_compression, which sculpt cannot decode")
    else:  # any other failure names what the file requires
        _expect(tmp_path / "packed.glb", "it requires the glTF extensions EXT_made_up")


@pytest.mark.parametrize("scale", [1e39, 1e300])
def test_absurdly_large_coordinates_get_a_one_line_error(tmp_path, sphere, scale):
    # past 32-bit floats' range they became infinities in manifold3d's mesh, and past 1e150
    # KD-tree distances overflowed: `check` printed an internal error for both
    p = write_obj(tmp_path / "huge.obj", sphere.vertices * scale, sphere.faces)
    _expect(p, "coordinates reach")


def _zip(path, members: dict) -> None:
    import zipfile

    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in members.items():
            zf.writestr(name, data)


def test_a_download_zip_with_one_mesh_reads_as_that_mesh(tmp_path, sphere):
    # the shape of a Thingiverse "download all files" archive, with macOS's resource copies
    stl = sphere.export(file_type="stl")
    _zip(tmp_path / "thing.zip", {"README.txt": "by someone", "images/a.png": b"\x89PNG\r\n",
                                  "files/ball.STL": stl, "__MACOSX/files/._ball.STL": b"\x00\x05junk"})
    loaded = load_mesh(tmp_path / "thing.zip")
    assert loaded.mesh.is_watertight and len(loaded.mesh.faces) == len(sphere.faces)
    assert abs(loaded.mesh.volume - sphere.volume) < 1e-4 * sphere.volume
    assert loaded.summary()["member"] == "files/ball.STL"


def test_a_zipped_gltf_finds_its_buffers_in_the_archive(tmp_path, sphere):
    import trimesh

    files = trimesh.Scene(sphere).export(file_type="gltf")
    assert any(k.endswith(".bin") for k in files)  # the buffer is a separate member
    _zip(tmp_path / "model.zip", {f"model/{k}": v for k, v in files.items()})
    assert len(load_mesh(tmp_path / "model.zip").mesh.faces) == len(sphere.faces)


@pytest.mark.parametrize("members, pattern", [
    ({"a.stl": "A", "b.obj": "B"}, r"holds 2 mesh files \(a.stl, b.obj\); extract the one to use"),
    ({"notes.txt": "x"}, "holds no mesh file"),
])
def test_a_zip_without_exactly_one_mesh_says_what_it_holds(tmp_path, members, pattern):
    _zip(tmp_path / "parts.zip", members)
    _expect(tmp_path / "parts.zip", pattern)


def test_damaged_or_oversized_archives_get_a_one_line_error(tmp_path, sphere):
    (tmp_path / "cut.zip").write_bytes(b"PK\x03\x04" + bytes(40))
    _expect(tmp_path / "cut.zip", "zip archive without the directory that ends it")
    (tmp_path / "bad.zip").write_bytes(b"PK\x03\x04" + bytes(40) + b"PK\x05\x06" + bytes(5))
    _expect(tmp_path / "bad.zip", "not a readable zip archive")
    (tmp_path / "cut.stl.gz").write_bytes(b"\x1f\x8b\x08\x00" + bytes(12))
    _expect(tmp_path / "cut.stl.gz", "not a readable gzip file")  # damaged, not cut short
    # bytes lost before the directory: the member's recorded offset points before the start
    _zip(tmp_path / "whole.zip", {"part.stl": sphere.export(file_type="stl")})
    data = (tmp_path / "whole.zip").read_bytes()
    (tmp_path / "short.zip").write_bytes(data[:10] + data[70:])
    _expect(tmp_path / "short.zip", r"short.zip \(part.stl\): cannot be unpacked")
    # a member that unpacks past the face limit's size is refused before it is inflated
    _zip(tmp_path / "bomb.zip", {"big.obj": b"v 0 0 0\n" * 200_000})
    _expect(tmp_path / "bomb.zip", r"bomb.zip \(big.obj\): 2 MB unpacked is too large", max_faces=1000)
    import gzip

    (tmp_path / "bomb.obj.gz").write_bytes(gzip.compress(b"v 0 0 0\n" * 200_000))
    _expect(tmp_path / "bomb.obj.gz", "unpacks to over 1 MB", max_faces=1000)


def test_a_gzipped_mesh_reads_by_its_inner_extension(tmp_path, sphere):
    import gzip

    (tmp_path / "ball.stl.gz").write_bytes(gzip.compress(sphere.export(file_type="stl")))
    assert load_mesh(tmp_path / "ball.stl.gz").mesh.is_watertight
    (tmp_path / "ball.gz").write_bytes(gzip.compress(b"x"))
    _expect(tmp_path / "ball.gz", "a gzip file, but not of a mesh")


@pytest.mark.parametrize("fmt, name, pattern", [
    ("stl", "ball.obj", "is a binary STL file, not an OBJ as its name says; rename it to ball.stl"),
    ("stl_ascii", "ball.off", "is an ASCII STL file, not an OFF as its name says; rename it to ball.stl"),
    ("glb", "ball.stl", r"is a GLB \(binary glTF\) file, not an STL as its name says; rename it to ball.glb"),
    ("ply", "ball.obj", "is a PLY file, not an OBJ as its name says; rename it to ball.ply"),
    ("obj", "ball.stl", "is an OBJ file, not an STL as its name says; rename it to ball.obj"),
    ("off", "ball.ply", "is an OFF file, not a PLY as its name says; rename it to ball.off"),
])
def test_a_file_named_as_another_format_says_what_it_is(tmp_path, sphere, fmt, name, pattern):
    # an STL saved as .obj read as "no faces (a point cloud?)"
    data = sphere.export(file_type=fmt)
    (tmp_path / name).write_bytes(data.encode() if isinstance(data, str) else data)
    _expect(tmp_path / name, pattern)


def test_a_modelnet_off_without_a_space_after_off_reads_with_no_extension(tmp_path, sphere):
    """ModelNet's OFF files start "OFF216 183 0" (trimesh reads them); read with no extension
    or from a pipe, its bytes were no format sculpt knew."""
    data = _off(np.asarray(sphere.vertices), np.asarray(sphere.faces)).replace(b"OFF\n", b"OFF", 1)
    (tmp_path / "chair_0001").write_bytes(data)
    got = load_mesh(tmp_path / "chair_0001")
    assert got.raw_faces == len(sphere.faces) and got.mesh.is_watertight


@pytest.mark.parametrize("unit, mm", [("inch", 25.4), ("centimeter", 10.0), ("micron", 0.001), (None, 1.0)])
def test_a_3mf_s_declared_unit_is_converted_to_millimetres(tmp_path, unit, mm):
    # a 1-inch cube 3MF was checked as a 1 mm one: the unit attribute was ignored
    import zipfile

    cube = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)]
    tris = [(0, 2, 1), (0, 3, 2), (4, 5, 6), (4, 6, 7), (0, 1, 5), (0, 5, 4), (1, 2, 6), (1, 6, 5),
            (2, 3, 7), (2, 7, 6), (3, 0, 4), (3, 4, 7)]
    attr = f' unit="{unit}"' if unit else ""
    model = (f'<?xml version="1.0" encoding="UTF-8"?><model{attr} '
             'xmlns="http://schemas.microsoft.com/3dmanufacturing/core/2015/02"><resources>'
             '<object id="1" type="model"><mesh><vertices>'
             + "".join(f'<vertex x="{x}" y="{y}" z="{z}"/>' for x, y, z in cube) + "</vertices><triangles>"
             + "".join(f'<triangle v1="{a}" v2="{b}" v3="{c}"/>' for a, b, c in tris)
             + '</triangles></mesh></object></resources><build><item objectid="1"/></build></model>')
    rels = ('<?xml version="1.0" encoding="UTF-8"?><Relationships xmlns="http://schemas.openxmlformats.org/'
            'package/2006/relationships"><Relationship Target="/3D/3dmodel.model" Id="rel0" '
            'Type="http://schemas.microsoft.com/3dmanufacturing/2013/01/3dmodel"/></Relationships>')
    with zipfile.ZipFile(tmp_path / "cube.3mf", "w") as z:
        z.writestr("_rels/.rels", rels)
        z.writestr("3D/3dmodel.model", model)
    m = load_mesh(tmp_path / "cube.3mf")
    assert np.ptp(m.mesh.vertices, axis=0) == pytest.approx([mm] * 3)
    assert m.summary().get("scaled_to_mm", 1.0) == pytest.approx(mm)
    from sculpt_cli.pipeline.solidify import check_file

    report = check_file(tmp_path / "cube.3mf")
    assert report["bbox_mm"] == pytest.approx([mm] * 3) and report["units"] == (unit if mm != 1.0 else None)



@pytest.mark.parametrize("where", ["between vertices and faces", "after the first vertex"])
def test_an_off_file_with_comments_after_its_data_begins_loads(tmp_path, sphere, where):
    """trimesh's comment stripping repeats the text before a file's first "#" once more, so a
    comment after the data begins ("# faces" between the sections, or "0.5 1 2  # tip") made it
    fail ("invalid literal for int()") or read the count line as a vertex and no faces at all.
    OFF has no text, so every comment is dropped before it reads the file."""
    text = _off(np.asarray(sphere.vertices), np.asarray(sphere.faces)).decode("ascii").splitlines()
    if where == "between vertices and faces":
        text.insert(2 + len(sphere.vertices), "# faces")
    else:
        text[2] += "  # the first vertex"
    p = tmp_path / "noted.off"
    p.write_text("\n".join(text) + "\n")
    got = load_mesh(p)
    assert got.raw_faces == len(sphere.faces) and got.raw_vertices == len(sphere.vertices)
    assert got.mesh.is_watertight
    np.testing.assert_allclose(got.mesh.volume, sphere.volume, rtol=1e-5)


def test_stl_read_directly_gives_what_trimesh_load_gives(sphere):
    """Binary and ASCII STL are read by trimesh's STL reader without trimesh.load's scene
    (1.0-1.7 -> 0.06 s parsing a 1.3M-face file): the same vertices and faces, bit for bit; an ASCII
    file of several solids still goes through trimesh.load, which joins them."""
    import trimesh

    from sculpt_cli.geometry.io import _stl_direct

    for kind in ("stl", "stl_ascii"):
        data = sphere.export(file_type=kind)
        data = data.encode("ascii") if isinstance(data, str) else data
        ref = trimesh.load(io.BytesIO(data), file_type="stl", force="mesh", process=False)
        got = _stl_direct(data)
        np.testing.assert_array_equal(np.asarray(got.vertices), np.asarray(ref.vertices))
        np.testing.assert_array_equal(np.asarray(got.faces), np.asarray(ref.faces))
    two = (trimesh.creation.box().export(file_type="stl_ascii") + sphere.export(file_type="stl_ascii")).encode()
    assert _stl_direct(two) is None
    assert len(trimesh.load(io.BytesIO(two), file_type="stl", force="mesh", process=False).faces) == 12 + len(sphere.faces)


def test_parts_placed_by_a_glb_s_node_hierarchy_are_read_where_it_places_them(tmp_path):
    """A viewer's GLB (a VR controller of 17 parts) places each part by a chain of node
    transforms, and one mesh may be instanced at several places. The parts must be read where
    the scene puts them, each instance its own copy, in millimetres: taking the meshes as
    stored would stack every part at its own origin."""
    import trimesh
    from trimesh.transformations import rotation_matrix, scale_matrix, translation_matrix

    box = trimesh.creation.box([0.01, 0.01, 0.01])  # metres, as glTF has them: 10 mm
    scene = trimesh.Scene()
    scene.add_geometry(box, node_name="base", geom_name="box")
    scene.graph.update(frame_to="arm", frame_from="world",
                       matrix=translation_matrix([0.05, 0, 0]) @ rotation_matrix(np.pi / 4, [0, 0, 1]))
    scene.add_geometry(box, node_name="tip", geom_name="box", parent_node_name="arm",
                       transform=translation_matrix([0, 0.02, 0]) @ scale_matrix(2.0))
    path = tmp_path / "controller.glb"
    path.write_bytes(scene.export(file_type="glb"))
    m = load_mesh(path)
    assert m.units == "meters" and len(m.mesh.faces) == 24
    assert abs(m.mesh.volume - (1000 + 8000)) < 1e-6 * 9000  # two bodies: 10 mm and 20 mm cubes
    tip = np.array([50.0, 0, 0]) + rotation_matrix(np.pi / 4, [0, 0, 1])[:3, :3] @ np.array([0, 20.0, 0])
    centres = sorted(trimesh.Trimesh(m.mesh.vertices, m.mesh.faces).split(only_watertight=False),
                     key=lambda b: b.volume)
    assert np.allclose(centres[0].bounds.mean(axis=0), 0, atol=1e-6)
    assert np.allclose(centres[1].bounds.mean(axis=0), tip, atol=1e-6)


def test_a_slicer_project_3mf_reads_its_components_from_their_own_model_files(tmp_path):
    """Bambu Studio and PrusaSlicer projects (MakerWorld's and Printables' downloads) keep
    each object's mesh in its own part file (3MF's production extension: a component with a
    ``p:path``) and place it by the component's and the build item's transforms. Both parts
    must be read, each where the transforms put it."""
    import zipfile

    import trimesh

    ball = trimesh.creation.icosphere(2, radius=10.0)
    verts = "".join(f'<vertex x="{x:.6f}" y="{y:.6f}" z="{z:.6f}"/>' for x, y, z in ball.vertices)
    tris = "".join(f'<triangle v1="{a}" v2="{b}" v3="{c}"/>' for a, b, c in ball.faces)
    core = "http://schemas.microsoft.com/3dmanufacturing/core/2015/02"
    prod = "http://schemas.microsoft.com/3dmanufacturing/production/2015/06"
    head = f'<?xml version="1.0" encoding="UTF-8"?>\n<model unit="millimeter" xmlns="{core}" xmlns:p="{prod}" ' \
           'requiredextensions="p">'
    part = f'{head}<resources><object id="1" type="model"><mesh><vertices>{verts}</vertices>' \
           f'<triangles>{tris}</triangles></mesh></object></resources><build/></model>'
    main = (f'{head}<resources><object id="2" type="model"><components>'
            '<component p:path="/3D/Objects/object_1.model" objectid="1" transform="1 0 0 0 1 0 0 0 1 0 0 0"/>'
            '<component p:path="/3D/Objects/object_1.model" objectid="1" transform="1 0 0 0 1 0 0 0 1 30 0 0"/>'
            '</components></object></resources><build><item objectid="2" '
            'transform="1 0 0 0 1 0 0 0 1 128 128 10" printable="1"/></build></model>')
    rel = '<?xml version="1.0" encoding="UTF-8"?>\n<Relationships ' \
          'xmlns="http://schemas.openxmlformats.org/package/2006/relationships"><Relationship Target="{}" ' \
          'Id="rel-1" Type="http://schemas.microsoft.com/3dmanufacturing/2013/01/3dmodel"/></Relationships>'
    types = ('<?xml version="1.0" encoding="UTF-8"?>\n<Types xmlns="http://schemas.openxmlformats.org/package/'
             '2006/content-types"><Default Extension="rels" ContentType="application/vnd.openxmlformats-package.'
             'relationships+xml"/><Default Extension="model" ContentType="application/vnd.ms-package.'
             '3dmanufacturing-3dmodel+xml"/></Types>')
    path = tmp_path / "project.3mf"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("[Content_Types].xml", types)
        z.writestr("_rels/.rels", rel.format("/3D/3dmodel.model"))
        z.writestr("3D/3dmodel.model", main)
        z.writestr("3D/_rels/3dmodel.model.rels", rel.format("/3D/Objects/object_1.model"))
        z.writestr("3D/Objects/object_1.model", part)
        z.writestr("Metadata/project_settings.config", "{}")
    m = load_mesh(path)
    assert len(m.mesh.faces) == 2 * len(ball.faces) and m.units is None
    assert np.allclose(m.mesh.bounds, [[118, 118, 0], [168, 138, 20]], atol=1e-4)
    assert abs(m.mesh.volume - 2 * ball.volume) < 1e-6 * ball.volume


def test_a_textured_glb_is_read_without_decoding_its_images(tmp_path, sphere, monkeypatch):
    """sculpt reads geometry only. A GLB of textured parts had every image decoded and, as the
    parts were joined, packed into one atlas: 8 parts with a 2048 px texture each took 13.4 s
    and 3.0 GB to check. Its images must not be opened at all, and its geometry read as before."""
    import PIL.Image
    import trimesh

    rng = np.random.default_rng(0)
    scene = trimesh.Scene()
    for k in range(3):
        part = sphere.copy()
        part.apply_translation([3.0 * k, 0, 0])
        image = PIL.Image.fromarray((rng.random((64, 64, 3)) * 255).astype(np.uint8))
        part.visual = trimesh.visual.TextureVisuals(uv=rng.random((len(part.vertices), 2)), image=image)
        scene.add_geometry(part, geom_name=f"part{k}")
    path = tmp_path / "textured.glb"
    path.write_bytes(scene.export(file_type="glb"))

    opened = []  # trimesh swallows a failing image read, so count the reads instead of failing them
    real_open = PIL.Image.open
    monkeypatch.setattr(PIL.Image, "open", lambda *a, **k: opened.append(1) or real_open(*a, **k))
    m = load_mesh(path)
    assert opened == []
    assert len(m.mesh.faces) == 3 * len(sphere.faces)
    assert np.allclose(m.mesh.bounds, [[-1000, -1000, -1000], [7000, 1000, 1000]], atol=1e-3)  # metres -> mm


def _instanced_glb(size, translations, rotations=None, scales=None, node_translation=(0.0, 0.0, 0.0)) -> bytes:
    """A GLB of one box ``size`` (metres) drawn by EXT_mesh_gpu_instancing at each of
    ``translations (N, 3)``, with ``rotations (N, 4)`` quaternions (x, y, z, w; a float32 array,
    or int16 for normalized shorts) and ``scales (N, 3)``, under a node at ``node_translation``."""
    import json
    import struct

    import trimesh

    box = trimesh.creation.box(size)
    n = len(translations)
    rotations = np.tile(np.float32([0, 0, 0, 1]), (n, 1)) if rotations is None else rotations
    scales = np.ones((n, 3), np.float32) if scales is None else scales
    blobs = [box.faces.astype("<u4"), box.vertices.astype("<f4"), np.asarray(translations, "<f4"),
             np.asarray(rotations, rotations.dtype.newbyteorder("<")), np.asarray(scales, "<f4")]
    views, binary = [], b""
    for b in blobs:
        views.append({"buffer": 0, "byteOffset": len(binary), "byteLength": b.nbytes})
        binary += b.tobytes() + b"\0" * (-b.nbytes % 4)
    kinds = [(5125, "SCALAR", box.faces.size), (5126, "VEC3", len(box.vertices)), (5126, "VEC3", n),
             (5126 if rotations.dtype.kind == "f" else 5122, "VEC4", n), (5126, "VEC3", n)]
    accessors = [{"bufferView": i, "componentType": c, "type": t, "count": k} for i, (c, t, k) in enumerate(kinds)]
    accessors[1].update(min=box.vertices.min(axis=0).tolist(), max=box.vertices.max(axis=0).tolist())
    if rotations.dtype.kind != "f":
        accessors[3]["normalized"] = True
    node = {"mesh": 0, "translation": list(node_translation),
            "extensions": {"EXT_mesh_gpu_instancing": {"attributes": {"TRANSLATION": 2, "ROTATION": 3, "SCALE": 4}}}}
    doc = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [node],
           "meshes": [{"primitives": [{"attributes": {"POSITION": 1}, "indices": 0}]}], "accessors": accessors,
           "bufferViews": views, "buffers": [{"byteLength": len(binary)}],
           "extensionsUsed": ["EXT_mesh_gpu_instancing"]}
    head = json.dumps(doc).encode()
    head += b" " * (-len(head) % 4)
    body = struct.pack("<I4s", len(head), b"JSON") + head + struct.pack("<I4s", len(binary), b"BIN\0") + binary
    return b"glTF" + struct.pack("<II", 2, 12 + len(body)) + body


def test_a_glb_s_gpu_instances_are_each_read_where_they_are_drawn(tmp_path):
    """EXT_mesh_gpu_instancing draws one mesh at many places (per-instance translation,
    rotation, scale under the node's transform). trimesh read the mesh once, at its node, and
    dropped the other instances without a word; every instance must be read, placed as drawn."""
    path = tmp_path / "posts.glb"
    path.write_bytes(_instanced_glb([0.01, 0.01, 0.01], [[0, 0, 0], [0.03, 0, 0], [0, 0.03, 0]],
                                    scales=np.float32([[1, 1, 1], [2, 2, 2], [1, 1, 1]]),
                                    node_translation=(0, 0, 0.05)))
    m = load_mesh(path).mesh
    assert len(m.faces) == 36 and abs(m.volume - (1000 + 8000 + 1000)) < 1e-3  # mm3
    assert np.allclose(m.bounds, [[-5, -10, 40], [40, 35, 60]], atol=1e-4)  # the 20 mm one spans y -10..10
    # rotations as normalized 16-bit quaternions: a quarter turn about z swaps a bar's x and y
    turn = np.int16([[0, 0, round(32767 * np.sqrt(0.5)), round(32767 * np.sqrt(0.5))]])
    path.write_bytes(_instanced_glb([0.02, 0.01, 0.01], [[0.1, 0, 0]], rotations=turn))
    m = load_mesh(path).mesh
    assert np.allclose(m.bounds, [[95, -10, -5], [105, 10, 5]], atol=1e-2)


def _as_gltf(data: bytes, folder, name: str, data_uri: bool = False):
    """The GLB ``data`` split into ``folder / name.gltf`` and its buffer, ``name.bin`` beside it
    (or a base64 ``data:`` URI inside it); returns the .gltf's path."""
    import base64
    import json

    size = int.from_bytes(data[12:16], "little")
    doc = json.loads(data[20:20 + size])
    binary = data[28 + size:]
    if data_uri:
        doc["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64.b64encode(binary).decode()
    else:
        (folder / f"{name}.bin").write_bytes(binary)
        doc["buffers"][0]["uri"] = f"{name}.bin"
    (folder / f"{name}.gltf").write_text(json.dumps(doc))
    return folder / f"{name}.gltf"


def test_gpu_instances_over_the_face_limit_are_refused_and_a_gltf_s_are_read(tmp_path):
    path = tmp_path / "forest.glb"
    path.write_bytes(_instanced_glb([0.01, 0.01, 0.01], np.zeros((100, 3))))  # 100 x 12 triangles
    _expect(path, r"GPU-instanced meshes .* hold over 1,000 faces, the limit; .* --max-faces", max_faces=1000)
    assert len(load_mesh(path, max_faces=1200).mesh.faces) == 12  # 100 boxes in one place, welded into one
    # a .gltf's instances are read as a .glb's, its buffer beside it or inside it
    data = _instanced_glb([0.01, 0.01, 0.01], [[0, 0, 0], [0.03, 0, 0]])
    path.write_bytes(data)
    want = load_mesh(path).mesh
    for inline in (False, True):
        got = load_mesh(_as_gltf(data, tmp_path, "forest", data_uri=inline)).mesh
        assert len(got.faces) == 24 and np.array_equal(got.vertices, want.vertices), inline
    _expect(_as_gltf(_instanced_glb([0.01] * 3, np.zeros((100, 3))), tmp_path, "forest"),
            r"GPU-instanced meshes .* hold over 1,000 faces", max_faces=1000)
    (tmp_path / "forest.bin").unlink()
    _expect(tmp_path / "forest.gltf", r"refers to forest\.bin, which is not beside it")


def _quantized_glb(mesh, dtype, normalized: bool, node_scale: float) -> bytes:
    """A GLB of ``mesh`` (metres) whose positions are integers of ``dtype`` under a node
    scaled by ``node_scale`` (KHR_mesh_quantization): normalized, ``value / max`` is the
    coordinate; not, the integer itself is, both times the node's scale."""
    import json
    import struct

    top = float(np.iinfo(dtype).max) if normalized else 1.0
    q = np.round(mesh.vertices / node_scale * top).astype(np.dtype(dtype).newbyteorder("<"))
    f = mesh.faces.astype("<u4")
    binary = f.tobytes() + q.tobytes() + b"\0" * (-q.nbytes % 4)
    code = {np.int8: 5120, np.uint8: 5121, np.int16: 5122, np.uint16: 5123}[dtype]
    position = {"bufferView": 1, "componentType": code, "type": "VEC3", "count": len(q),
                "min": q.min(axis=0).tolist(), "max": q.max(axis=0).tolist()}
    if normalized:
        position["normalized"] = True
    doc = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}],
           "nodes": [{"mesh": 0, "scale": [node_scale] * 3}],
           "meshes": [{"primitives": [{"attributes": {"POSITION": 1}, "indices": 0}]}],
           "accessors": [{"bufferView": 0, "componentType": 5125, "type": "SCALAR", "count": f.size}, position],
           "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": f.nbytes},
                           {"buffer": 0, "byteOffset": f.nbytes, "byteLength": q.nbytes}],
           "buffers": [{"byteLength": len(binary)}],
           "extensionsUsed": ["KHR_mesh_quantization"], "extensionsRequired": ["KHR_mesh_quantization"]}
    head = json.dumps(doc).encode()
    head += b" " * (-len(head) % 4)
    body = struct.pack("<I4s", len(head), b"JSON") + head + struct.pack("<I4s", len(binary), b"BIN\0") + binary
    return b"glTF" + struct.pack("<II", 2, 12 + len(body)) + body


@pytest.mark.parametrize("dtype,normalized,node_scale", [(np.int16, True, 1.0), (np.int16, True, 2.0),
                                                         (np.int8, True, 1.5), (np.int16, False, 1e-3)])
def test_a_quantized_glb_s_positions_are_read_at_their_size(tmp_path, sphere, dtype, normalized, node_scale):
    """glTF-Transform's and gltfpack's quantization (KHR_mesh_quantization) stores positions as
    small integers, normalized (value / max) or not, under a node scale. trimesh read normalized
    ones as the raw integers: a 2 m ball came out 65.5 km across. Both kinds must read at size."""
    path = tmp_path / "web.glb"
    path.write_bytes(_quantized_glb(sphere, dtype, normalized, node_scale))
    m = load_mesh(path).mesh
    step = node_scale / (float(np.iinfo(dtype).max) if normalized else 1.0) * 1000  # mm per integer step
    assert np.allclose(m.bounds, [[-1000, -1000, -1000], [1000, 1000, 1000]], atol=step)


def test_quantized_positions_in_a_gltf_are_read_as_in_a_glb(tmp_path, sphere):
    data = _quantized_glb(sphere, np.int16, True, 1.0)
    m = load_mesh(_as_gltf(data, tmp_path, "web")).mesh
    assert np.allclose(m.bounds, [[-1000, -1000, -1000], [1000, 1000, 1000]], atol=1 / 32.767)


def test_a_glb_s_triangle_fans_are_read_as_their_triangles(tmp_path):
    """glTF allows a primitive drawn as a triangle fan (mode 6), which trimesh read as no
    triangles at all ("no faces"); its fan must come out as the triangles it draws, indexed
    or not."""
    import json
    import struct

    corners = np.float32([[0, 0, 0], [0.01, 0, 0], [0.01, 0.01, 0], [0, 0.01, 0]])
    for indexed in (True, False):
        order = np.uint32([0, 1, 2, 3]) if indexed else None
        binary = (order.tobytes() if indexed else b"") + corners.tobytes()
        views = ([{"buffer": 0, "byteOffset": 0, "byteLength": 16}] if indexed else []) + \
            [{"buffer": 0, "byteOffset": 16 if indexed else 0, "byteLength": 48}]
        accessors = ([{"bufferView": 0, "componentType": 5125, "type": "SCALAR", "count": 4}] if indexed else []) + \
            [{"bufferView": len(views) - 1, "componentType": 5126, "type": "VEC3", "count": 4,
              "min": [0, 0, 0], "max": [0.01, 0.01, 0]}]
        prim = {"attributes": {"POSITION": len(accessors) - 1}, "mode": 6, **({"indices": 0} if indexed else {})}
        doc = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
               "meshes": [{"primitives": [prim]}], "accessors": accessors, "bufferViews": views,
               "buffers": [{"byteLength": len(binary)}]}
        head = json.dumps(doc).encode()
        head += b" " * (-len(head) % 4)
        body = struct.pack("<I4s", len(head), b"JSON") + head + struct.pack("<I4s", len(binary), b"BIN\0") + binary
        path = tmp_path / f"fan_{indexed}.glb"
        path.write_bytes(b"glTF" + struct.pack("<II", 2, 12 + len(body)) + body)
        m = load_mesh(path).mesh
        assert len(m.faces) == 2 and abs(m.area - 100.0) < 1e-4, indexed  # a 10 mm square, mm2 (float32)


def _skinned_arm_glb(weights, *, quantize: float | None = None, bad_joint: bool = False) -> bytes:
    """A GLB of an arm: two 1 m x 0.2 m x 0.2 m bars along x (x 0..1 and 1..2), skinned to two
    joints (a shoulder at the origin, an elbow at x = 1 below it) bound straight, the file's
    rest pose bending the elbow a quarter turn about z. ``weights (2, 2)``: each bar's weight on
    the shoulder and on the elbow. The skinned mesh's node has its own translation and a parent
    scaled 100x, both of which glTF says to ignore. ``quantize``: positions stored as normalized
    int16 of ``position / quantize``, the inverse bind matrices scaling them back (glTF-Transform's
    and gltfpack's layout); ``bad_joint``: a vertex names a joint the skin does not have."""
    import trimesh

    bars = [trimesh.creation.box([1.0, 0.2, 0.2], trimesh.transformations.translation_matrix([x, 0, 0]))
            for x in (0.5, 1.5)]
    v = np.vstack([b.vertices for b in bars])
    f = np.vstack([bars[0].faces, bars[1].faces + 8]).astype("<u4")
    joints = np.zeros((16, 4), "<u1")
    joints[:, 1] = 5 if bad_joint else 1
    w = np.zeros((16, 4), "<f4")
    w[:8, :2], w[8:, :2] = weights[0], weights[1]
    bind = [np.eye(4), trimesh.transformations.translation_matrix([1, 0, 0])]
    unscale = np.diag([quantize] * 3 + [1.0]) if quantize else np.eye(4)
    ibm = np.stack([np.linalg.inv(b) @ unscale for b in bind]).transpose(0, 2, 1).astype("<f4")  # column-major
    pos = (np.round(v / quantize * 32767).astype("<i2") if quantize else v.astype("<f4"))
    blobs = [f, pos, joints, w, ibm]
    views, binary = [], b""
    for b in blobs:
        views.append({"buffer": 0, "byteOffset": len(binary), "byteLength": b.nbytes,
                      **({"byteStride": 8} if b is pos and quantize else {})})
        binary += b.tobytes() + b"\0" * (-b.nbytes % 4)
        if b is pos and quantize:  # int16 VEC3 is padded to 8 bytes a vertex
            padded = np.zeros((16, 4), "<i2")
            padded[:, :3] = pos
            binary = binary[:views[-1]["byteOffset"]] + padded.tobytes()
            views[-1]["byteLength"] = padded.nbytes
    accessors = [{"bufferView": 0, "componentType": 5125, "type": "SCALAR", "count": f.size},
                 {"bufferView": 1, "componentType": 5122 if quantize else 5126, "type": "VEC3", "count": 16,
                  "min": pos.min(axis=0).tolist(), "max": pos.max(axis=0).tolist(),
                  **({"normalized": True} if quantize else {})},
                 {"bufferView": 2, "componentType": 5121, "type": "VEC4", "count": 16},
                 {"bufferView": 3, "componentType": 5126, "type": "VEC4", "count": 16},
                 {"bufferView": 4, "componentType": 5126, "type": "MAT4", "count": 2}]
    s = float(np.sqrt(0.5))
    nodes = [{"name": "shoulder", "children": [1]},
             {"name": "elbow", "translation": [1, 0, 0], "rotation": [0, 0, s, s]},
             {"name": "rig", "scale": [100, 100, 100], "children": [0, 3]},
             {"name": "arm", "mesh": 0, "skin": 0, "translation": [0, 5, 0]}]
    doc = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [2]}], "nodes": nodes,
           "skins": [{"joints": [0, 1], "inverseBindMatrices": 4}],
           "meshes": [{"primitives": [{"attributes": {"POSITION": 1, "JOINTS_0": 2, "WEIGHTS_0": 3},
                                       "indices": 0}]}],
           "accessors": accessors, "bufferViews": views, "buffers": [{"byteLength": len(binary)}]}
    if quantize:
        doc["extensionsUsed"] = doc["extensionsRequired"] = ["KHR_mesh_quantization"]
    return _glb(doc, binary)


def test_a_skinned_glb_is_read_in_the_pose_its_skin_gives_it(tmp_path):
    """glTF poses a skinned mesh by its joints (each vertex moved by its joints' world matrices
    times their inverse bind matrices, blended by its weights) and ignores the transform of the
    mesh's own node. trimesh ignored the skin and placed the mesh by its node: a character
    posed in the file read in its bind pose (a T-pose), and under a rig's scale 100x too large."""
    path = tmp_path / "arm.glb"
    # the forearm fully on the bent elbow: it points along +y from x = 1 (rig scale 100 applies
    # to the joints, which are under it: 100 m per unit, so 100,000 mm)
    path.write_bytes(_skinned_arm_glb([[1, 0], [0, 1]]))
    m = load_mesh(path).mesh
    assert np.allclose(m.bounds / 1e5, [[0, -0.1, -0.1], [1.1, 1.0, 0.1]], atol=1e-5)
    assert abs(m.volume / 1e15 - 2 * 0.04) < 1e-4  # both bars' volume, m3 at 100x: nothing stretched
    # half on each joint: the forearm's vertices halfway between straight and bent
    path.write_bytes(_skinned_arm_glb([[1, 0], [0.5, 0.5]]))
    m = load_mesh(path).mesh
    straight = np.array([2.0, 0.1, 0.1])
    bent = np.array([0.9, 1.0, 0.1])  # the far top corner (2, 0.1, .1) turned about the elbow
    assert np.any(np.all(np.isclose(m.vertices / 1e5, (straight + bent) / 2, atol=1e-5), axis=1))
    # quantized positions whose inverse bind matrices scale them back (KHR_mesh_quantization):
    # 2 m of arm, not the quantized units' 2 / 4 m
    path.write_bytes(_skinned_arm_glb([[1, 0], [1, 0]], quantize=4.0))
    m = load_mesh(path).mesh
    assert np.allclose(m.bounds / 1e5, [[0, -0.1, -0.1], [2.0, 0.1, 0.1]], atol=1e-4)


def test_a_skinned_gltf_in_a_zip_is_posed_as_a_glb_is(tmp_path):
    """Sketchfab's glTF download: a zip of scene.gltf, scene.bin and textures/. Its skinned
    meshes are posed as a .glb's are, the buffer read from the archive."""
    import zipfile

    data = _skinned_arm_glb([[1, 0], [0, 1]])
    (tmp_path / "arm.glb").write_bytes(data)
    want = load_mesh(tmp_path / "arm.glb").mesh
    folder = tmp_path / "unpacked"
    folder.mkdir()
    _as_gltf(data, folder, "scene")
    with zipfile.ZipFile(tmp_path / "arm.zip", "w") as z:
        z.write(folder / "scene.gltf", "scene.gltf")
        z.write(folder / "scene.bin", "scene.bin")
        z.writestr("textures/skin_baseColor.png", b"\x89PNG not decoded")
    got = load_mesh(tmp_path / "arm.zip").mesh
    assert np.array_equal(got.vertices, want.vertices) and np.array_equal(got.faces, want.faces)
    assert np.allclose(got.bounds / 1e5, [[0, -0.1, -0.1], [1.1, 1.0, 0.1]], atol=1e-5)


def _draco_arm_glb() -> bytes:
    """The arm of :func:`_skinned_arm_glb` (forearm fully on the bent elbow) with its mesh
    Draco-compressed (positions, joints and weights in the extension's buffer view), as
    glTF-Transform and gltf-pipeline write web characters."""
    import json

    import DracoPy

    plain = _skinned_arm_glb([[1, 0], [0, 1]])
    size = int.from_bytes(plain[12:16], "little")
    doc, binary = json.loads(plain[20:20 + size]), bytearray(plain[28 + size:])
    v = np.frombuffer(bytes(binary), "<f4", 48, doc["bufferViews"][1]["byteOffset"]).reshape(16, 3)
    f = np.frombuffer(bytes(binary), "<u4", 36 * 2, 0).reshape(-1, 3)
    joints = np.zeros((16, 4), "u1")
    joints[8:, 0] = 1
    weights = np.zeros((16, 4), "f4")
    weights[:, 0] = 1
    blob = DracoPy.encode(v, f, generic_attributes={0: joints, 1: weights}, preserve_order=True)
    decoded = DracoPy.decode(blob)
    position = next(a["unique_id"] for a in decoded.attributes if a["attribute_type"] == 0)
    generic = [a["unique_id"] for a in decoded.attributes if a["attribute_type"] == 4]  # in the order given
    count = len(decoded.points)
    doc["bufferViews"].append({"buffer": 0, "byteOffset": len(binary), "byteLength": len(blob)})
    binary += blob + b"\0" * (-len(blob) % 4)
    for i in (0, 1, 2, 3):
        doc["accessors"][i].pop("bufferView")
    for i in (1, 2, 3):
        doc["accessors"][i]["count"] = count
    doc["accessors"][0]["count"] = f.size
    doc["meshes"][0]["primitives"][0]["extensions"] = {"KHR_draco_mesh_compression": {
        "bufferView": len(doc["bufferViews"]) - 1,
        "attributes": {"POSITION": position, "JOINTS_0": generic[0], "WEIGHTS_0": generic[1]}}}
    doc["extensionsUsed"] = doc["extensionsRequired"] = ["KHR_draco_mesh_compression"]
    doc["buffers"][0]["byteLength"] = len(binary)
    return _glb(doc, bytes(binary))


def test_a_draco_compressed_skinned_glb_is_posed_too(tmp_path):
    path = tmp_path / "arm.glb"
    path.write_bytes(_draco_arm_glb())
    m = load_mesh(path).mesh
    assert np.allclose(m.bounds / 1e5, [[0, -0.1, -0.1], [1.1, 1.0, 0.1]], atol=1e-3)  # Draco's 14-bit grid


def test_a_skin_that_cannot_be_read_leaves_the_mesh_where_its_node_puts_it(tmp_path):
    path = tmp_path / "arm.glb"
    path.write_bytes(_skinned_arm_glb([[1, 0], [0, 1]], bad_joint=True))
    m = load_mesh(path).mesh  # trimesh's placement: the node's translation under the rig's scale
    assert np.allclose(m.bounds / 1e5, [[0, 4.9, -0.1], [2.0, 5.1, 0.1]], atol=1e-5)


def _morph_glb(mesh, mesh_weights, node_weights=None, sparse: bool = False) -> bytes:
    """A GLB of ``mesh`` (metres) with one morph target moving its first 10 vertices +1 m in x
    (stored sparse, as glTF-Transform writes targets, with ``sparse``), drawn at ``mesh_weights``
    or the node's ``node_weights``. With ``sparse`` the positions are sparse too: their buffer
    holds vertex 0 at the origin, and a sparse row puts it back where it belongs."""
    v = mesh.vertices.astype("<f4")
    f = mesh.faces.astype("<u4")
    delta = np.zeros_like(v)
    delta[:10, 0] = 1.0
    rows = np.arange(10, dtype="<u2")
    stored = v.copy()
    if sparse:
        stored[0] = 0.0
    blobs = [f, stored, delta[:10] if sparse else delta, rows, v[:1], np.zeros(1, "<u2")]
    views, binary = [], b""
    for b in blobs:
        views.append({"buffer": 0, "byteOffset": len(binary), "byteLength": b.nbytes})
        binary += b.tobytes() + b"\0" * (-b.nbytes % 4)
    position = {"bufferView": 1, "componentType": 5126, "type": "VEC3", "count": len(v),
                "min": v.min(axis=0).tolist(), "max": v.max(axis=0).tolist()}
    target = {"bufferView": 2, "componentType": 5126, "type": "VEC3", "count": len(v)}
    if sparse:
        position["sparse"] = {"count": 1, "indices": {"bufferView": 5, "componentType": 5123},
                              "values": {"bufferView": 4}}
        del target["bufferView"]
        target["sparse"] = {"count": 10, "indices": {"bufferView": 3, "componentType": 5123},
                            "values": {"bufferView": 2}}
    node = {"mesh": 0, **({"weights": node_weights} if node_weights is not None else {})}
    doc = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [node],
           "meshes": [{"primitives": [{"attributes": {"POSITION": 1}, "indices": 0, "targets": [{"POSITION": 2}]}],
                       "weights": mesh_weights}],
           "accessors": [{"bufferView": 0, "componentType": 5125, "type": "SCALAR", "count": f.size},
                         position, target],
           "bufferViews": views, "buffers": [{"byteLength": len(binary)}]}
    return _glb(doc, binary)


def test_a_glb_s_morph_targets_and_sparse_positions_are_read_as_drawn(tmp_path, sphere):
    """A mesh with morph targets is drawn at its weights (a Blender export's shape keys as set);
    sparse accessors replace some rows of their data. trimesh ignored both: the shape came out
    unmorphed, and a sparse target or position read as zeros or without its replacements."""
    top = sphere.vertices[:10, 0].max() * 1000  # mm
    for mesh_w, node_w, shift in (([0.5], None, 500.0), ([0.5], [0.0], 0.0), ([0.0], [1.0], 1000.0)):
        read = []
        for sparse in (False, True):
            path = tmp_path / f"face_{sparse}.glb"
            path.write_bytes(_morph_glb(sphere, mesh_w, node_w, sparse=sparse))
            read.append(load_mesh(path).mesh)
        plain, sparse = read
        assert len(plain.vertices) == len(sphere.vertices), (mesh_w, node_w)
        assert abs(plain.vertices[:, 0].max() - max(top + shift, 1000.0)) < 1e-3, (mesh_w, node_w)
        assert abs(plain.volume - sphere.volume * 1e9) < 0.05 * sphere.volume * 1e9 + shift * 1e6, (mesh_w, node_w)
        assert np.array_equal(sparse.vertices, plain.vertices) and np.array_equal(sparse.faces, plain.faces)


@pytest.mark.parametrize("fields", [
    {"meshes": 5}, {"meshes": [{"primitives": 5}]}, {"meshes": [{"primitives": [{"mode": 6, "attributes": 5}]}]},
    {"meshes": [{"primitives": [{"mode": 6, "indices": 99}]}]}, {"accessors": 5, "meshes": [{"primitives": [
        {"attributes": {"POSITION": 0}}]}]}, {"nodes": [{"mesh": 0, "extensions": 5}]},
    {"nodes": [{"mesh": 0, "extensions": {"EXT_mesh_gpu_instancing": 5}}]},
    {"nodes": [{"mesh": 0, "extensions": {"EXT_mesh_gpu_instancing": {"attributes": {"TRANSLATION": 7}}}}]},
    {"accessors": [{"normalized": True, "componentType": 5122, "bufferView": 9, "type": "VEC3", "count": 2}],
     "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}]},
])
def test_a_glb_whose_json_is_not_laid_out_as_gltf_s_gets_one_line(tmp_path, fields):
    """The GLB rewrite (instances, quantized positions, fans) reads the document before trimesh
    does; a document with the wrong types in those places (a number where a list belongs) must
    still end in the reader's one-line refusal, not an internal error."""
    import json
    import struct

    doc = {"asset": {"version": "2.0"}, "bufferViews": [{"buffer": 0, "byteLength": 64}],
           "buffers": [{"byteLength": 64}], "extensionsUsed": ["EXT_mesh_gpu_instancing"], **fields}
    head = json.dumps({**doc, "extras": {"words": ["normalized", '"mode"']}}).encode()  # the pre-checks' words
    head += b" " * (-len(head) % 4)
    body = struct.pack("<I4s", len(head), b"JSON") + head + struct.pack("<I4s", 64, b"BIN\0") + bytes(64)
    path = tmp_path / "odd.glb"
    path.write_bytes(b"glTF" + struct.pack("<II", 2, 12 + len(body)) + body)
    with pytest.raises(InputError) as info:
        load_mesh(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)
