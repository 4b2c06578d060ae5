"""Loading meshes people download, and writing files so that no half-written one is left.

Loading is where the public API meets user files, so everything is checked here and every
failure becomes an :class:`~sculpt_cli.errors.InputError` that names the file.
"""

from __future__ import annotations

import gzip
import hashlib
import io
import os
import math
import re
import sys
import tempfile
import zipfile
import zlib
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np
import trimesh

from ..errors import InputError, OutputError, UsageError
from .clean import CleanReport, clean_mesh

#: Extensions sculpt reads (geometry only; textures and materials are ignored).
SUPPORTED_INPUT = (".obj", ".stl", ".ply", ".off", ".glb", ".gltf", ".3mf", ".amf", ".usdz", ".usd", ".usda", ".usdc")

#: Universal Scene Description: Apple's AR and Object Capture scans (USDZ, a zip of a scene),
#: read with Pixar's usd-core package where it is installed (``pip install usd-core``).
_USD = (".usdz", ".usd", ".usda", ".usdc")

#: Archives sculpt opens to read the one mesh inside: a ``.zip`` (how Thingiverse and
#: Printables hand out a model's files) or a gzip-compressed mesh (``part.stl.gz``).
ARCHIVES = (".zip", ".gz")

#: Default limit on input triangles; ``max_faces`` overrides it.
DEFAULT_MAX_FACES = 2_000_000

#: The input name that means standard input (``curl ... | sculpt check -``); its format is
#: told from its bytes, and messages call it :data:`STDIN_LABEL`.
STDIN = "-"
STDIN_LABEL = "<stdin>"


def _is_stdin(path: str | os.PathLike) -> bool:
    return str(path) == STDIN


@dataclass
class LoadedMesh:
    """A cleaned input mesh and what was done to it.

    Attributes:
        path: the file it came from.
        mesh: the cleaned triangle mesh, ``vertices (V, 3) float64``, ``faces (F, 3) int64``.
        sha256: hex digest of the file's bytes (a .gltf's: and of the buffer files it reads).
        raw_vertices: vertex count as read from the file.
        raw_faces: face count as read from the file.
        report: what cleaning changed.
        member: for a zip input, the archive member the mesh was read from.
        units: the length unit the file declares (3MF's ``unit``, glTF's metres), its
            coordinates then converted to millimetres; ``None`` for formats without one,
            whose coordinates are taken as millimetres.
    """

    path: Path
    mesh: trimesh.Trimesh
    sha256: str
    raw_vertices: int
    raw_faces: int
    report: CleanReport
    member: str | None = None
    units: str | None = None

    @property
    def label(self) -> str:
        """How messages name the input: its path, or ``<stdin>``."""
        return STDIN_LABEL if _is_stdin(self.path) else str(self.path)

    def summary(self) -> dict:
        """A JSON-ready description for reports."""
        return {
            "path": str(self.path),
            **({"member": self.member} if self.member else {}),
            **({"units": self.units, "scaled_to_mm": _mm_per(self.units)} if self.units else {}),
            "sha256": self.sha256,
            "vertices_read": self.raw_vertices,
            "faces_read": self.raw_faces,
            "vertices": int(len(self.mesh.vertices)),
            "faces": int(len(self.mesh.faces)),
            "cleaning": self.report.as_dict(),
        }


def _looks_like_text_document(head: bytes) -> bool:
    lowered = head.lstrip().lower()
    return lowered.startswith((b"<!doctype", b"<html", b"<?xml version")) and b"<html" in lowered[:2048]


def _ascii_ply_triangles(data: bytes) -> trimesh.Trimesh | None:
    """An ASCII PLY file of one vertex element and one triangle element, parsed in one pass.

    Range scans are often shared as ASCII PLY (the Stanford repository's files are), and
    trimesh parses those line by line: 3.6 s for the 871k-face dragon, against 0.4 s for
    numpy reading the whole body as one run of numbers. Returns ``None`` (the caller falls
    back to trimesh) for anything else: binary, other elements or face properties, polygons
    other than triangles, or a body that does not hold exactly the declared numbers.
    """
    end = data.find(b"end_header", 0, 65536)
    if end < 0:
        return None
    header = data[:end].decode("ascii", errors="replace").splitlines()
    if not header or header[0].strip() != "ply":
        return None
    elements: list[list] = []
    ascii_format = False
    for line in header[1:]:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format":
            ascii_format = words[1:2] == ["ascii"]
            if not ascii_format:
                return None
        elif words[0] == "element" and len(words) == 3 and words[2].isdigit():
            elements.append([words[1], int(words[2]), []])
        elif words[0] == "property" and elements:
            elements[-1][2].append(words[1:])
        else:
            return None
    elements = [e for e in elements if e[1] > 0 or e[0] in ("vertex", "face")]
    if not ascii_format or [e[0] for e in elements] != ["vertex", "face"]:
        return None
    (_, n_vertices, vertex_props), (_, n_faces, face_props) = elements
    names = [p[-1] for p in vertex_props]
    if any(p[0] == "list" for p in vertex_props) or not {"x", "y", "z"} <= set(names):
        return None
    if len(face_props) != 1 or face_props[0][0] != "list":
        return None
    body = data[data.find(b"\n", end) + 1:]
    import warnings

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # numpy warns when the text ends before the numbers do
            numbers = np.fromstring(body, sep=" ")  # text mode (only binary mode is deprecated)
    except ValueError:  # text that is not all numbers
        return None
    width = len(vertex_props)
    if len(numbers) != n_vertices * width + 4 * n_faces:
        return None
    table = numbers[: n_vertices * width].reshape(n_vertices, width)
    corners = numbers[n_vertices * width:].reshape(n_faces, 4)
    if not (corners[:, 0] == 3).all():
        return None
    faces = corners[:, 1:]
    if not np.array_equal(faces, np.round(faces)):
        return None
    columns = [names.index(axis) for axis in ("x", "y", "z")]
    xyz = table[:, columns]
    if all(vertex_props[c][0] in ("float", "float32") for c in columns):
        xyz = xyz.astype(np.float32).astype(np.float64)  # as a reader of the declared type sees it
    return trimesh.Trimesh(vertices=xyz, faces=faces.astype(np.int64), process=False, validate=False)


def _plyfile_read(data: bytes):
    """A PLY file read with plyfile, once for both of its uses: ``(PlyData, None)``, or
    ``(None, why it looks cut off)`` when plyfile finds it ending before the rows its header
    declares ("element 'face': row 335: ... early end-of-file": 335 whole faces), or
    ``(None, None)`` when it cannot read it for another reason."""
    from plyfile import PlyData

    try:
        return PlyData.read(io.BytesIO(data)), None
    except Exception as exc:  # plyfile raises its own errors, and others
        if "early end-of-file" not in str(exc):
            return None, None
        row = getattr(exc, "row", None)
        element = getattr(exc, "element", None)
        if element is None or row is None:
            return None, "PLY that ends before the data its header declares (a truncated file?)"
        what = {"vertex": "vertices", "face": "faces"}.get(element.name, f"'{element.name}' rows")
        return None, f"PLY declaring {element.count:,} {what} holds {int(row):,} (a truncated file?)"


def _ply_polygons(ply) -> trimesh.Trimesh | None:
    """A PLY file as plyfile read it (:func:`_plyfile_read`), its polygons fanned into
    triangles, or ``None``.

    trimesh's binary PLY reader takes the corner count of the first face for every face, so
    it refuses a file that mixes triangles with quads or pentagons ("PLY is unexpected
    length"), which modelling tools write, and one whose faces come before its vertices
    (the order is the writer's choice). plyfile reads any element order and list lengths.
    ``None`` where the file has no vertex or face element.
    """
    try:
        vertex, face = ply["vertex"], ply["face"]
        xyz = np.column_stack([np.asarray(vertex[axis], dtype=np.float64) for axis in ("x", "y", "z")])
        name = next(p.name for p in face.properties if p.name in ("vertex_indices", "vertex_index"))
        polygons = face[name]
    except Exception:  # plyfile raises its own errors, KeyError, StopIteration, ValueError, ...
        return None
    sizes = np.fromiter((len(p) for p in polygons), dtype=np.int64, count=len(polygons))
    if len(sizes) and sizes.min() < 3:
        return None
    flat = np.concatenate([np.asarray(p, dtype=np.int64) for p in polygons]) if len(sizes) else sizes
    return trimesh.Trimesh(vertices=xyz, faces=_fan_triangles(sizes, flat), process=False, validate=False)


#: The UTF-8 byte-order mark some Windows tools write at the start of text files.
_UTF8_BOM = b"\xef\xbb\xbf"

#: ``bytes.translate`` table that turns every byte over 0x7F into ``?``.
_NON_ASCII_TO_QUESTION = bytes(range(128)) + b"?" * 128


def _is_utf8(data: bytes) -> bool:
    try:
        data.decode("utf-8")
    except UnicodeDecodeError:
        return False
    return True


#: A comment in an OBJ or OFF file: from "#" to the line's end (neither has text fields that
#: could hold a "#").
_COMMENT = re.compile(rb"#[^\r\n]*")


def _text_safe(ext: str, data: bytes) -> bytes:
    """``data`` as trimesh's parsers read it: UTF-16 text re-encoded as UTF-8, a leading
    byte-order mark dropped, lines ended by CR alone (classic Mac OS) ended by LF, tabs in
    OBJ lines made spaces and comments after an OBJ line's data dropped, and non-UTF-8 text
    made readable.

    Exporters write comments, object, group and material names in the user's own encoding
    (``# modèle`` in Latin-1 from a European CAD tool); trimesh then guesses the encoding with
    an optional package and fails without it (``No module named 'charset_normalizer'``) or,
    in a PLY header, fails outright. Only numbers and ASCII keywords carry geometry in these
    formats, so every byte over 0x7F of a text file (or of a PLY header) that is not valid
    UTF-8 becomes ``?``: the same length, the same geometry. Binary STL and PLY bodies are
    left alone.
    """
    binary_stl = ext == ".stl" and _stl_is_binary(data)
    text_format = ext in (".obj", ".off", ".ply", ".stl") and not binary_stl
    if text_format and data[:2] in (b"\xff\xfe", b"\xfe\xff"):  # UTF-16 (Notepad's "Unicode")
        try:
            data = data.decode("utf-16").encode("utf-8")
        except UnicodeDecodeError:
            pass
    if data.startswith(_UTF8_BOM) and text_format:
        data = data[len(_UTF8_BOM):]  # Windows editors' byte-order mark: OBJ lost its first vertex
    if text_format and b"\r" in data and b"\n" not in data and (ext != ".ply" or b"format ascii" in data[:4096]):
        data = data.replace(b"\r", b"\n")  # classic Mac OS line ends: read as one line, "no faces"
    if ext == ".obj" and b"\t" in data:
        data = data.replace(b"\t", b" ")  # tabs separate fields too; trimesh's parser wants spaces
    if ext == ".obj" and data.count(b"#") > data.count(b"\n#") + data.startswith(b"#"):  # a "#" inside a line
        data = _COMMENT.sub(b"", data)  # "v 1 2 3 # corner": trimesh read no such file at all
    if ext == ".off" and b"#" in data:
        # trimesh's comment stripping repeats the text before the first "#": a comment after
        # the data begins ("# faces", "0.5 1 2  # tip") broke the read or shifted it silently
        data = _COMMENT.sub(b"", data)
    if ext in (".obj", ".off") or (ext == ".stl" and not binary_stl and _stl_is_ascii(data)):
        return data if _is_utf8(data) else data.translate(_NON_ASCII_TO_QUESTION)
    if ext == ".ply":
        end = data.find(b"end_header", 0, 65536)
        if end > 0 and not _is_utf8(data[:end]):
            return data[:end].translate(_NON_ASCII_TO_QUESTION) + data[end:]
    return data


def _stl_is_binary(data: bytes, size: int | None = None) -> bool:
    """Whether an STL file's declared triangle count matches its size (the binary form);
    ``data`` may be the file's head when ``size`` gives its length."""
    size = len(data) if size is None else size
    return len(data) >= 84 and 84 + 50 * int.from_bytes(data[80:84], "little") == size


def _stl_is_ascii(data: bytes) -> bool:
    """Whether an STL file's bytes are the ASCII form (binary files may also begin ``solid``:
    the binary form is told by its declared triangle count matching the file's size, or,
    where the count is wrong, by the NUL bytes of its floats, which text never holds)."""
    return not _stl_is_binary(data) and data.lstrip()[:5].lower() == b"solid" and b"\0" not in data[84:4096]


def _ascii_stl_ended(name: str, data: bytes) -> bytes:
    """An ASCII STL whose last solid lacks its closing ``endsolid`` line, closed when it ends
    after a whole facet (some exporters never write the line, and slicers read such files:
    OpenMesh's test cube of 15,048 facets is one), refused naming the cut when it stops
    inside a facet (a truncated download), whose facets before the cut trimesh would read
    as if they were all of it, or nothing where no solid was closed at all."""
    if not _stl_is_ascii(data):
        return data
    tail = data[-4096:].lower()
    if tail.rfind(b"endsolid") > tail.rfind(b"vertex"):
        return data  # closed after its last corner, as nearly every file is: no need to scan it all
    lower = data.lower()
    last_end, last_vertex = lower.rfind(b"endsolid"), lower.rfind(b"vertex")
    if last_end > last_vertex or last_vertex < 0:
        return data  # every corner is followed by an endsolid, or there are none
    last_facet = lower.rfind(b"endfacet")
    if last_facet > last_vertex and not lower[last_facet + len(b"endfacet"):].strip():
        return data + b"\nendsolid\n"
    raise InputError(f"{name}: ASCII STL that stops inside a facet, before its 'endsolid' (a truncated file?)")


def _binary_stl_counted(name: str, data: bytes) -> bytes:
    """A binary STL whose header's triangle count disagrees with its size, made to agree: a
    count of 0 (some exporters never fill it in) becomes the number of whole triangles the
    file holds, and bytes after the counted triangles are dropped. trimesh otherwise took such
    a file for ASCII and failed (``No module named 'charset_normalizer'``). Any other file
    is returned as it is.

    Raises:
        InputError: it holds fewer triangles than it declares (a truncated download).
    """
    if len(data) < 84 or _stl_is_binary(data) or _stl_is_ascii(data):
        return data
    declared, held = int.from_bytes(data[80:84], "little"), (len(data) - 84) // 50
    if declared == 0 and held > 0 and (len(data) - 84) % 50 == 0:
        return data[:80] + held.to_bytes(4, "little") + data[84:]
    if 0 < declared <= held:
        return data[:84 + 50 * declared]
    if declared > held:
        raise InputError(f"{name}: binary STL declaring {declared:,} triangles holds {held:,} "
                         "(a truncated file?)")
    return data


def _glb_cut(data: bytes) -> str | None:
    """Why a GLB is shorter than the length its 12-byte header declares (a download cut off,
    which trimesh reports as "chunk was not expected length"), or ``None``."""
    if len(data) >= 12 and data[:4] == b"glTF":
        declared = int.from_bytes(data[8:12], "little")
        if len(data) < declared:
            return f"GLB declaring {declared:,} bytes holds {len(data):,} (a truncated file?)"
    return None


#: An ASCII OFF file's header: the keyword (with the ST, C and N prefixes of texture coordinates,
#: colours and normals; not 4OFF or nOFF, of other dimensions, nor OFF BINARY), then the
#: ``V F [E]`` count line, on the keyword's line (ModelNet's "OFF216 183 0") or a line of its own.
_OFF_HEADER = re.compile(rb"\s*(?:ST)?C?N?OFF\s*(\d+)[ \t]+(\d+)(?:[ \t]+\d+)?[ \t]*(?:\r?\n|$)")


def _off_header(text: bytes) -> tuple[int, int, int] | None:
    """``(vertices, faces, end of the count line)`` that an ASCII OFF file's ``text``, its
    comments dropped, declares; ``None`` if it is not one."""
    match = _OFF_HEADER.match(text)
    return (int(match.group(1)), int(match.group(2)), match.end()) if match else None


def _off_cut(text: bytes) -> str | None:
    """Where an ASCII OFF file, its comments dropped (as :func:`_text_safe` leaves it), holds
    fewer numbers than its ``V F E`` line needs (3 a vertex, at least 4 a face), for an error
    message; ``None`` if it holds enough (or is not one)."""
    header = _off_header(text)
    if header is None:
        return None
    n_vertices, n_faces, end = header
    numbers = len(text[end:].split())
    if numbers >= 3 * n_vertices + 4 * n_faces:
        return None
    where = "its vertices" if numbers < 3 * n_vertices else "its faces"
    return f"OFF declaring {n_vertices:,} vertices and {n_faces:,} faces ends inside {where} (a truncated file?)"


def _zip_cut(data: bytes) -> bool:
    """Whether ``data`` starts as a zip archive (a .zip or 3MF) but lacks the end record of
    the directory a zip ends with (at most 65,557 bytes from its end): what a download cut
    off loses first."""
    return data[:4] == b"PK\x03\x04" and b"PK\x05\x06" not in data[-65558:]


def _obj_cut(data: bytes) -> str | None:
    """Why an OBJ's last line stops part-way through a vertex or face record ("f 38",
    "v 0.5 1."): a download cut off, which trimesh would read as the part before the cut; or
    ``None``. A cut that falls on a line's end cannot be told from a whole file."""
    tail = data[-256:]
    if not tail or tail.endswith((b"\n", b"\r")):
        return None
    last = tail.splitlines()[-1].split()
    needs = {b"v": 3, b"f": 3, b"vt": 1, b"vn": 3}.get(last[0] if last else b"")
    if needs is None or len(last) - 1 >= needs:
        return None
    return f"OBJ whose last line stops part-way ({b' '.join(last).decode('ascii', 'replace')!r}) (a truncated file?)"


def _cut_before_parsing(ext: str, data: bytes) -> str | None:
    """Why a GLB, OBJ or 3MF file looks cut off, from what is cheap to see before parsing it
    (its declared length, its last line, a zip's closing directory), or ``None``."""
    if ext == ".glb":
        return _glb_cut(data)
    if ext == ".obj":
        return _obj_cut(data)
    if ext in (".3mf", ".usdz") and _zip_cut(data):
        return f"{ext[1:].upper()} (a zip archive) without the directory that ends it (a truncated file?)"
    return None


def _counted_cut(ext: str, data: bytes) -> str | None:
    """Why a PLY or OFF file holds less than its header's counts (:func:`_plyfile_read`,
    :func:`_off_cut`; a full read, so only asked once a parse failed or came out short)."""
    return _plyfile_read(data)[1] if ext == ".ply" else _off_cut(data) if ext == ".off" else None


def _gltf_json(ext: str, data: bytes) -> bytes:
    """The JSON part of a glTF file: all of a .gltf, the first chunk of a .glb (or ``b""``)."""
    if ext == ".gltf":
        return data
    if len(data) >= 20 and data[:4] == b"glTF" and data[16:20] == b"JSON":
        return data[20:20 + int.from_bytes(data[12:16], "little")]
    return b""


#: The glTF extension of Draco-compressed meshes (most web and Sketchfab downloads), decoded
#: by trimesh with the DracoPy package.
_DRACO = b"KHR_draco_mesh_compression"

#: glTF compression extensions trimesh cannot decode (gltfpack's meshopt compression): a file
#: that requires one is refused by name rather than failing inside the parser.
_UNDECODABLE_GLTF = ("EXT_meshopt_compression", "KHR_meshopt_compression")


#: glTF's GPU instancing: one mesh drawn at many places by per-instance translations,
#: rotations and scales, which trimesh does not read (it drew the mesh once, at its node, and
#: dropped every other instance without a word). A GLB using it is rewritten first, each such
#: node given one child node per instance (:func:`_glb_prepared`).
_INSTANCING = "EXT_mesh_gpu_instancing"

#: numpy types of glTF accessor component types, and the component count of each accessor type.
_GLTF_COMPONENTS = {5120: "<i1", 5121: "<u1", 5122: "<i2", 5123: "<u2", 5125: "<u4", 5126: "<f4"}
_GLTF_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


def _view_values(doc: dict, binary: bytes, view: int, offset: int, dtype: np.dtype, width: int,
                 count: int) -> np.ndarray:
    """``(count, width)`` values of ``dtype`` from buffer view ``view`` of a GLB (JSON ``doc``,
    binary chunk ``binary``), ``offset`` bytes in, at the view's stride."""
    view = doc["bufferViews"][view]
    if view.get("buffer", 0) != 0 or "uri" in doc["buffers"][view.get("buffer", 0)]:
        raise ValueError("data outside the file's binary chunk")
    stride = int(view.get("byteStride") or dtype.itemsize * width)
    start = int(view.get("byteOffset", 0)) + int(offset)
    if count < 0 or start < 0 or (count and start + stride * (count - 1) + dtype.itemsize * width > len(binary)):
        raise ValueError("an accessor past the end of the binary chunk")
    return np.ndarray((count, width), dtype=dtype, buffer=binary, offset=start,
                      strides=(stride, dtype.itemsize)).astype(np.float64)


def _glb_accessor(doc: dict, binary: bytes, index: int) -> np.ndarray:
    """``(count, width) float64`` values of accessor ``index`` of a GLB whose JSON is ``doc``
    and binary chunk ``binary`` (a sparse accessor's substitutions made; normalized integers
    mapped to [-1, 1] or [0, 1]). Raises ``ValueError`` where the data is not in the binary
    chunk (another buffer) or not where the accessor says."""
    acc = doc["accessors"][index]
    dtype = np.dtype(_GLTF_COMPONENTS[acc["componentType"]])
    width, count = _GLTF_WIDTH[acc["type"]], int(acc["count"])
    if "bufferView" in acc:
        values = _view_values(doc, binary, acc["bufferView"], acc.get("byteOffset", 0), dtype, width, count)
    elif "sparse" in acc:
        values = np.zeros((count, width))
    else:
        raise ValueError("an accessor with no data")
    if "sparse" in acc:  # these rows replaced by those values
        sparse = acc["sparse"]
        n, ix, vs = int(sparse["count"]), sparse["indices"], sparse["values"]
        rows = _view_values(doc, binary, ix["bufferView"], ix.get("byteOffset", 0),
                            np.dtype(_GLTF_COMPONENTS[ix["componentType"]]), 1, n)[:, 0].astype(np.int64)
        if n and (rows.min() < 0 or rows.max() >= count):
            raise ValueError("a sparse accessor replaces a row it does not have")
        values[rows] = _view_values(doc, binary, vs["bufferView"], vs.get("byteOffset", 0), dtype, width, n)
    if acc.get("normalized") and dtype.kind in "iu":
        top = float(np.iinfo(dtype).max)
        values = np.maximum(values / top, -1.0)
    return values


def _instance_matrices(t: np.ndarray, q: np.ndarray, s: np.ndarray) -> np.ndarray:
    """``(N, 4, 4)`` matrices ``T R S`` of translations ``t (N, 3)``, unit quaternions ``q (N,
    4)`` (x, y, z, w, glTF's order) and scales ``s (N, 3)``."""
    x, y, z, w = (q / np.maximum(np.linalg.norm(q, axis=1, keepdims=True), 1e-300)).T
    r = np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], axis=1),
                  np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], axis=1),
                  np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=1)], axis=1)
    m = np.tile(np.eye(4), (len(t), 1, 1))
    m[:, :3, :3] = r * s[:, None, :]
    m[:, :3, 3] = t
    return m


def _mesh_triangles(doc: dict, mesh: int) -> int:
    """About how many triangles mesh ``mesh`` of a glTF document holds (for the face limit)."""
    total = 0
    for prim in doc["meshes"][mesh].get("primitives", []):
        index = prim.get("indices", prim.get("attributes", {}).get("POSITION"))
        count = int(doc["accessors"][index]["count"]) if index is not None else 0
        total += count // 3 if prim.get("mode", 4) == 4 else max(count - 2, 0)
    return total


def _gltf_doc(head: bytes) -> dict:
    """The parsed JSON ``head`` of a glTF file, ``{}`` where it does not parse (the file's
    reader then says what is wrong with it)."""
    import json

    try:
        doc = json.loads(head.decode("utf-8", "replace"))
    except ValueError:
        return {}
    return doc if isinstance(doc, dict) else {}


def _instanced_nodes(doc: dict) -> list[tuple[int, dict]]:
    """``(index, node)`` of the nodes of a glTF document drawing their mesh by GPU instancing."""
    nodes = doc.get("nodes", [])
    return [(i, n) for i, n in enumerate(nodes if isinstance(nodes, list) else [])
            if isinstance(n, dict) and "mesh" in n and _INSTANCING in (n.get("extensions") or {})]


def _misread_positions(doc: dict) -> list[int]:
    """The accessors of a glTF document's vertex positions that trimesh misreads: stored as
    normalized integers (``KHR_mesh_quantization``), which it reads as the raw integers (a
    position of 0.5 m stored as 16,384 of 32,767 came out 16,384 m), or sparse (some rows
    replaced by others, as glTF-Transform's ``sparse`` writes them), which it reads without
    the replacements (or as zeros)."""
    found = set()
    accessors = doc.get("accessors", [])
    for mesh in doc.get("meshes", []):
        for prim in mesh.get("primitives", []) if isinstance(mesh, dict) else []:
            index = (prim.get("attributes") or {}).get("POSITION") if isinstance(prim, dict) else None
            if isinstance(index, int) and 0 <= index < len(accessors):
                acc = accessors[index]
                if (acc.get("normalized") and acc.get("componentType") != 5126 and "bufferView" in acc) \
                        or "sparse" in acc:
                    found.add(index)
    return sorted(found)


def _fan_primitives(doc: dict) -> list[dict]:
    """The primitives of a glTF document drawn as triangle fans (mode 6), which trimesh reads as
    no triangles at all."""
    return [prim for mesh in doc.get("meshes", []) if isinstance(mesh, dict)
            for prim in mesh.get("primitives", []) if isinstance(prim, dict) and prim.get("mode") == 6]


def _skinned_nodes(doc: dict) -> list[tuple[int, dict]]:
    """``(index, node)`` of the nodes of a glTF document drawing their mesh with a skin."""
    nodes, skins = doc.get("nodes", []), doc.get("skins", [])
    if not isinstance(nodes, list) or not isinstance(skins, list):
        return []
    return [(i, n) for i, n in enumerate(nodes) if isinstance(n, dict) and isinstance(n.get("mesh"), int)
            and isinstance(n.get("skin"), int) and 0 <= n["skin"] < len(skins)]


def _node_worlds(doc: dict) -> np.ndarray:
    """``(K, 4, 4)`` the world matrix of each of a glTF document's ``K`` nodes (its own matrix,
    or translation, rotation and scale, under every ancestor's). Raises ``ValueError`` where the
    hierarchy is not a forest (a node with two parents, a cycle)."""
    nodes = doc["nodes"]
    local = np.empty((len(nodes), 4, 4))
    parent = np.full(len(nodes), -1)
    for i, node in enumerate(nodes):
        if "matrix" in node:
            local[i] = np.asarray(node["matrix"], dtype=np.float64).reshape(4, 4).T  # column-major
        else:
            local[i] = _instance_matrices(np.asarray([node.get("translation", [0.0, 0.0, 0.0])], np.float64),
                                          np.asarray([node.get("rotation", [0.0, 0.0, 0.0, 1.0])], np.float64),
                                          np.asarray([node.get("scale", [1.0, 1.0, 1.0])], np.float64))[0]
        for child in node.get("children", []):
            if parent[child] != -1 or child == i:
                raise ValueError(f"node {child} has more than one parent")
            parent[child] = i
    world = np.full((len(nodes), 4, 4), np.nan)
    for i in range(len(nodes)):
        chain = [i]
        while parent[chain[-1]] != -1 and np.isnan(world[chain[-1], 3, 3]):
            chain.append(parent[chain[-1]])
            if len(chain) > len(nodes):
                raise ValueError("the node hierarchy has a cycle")
        for k in reversed(chain):
            if np.isnan(world[k, 3, 3]):
                world[k] = local[k] if parent[k] == -1 else world[parent[k]] @ local[k]
    return world


def _skin_positions(doc: dict, binary: bytes, node: dict, prim: dict, world: np.ndarray,
                    own: np.ndarray) -> tuple[np.ndarray, bool]:
    """``(V, 3) float32`` the vertex positions of a skinned node's primitive ``prim`` as the file
    poses them: each vertex moved by its joints' world matrices times their inverse bind matrices,
    blended by its weights (linear blend skinning at the nodes' own transforms, as a glTF viewer
    shows the model); and whether that is elsewhere than trimesh puts them: under ``own``, the
    node's world matrix (``world`` is every node's). A vertex with no weight keeps ``own``."""
    skin = doc["skins"][node["skin"]]
    joints = [int(j) for j in skin["joints"]]
    attributes = prim["attributes"]
    position = _glb_accessor(doc, binary, attributes["POSITION"])
    mats = world[joints]
    if "inverseBindMatrices" in skin:
        inverse = _glb_accessor(doc, binary, skin["inverseBindMatrices"])
        if inverse.shape != (len(joints), 16):
            raise ValueError("inverse bind matrices do not match the joints")
        mats = mats @ inverse.reshape(-1, 4, 4).transpose(0, 2, 1)  # column-major
    mats = mats[:, :3, :]  # (J, 3, 4): the bottom rows are (0, 0, 0, 1)
    blend = np.zeros((len(position), 3, 4))
    total = np.zeros(len(position))
    for k in range(4):  # JOINTS_0 / WEIGHTS_0, JOINTS_1 / WEIGHTS_1, ...
        if f"JOINTS_{k}" not in attributes or f"WEIGHTS_{k}" not in attributes:
            break
        index = _glb_accessor(doc, binary, attributes[f"JOINTS_{k}"]).astype(np.int64)
        weight = _glb_accessor(doc, binary, attributes[f"WEIGHTS_{k}"])
        if index.shape != (len(position), 4) or weight.shape != (len(position), 4):
            raise ValueError("joints or weights do not match the vertices")
        if index.min(initial=0) < 0 or index.max(initial=0) >= len(joints):
            raise ValueError("a vertex names a joint the skin does not have")
        weight = np.where(np.isfinite(weight), np.maximum(weight, 0.0), 0.0)
        for c in range(4):  # one influence at a time: (V, 3, 4) temporaries, not (V, 4, 3, 4)
            blend += weight[:, c, None, None] * mats[index[:, c]]
        total += weight.sum(axis=1)
    loose = total <= 1e-12
    blend[loose] = own[:3]
    blend[~loose] /= total[~loose, None, None]  # weights that do not sum to one, scaled to
    posed = np.einsum("vij,vj->vi", blend[:, :3, :3], position) + blend[:, :3, 3]
    rigid = position @ own[:3, :3].T + own[:3, 3]
    if not np.all(np.isfinite(posed)):
        raise ValueError("the skinned positions are not finite")
    extent = float(np.ptp(rigid, axis=0).max(initial=0.0)) if len(rigid) else 0.0
    moved = len(posed) > 0 and np.abs(posed - rigid).max() > 1e-6 * max(extent, 1e-12)
    return posed.astype("<f4"), bool(moved)


def _pose_skins(doc: dict, binary: bytes, skinned: list[tuple[int, dict]]) -> list[tuple[dict, np.ndarray]]:
    """In a GLB's JSON ``doc`` (binary chunk ``binary``), move each of the skinned nodes
    ``skinned`` whose skin poses its mesh elsewhere than its node places it out of the node
    hierarchy: a new root node, in every scene that drew the node, draws a copy of its mesh whose
    positions are the posed ones (glTF: a skinned mesh's node transform is ignored, its joints
    place it). Returns ``(primitive, (V, 3) float32 positions)`` for the caller to store. A skin
    whose data cannot be read leaves its node as trimesh places it."""
    try:
        with np.errstate(all="ignore"):  # a file's overflowing matrices end as not finite, below
            world = _node_worlds(doc)
    except (ValueError, KeyError, IndexError, TypeError):
        return []
    posed_all = []
    for index, node in skinned:
        try:
            mesh = doc["meshes"][node["mesh"]]
            with np.errstate(all="ignore"):
                posed = [_skin_positions(doc, binary, node, prim, world, world[index])
                         for prim in mesh["primitives"]]
        except (ValueError, KeyError, IndexError, TypeError):
            continue
        if not any(moved for _, moved in posed):
            continue
        copy = {k: v for k, v in mesh.items() if k != "primitives"}
        copy["primitives"] = [{**prim, "attributes": dict(prim["attributes"])} for prim in mesh["primitives"]]
        posed_all += [(prim, p) for prim, (p, _) in zip(copy["primitives"], posed)]
        doc["meshes"].append(copy)
        doc["nodes"].append({"mesh": len(doc["meshes"]) - 1, "name": f"{node.get('name', index)} (posed)"})
        for scene in doc.get("scenes", []):
            if _reaches(doc["nodes"], scene.get("nodes", []), index):
                scene["nodes"] = list(scene["nodes"]) + [len(doc["nodes"]) - 1]
        del node["mesh"], node["skin"]
    return posed_all


def _reaches(nodes: list, roots: list, target: int) -> bool:
    """Whether node ``target`` is one of ``roots`` or below one of them."""
    seen, todo = set(), list(roots)
    while todo:
        i = todo.pop()
        if i == target:
            return True
        if i not in seen:
            seen.add(i)
            todo.extend(nodes[i].get("children", []))
    return False


def _morphed_nodes(doc: dict) -> list[tuple[dict, list[float]]]:
    """``(node, weights)`` of the nodes of a glTF document drawing a mesh with morph targets at
    weights not all zero (the node's own, else the mesh's defaults), which trimesh ignores."""
    nodes, meshes = doc.get("nodes", []), doc.get("meshes", [])
    if not isinstance(nodes, list) or not isinstance(meshes, list):
        return []
    found = []
    for node in nodes:
        mesh = meshes[node["mesh"]] if isinstance(node, dict) and isinstance(node.get("mesh"), int) \
            and 0 <= node["mesh"] < len(meshes) and isinstance(meshes[node["mesh"]], dict) else None
        weights = (node.get("weights") or mesh.get("weights")) if mesh is not None else None
        if isinstance(weights, list) and any(isinstance(w, (int, float)) and w for w in weights) \
                and any(isinstance(p, dict) and p.get("targets") for p in mesh.get("primitives", [])):
            found.append((node, weights))
    return found


def _morphed(doc: dict, binary: bytes, prim: dict, weights: list) -> np.ndarray:
    """``(V, 3) float32`` primitive ``prim``'s positions moved by its morph targets at
    ``weights``: ``base + sum_i w_i target_i``."""
    base = _glb_accessor(doc, binary, prim["attributes"]["POSITION"])
    for w, target in zip(weights, prim.get("targets") or []):
        if "POSITION" in target and float(w):
            delta = _glb_accessor(doc, binary, target["POSITION"])
            if delta.shape != base.shape:
                raise ValueError("a morph target that does not match its vertices")
            base = base + float(w) * delta
    if not np.all(np.isfinite(base)):
        raise ValueError("morphed positions that are not finite")
    return base.astype("<f4")


def _undraco_skinned(doc: dict, binary: bytearray, skinned: list[tuple[int, dict]], add) -> None:
    """Decode the Draco-compressed primitives (:data:`_DRACO`) of the ``skinned`` nodes' meshes
    with DracoPy and store their positions, joints, weights and triangles as plain accessors
    (``add(values)``: a buffer view of them, its index), dropping the extension there, so that
    the skin can pose them (trimesh decodes the rest itself). A primitive that cannot be
    decoded is left compressed: its mesh is then read in its bind pose."""
    name = _DRACO.decode()
    for _, node in skinned:
        for prim in doc["meshes"][node["mesh"]].get("primitives", []):
            ext = (prim.get("extensions") or {}).get(name) if isinstance(prim, dict) else None
            if not isinstance(ext, dict):
                continue
            try:
                import DracoPy

                view = doc["bufferViews"][ext["bufferView"]]
                start = int(view.get("byteOffset", 0))
                decoded = DracoPy.decode(bytes(binary[start:start + int(view["byteLength"])]))
                columns = {}
                for key, uid in ext["attributes"].items():
                    if key == "POSITION" or key.startswith(("JOINTS_", "WEIGHTS_")):
                        data = np.asarray(decoded.get_attribute_by_unique_id(uid)["data"])
                        acc = doc["accessors"][prim["attributes"][key]]
                        if key.startswith("WEIGHTS_") and acc.get("normalized") and data.dtype.kind in "iu":
                            data = data / float(np.iinfo(data.dtype).max)
                        columns[key] = data.astype("<u2" if key.startswith("JOINTS_") else "<f4")
                faces = np.asarray(decoded.faces, dtype="<u4").reshape(-1)
            except Exception:  # DracoPy missing, or data it cannot decode: left to trimesh
                continue
            for key, data in columns.items():
                kind = {"POSITION": (5126, "VEC3"), "JOINTS": (5123, "VEC4"), "WEIGHTS": (5126, "VEC4")}[key.split("_")[0]]
                doc["accessors"].append({"bufferView": add(data), "componentType": kind[0], "type": kind[1],
                                         "count": len(data)})
                prim["attributes"][key] = len(doc["accessors"]) - 1
            doc["accessors"].append({"bufferView": add(faces), "componentType": 5125, "type": "SCALAR",
                                     "count": int(faces.size)})
            prim["indices"] = len(doc["accessors"]) - 1
            del prim["extensions"][name]


def _apply_morphs(doc: dict, binary: bytes, morphed: list[tuple[dict, list[float]]], add) -> bool:
    """Point each of the ``morphed`` nodes of a GLB's JSON ``doc`` (binary chunk ``binary``) at
    a copy of its mesh whose positions are the morphed ones, ``base + sum_i w_i target_i``, as a
    viewer draws them; ``add((V, 3) float32)`` stores positions and returns their accessor.
    Returns whether any node changed; a mesh whose targets cannot be read is left as it is."""
    copies: dict = {}
    for node, weights in morphed:
        key = (node["mesh"], repr(weights))
        if key not in copies:
            mesh = doc["meshes"][node["mesh"]]
            try:
                with np.errstate(all="ignore"):  # overflowing weights end as not finite, below
                    moved = [_morphed(doc, binary, prim, weights) for prim in mesh["primitives"]]
            except (ValueError, KeyError, IndexError, TypeError):
                copies[key] = None
                continue
            copy = {k: v for k, v in mesh.items() if k != "primitives"}
            copy["primitives"] = [{**prim, "attributes": {**prim["attributes"], "POSITION": add(p)}}
                                  for prim, p in zip(mesh["primitives"], moved)]
            doc["meshes"].append(copy)
            copies[key] = len(doc["meshes"]) - 1
        if copies[key] is not None:
            node["mesh"] = copies[key]
    return any(v is not None for v in copies.values())


def _glb_prepared(path: str, data: bytes, head: bytes, doc: dict, max_faces: int) -> bytes:
    """``data``, a GLB whose JSON chunk is ``head``, parsed as ``doc`` (changed in place),
    rewritten where trimesh would misread it, else ``data`` itself:

    - every node drawn by GPU instancing (:data:`_INSTANCING`) gets one child node per
      instance, each holding the node's mesh under the instance's matrix, and the extension
      is dropped;
    - vertex positions stored as normalized integers or sparse (:func:`_misread_positions`)
      are appended to the binary chunk as plain floats, and their accessors pointed there;
    - triangle fans (:func:`_fan_primitives`) get indices of the same triangles as a list,
      appended there too;
    - a mesh drawn with morph targets at weights not all zero is drawn morphed
      (:func:`_apply_morphs`);
    - a skinned mesh is posed as its skin poses it, at the root (:func:`_pose_skins`), where
      that is not where its node places it, as trimesh would (its Draco-compressed primitives
      decoded first, :func:`_undraco_skinned`).

    Raises ``InputError`` where the instances would hold more than ``max_faces`` triangles or
    the data the first three need cannot be read (morphs and skins that cannot be read are
    left as trimesh reads them)."""
    import json

    drawn, dense, fans = _instanced_nodes(doc), _misread_positions(doc), _fan_primitives(doc)
    morphed, skinned = _morphed_nodes(doc), _skinned_nodes(doc)
    if not drawn and not dense and not fans and not morphed and not skinned:
        return data
    rest = data[20 + len(head):]
    has_binary = len(rest) >= 8 and rest[4:8] == b"BIN\0"
    binary = bytearray(rest[8:8 + int.from_bytes(rest[:4], "little")] if has_binary else b"")
    after = rest[8 + len(binary):] if has_binary else rest  # any chunks after the binary one
    try:
        _expand_instances(path, doc, binary, drawn, max_faces)
        floats = [_glb_accessor(doc, binary, i).astype("<f4") for i in dense]
        fan_corners = [_fan_corners(doc, binary, prim) for prim in fans]
    except (ValueError, KeyError, IndexError, TypeError) as exc:
        what = "GPU-instanced meshes" if drawn else "vertex positions" if dense else "triangle fans"
        raise InputError(f"{path}: its {what} cannot be read ({exc}); re-export it without them") from exc

    def append(values: np.ndarray) -> int:
        """A buffer view of ``values`` at the binary chunk's end, 4-byte aligned: its index."""
        binary.extend(b"\0" * (-len(binary) % 4))
        doc["bufferViews"].append({"buffer": 0, "byteOffset": len(binary), "byteLength": values.nbytes})
        binary.extend(values.tobytes())
        return len(doc["bufferViews"]) - 1

    def add_positions(values: np.ndarray) -> int:
        """A new accessor of ``(V, 3) float32`` positions ``values``: its index."""
        doc["accessors"].append({"bufferView": append(values), "componentType": 5126, "type": "VEC3",
                                 "count": len(values), **({"min": values.min(axis=0).tolist(),
                                                           "max": values.max(axis=0).tolist()} if len(values) else {})})
        return len(doc["accessors"]) - 1

    for index, values in zip(dense, floats):
        acc = doc["accessors"][index]
        acc.update(bufferView=append(values), byteOffset=0, componentType=5126)
        acc.pop("normalized", None)
        acc.pop("sparse", None)
        if len(values):
            acc.update(min=values.min(axis=0).tolist(), max=values.max(axis=0).tolist())
    for prim, corners in zip(fans, fan_corners):
        doc["accessors"].append({"bufferView": append(corners), "componentType": 5125, "type": "SCALAR",
                                 "count": int(corners.size)})
        prim.update(indices=len(doc["accessors"]) - 1, mode=4)
    changed = bool(drawn or dense or fans)
    if skinned and _DRACO.decode() in json.dumps(doc.get("extensionsUsed", [])):
        views = len(doc["bufferViews"])
        _undraco_skinned(doc, binary, skinned, append)
        changed = changed or len(doc["bufferViews"]) > views
    changed = (_apply_morphs(doc, binary, morphed, add_positions) if morphed else False) or changed
    for prim, values in _pose_skins(doc, binary, skinned) if skinned else []:  # after the morphs
        prim["attributes"]["POSITION"] = add_positions(values)
        changed = True
    if not changed:
        return data
    if len(binary) or has_binary:
        if not doc.get("buffers"):
            doc["buffers"] = [{}]
        doc["buffers"][0]["byteLength"] = len(binary)
    head = json.dumps(doc).encode("utf-8")
    head += b" " * (-len(head) % 4)
    body = len(head).to_bytes(4, "little") + b"JSON" + head
    if len(binary) or has_binary:
        binary.extend(b"\0" * (-len(binary) % 4))
        body += len(binary).to_bytes(4, "little") + b"BIN\0" + bytes(binary)
    body += after
    return b"glTF" + data[4:8] + (12 + len(body)).to_bytes(4, "little") + body


def _misread_gltf(doc: dict) -> bool:
    """Whether a glTF document uses what trimesh misreads and :func:`_glb_prepared` rewrites."""
    return bool(_instanced_nodes(doc) or _misread_positions(doc) or _fan_primitives(doc)
                or _morphed_nodes(doc) or _skinned_nodes(doc))


def _gltf_as_glb(doc: dict, resolver) -> bytes:
    """A .gltf's JSON ``doc`` and its buffers (``data:`` URIs, or files its ``resolver`` reads:
    beside it, or in its zip) packed into one GLB, so that :func:`_glb_prepared` can rewrite
    it as it does a .glb. Raises ``FileNotFoundError`` naming a buffer file that is not there."""
    import base64
    import json

    binary = bytearray()
    starts = []
    for buffer in doc.get("buffers", []):
        uri = buffer.get("uri")
        if uri is None:
            body = b""
        elif uri.startswith("data:") and "base64," in uri:
            body = base64.b64decode(uri[uri.index("base64,") + 7:])
        else:
            try:
                body = resolver[uri] if resolver is not None else None
            except (KeyError, OSError, ValueError) as exc:
                raise FileNotFoundError(uri) from exc
            if body is None:
                raise FileNotFoundError(uri)
        binary.extend(b"\0" * (-len(binary) % 16))  # every view keeps its alignment
        starts.append(len(binary))
        binary.extend(body)
    for view in doc.get("bufferViews", []):
        view["byteOffset"] = int(view.get("byteOffset", 0)) + starts[view.get("buffer", 0)]
        view["buffer"] = 0
    doc["buffers"] = [{"byteLength": len(binary)}]
    head = json.dumps(doc).encode("utf-8")
    head += b" " * (-len(head) % 4)
    binary.extend(b"\0" * (-len(binary) % 4))
    body = len(head).to_bytes(4, "little") + b"JSON" + head + len(binary).to_bytes(4, "little") + b"BIN\0"
    return b"glTF" + (2).to_bytes(4, "little") + (12 + len(body) + len(binary)).to_bytes(4, "little") \
        + body + bytes(binary)


def _fan_corners(doc: dict, binary: bytes, prim: dict) -> np.ndarray:
    """``(3 (n - 2),) uint32`` the corners of a triangle fan primitive's triangles as a list:
    ``(v0, v1, v2), (v0, v2, v3), ...`` of its ``n`` indices (or its vertices in order)."""
    if "indices" in prim:
        order = _glb_accessor(doc, binary, prim["indices"])[:, 0].astype(np.int64)
    else:
        order = np.arange(int(doc["accessors"][prim["attributes"]["POSITION"]]["count"]))
    if len(order) < 3:
        return np.empty(0, dtype="<u4")
    k = np.arange(1, len(order) - 1)
    return np.stack([np.full(len(k), order[0]), order[k], order[k + 1]], axis=1).reshape(-1).astype("<u4")


def _expand_instances(path: str, doc: dict, binary: bytes, drawn: list[tuple[int, dict]], max_faces: int) -> None:
    """In a GLB's JSON ``doc`` (binary chunk ``binary``), give each of the GPU-instanced nodes
    ``drawn`` one child node per instance and drop the extension (see :func:`_glb_prepared`)."""
    nodes = doc.get("nodes", [])
    triangles = 0
    for _, node in drawn:
        attributes = node["extensions"][_INSTANCING].get("attributes", {})
        found = {k: _glb_accessor(doc, binary, attributes[k]) for k in ("TRANSLATION", "ROTATION", "SCALE")
                 if k in attributes}
        count = min((len(v) for v in found.values()), default=0)
        triangles += count * _mesh_triangles(doc, node["mesh"])
        if triangles > max_faces:
            raise InputError(f"{path}: its GPU-instanced meshes ({_INSTANCING}) hold over {max_faces:,} faces, "
                             "the limit; simplify it first or raise --max-faces")
        t = found.get("TRANSLATION", np.zeros((count, 3)))[:count]
        q = found.get("ROTATION", np.tile([0.0, 0.0, 0.0, 1.0], (count, 1)))[:count]
        s = found.get("SCALE", np.ones((count, 3)))[:count]
        children = []
        for m in _instance_matrices(t, q, s):
            children.append(len(nodes))
            nodes.append({"mesh": node["mesh"], "matrix": m.T.reshape(-1).tolist()})  # glTF: column-major
        node["children"] = list(node.get("children", [])) + children
        del node["mesh"], node["extensions"][_INSTANCING]
        if not node["extensions"]:
            del node["extensions"]
    if drawn:
        for key in ("extensionsUsed", "extensionsRequired"):
            if key in doc:
                doc[key] = [e for e in doc[key] if e != _INSTANCING]


def _gltf_required(doc: dict) -> list[str]:
    """The ``extensionsRequired`` of a glTF file's parsed JSON ``doc`` (empty if none, or if the
    JSON was unreadable: the parser then reports the file)."""
    required = doc.get("extensionsRequired", [])
    return [str(x) for x in required] if isinstance(required, list) else []


def _content_format(data: bytes, size: int | None = None) -> str | None:
    """What a file's bytes say it is, where they say it unambiguously (a magic number, or a
    binary STL's size matching its declared triangle count), as a description; else ``None``.
    ``data`` may be the file's head when ``size`` gives its length."""
    if data[:4] == b"glTF":
        return "a GLB (binary glTF) file"
    if data[:3] == b"ply" and data[3:4] in (b"\n", b"\r"):
        return "a PLY file"
    if data[:4] == b"PK\x03\x04":
        return "a 3MF file" if b"3D/3dmodel.model" in data else "a zip archive"
    if data[:8] == b"PXR-USDC":
        return "a USD scene"
    if data.lstrip()[:5] == b"#usda":
        return "a USD text scene"
    if data[:2] == b"\x1f\x8b":
        return "a gzip-compressed file"
    if _stl_is_binary(data, size):
        return "a binary STL file"
    if data.lstrip()[:5].lower() == b"solid" and b"facet" in data[:4096].lower():
        return "an ASCII STL file"
    head = data[:4096]
    if b"\0" not in head:
        if re.match(rb"\s*(<\?xml[^>]*>\s*)?(<!--.*?-->\s*)*<amf\b", head, re.S):
            return "an AMF file"
        if re.match(rb"\s*(#[^\n]*\n\s*)*[CN]?OFF(\b|(?=\d))", head):  # ModelNet writes "OFF216 183 0"
            return "an OFF file"
        if re.search(rb"^v[ \t]+[-+.\d]", head, re.M) and not re.search(rb"^(ply|solid)\b", head.lstrip()):
            return "an OBJ file"
    return None


#: The extension each description of :func:`_content_format` belongs to.
_EXTENSION_OF = {"a GLB (binary glTF) file": ".glb", "a PLY file": ".ply", "a 3MF file": ".3mf",
                 "a zip archive": ".zip", "a gzip-compressed file": ".gz", "a binary STL file": ".stl",
                 "an ASCII STL file": ".stl", "an OBJ file": ".obj", "an OFF file": ".off",
                 "an AMF file": ".amf", "a USD scene": ".usdc", "a USD text scene": ".usda"}


def _fits(found: str, ext: str) -> bool:
    """Whether bytes described as ``found`` may carry the extension ``ext`` (a 3MF is a zip
    whose model part need not be named as :func:`_content_format` looks for)."""
    return _EXTENSION_OF[found] == ext or (ext in (".3mf", ".usdz") and found == "a zip archive") \
        or (ext in _USD and found in ("a USD scene", "a USD text scene"))


def _format_from_bytes(data: bytes) -> str | None:
    """The extension whose format ``data`` plainly is (a zip holding a 3MF model part:
    ``.3mf``), for an input whose name does not say: standard input, ``part.stl.1``."""
    found = _content_format(data)
    if found is None:
        return None
    if found == "a zip archive":
        try:
            names = zipfile.ZipFile(io.BytesIO(data)).namelist()
        except (zipfile.BadZipFile, OSError, ValueError):
            return ".zip"  # reported as an unreadable archive by the unpacking
        if names and names[0].lower().endswith((".usdc", ".usda")):  # a USDZ: its scene comes first
            return ".usdz"
        return ".3mf" if any(n.lower() == "3d/3dmodel.model" for n in names) else ".zip"
    return _EXTENSION_OF[found]


def _input_format(path: Path, label: str, data: bytes) -> str:
    """The extension to read an input as: its name's, or, where its name has none sculpt
    reads, what its bytes are."""
    ext = path.suffix.lower()
    if ext == ".amf" and data[:4] == b"PK\x03\x04":  # AMF allows its XML zipped
        return ".zip"
    if not _is_stdin(path) and ext in SUPPORTED_INPUT + ARCHIVES:
        return ext
    found = _format_from_bytes(data)
    if found is None:
        raise InputError(f"{label}: cannot tell its mesh format from its bytes; give it one of the "
                         f"extensions {', '.join(SUPPORTED_INPUT)}")
    return found


def _refuse_other_format(path: str, ext: str, data: bytes) -> None:
    """Refuse a file whose bytes are plainly another format than its name says (an STL saved as
    ``.obj`` otherwise read as "no faces"), naming what it is and the name to give it."""
    found = _content_format(data)
    if found is None or _fits(found, ext):
        return
    new = Path(path).with_suffix(_EXTENSION_OF[found]).name if Path(path).suffix.lower() == ext else None
    hint = f"; rename it to {new}" if new else ""
    article = "an" if ext in (".obj", ".stl", ".off", ".amf") else "a"
    raise InputError(f"{path}: is {found}, not {article} {ext[1:].upper()} as its name says{hint}")


def _inner_extension(path: Path) -> str:
    """The mesh format of an input path: its extension, or for ``name.stl.gz`` the ``.stl``."""
    ext = path.suffix.lower()
    return Path(path.stem).suffix.lower() if ext == ".gz" else ext


def is_mesh_input(path: str | os.PathLike) -> bool:
    """Whether a file's name is one sculpt reads (a mesh, a .zip, or a gzip-compressed mesh),
    for picking the meshes out of a folder."""
    path = Path(path)
    return _inner_extension(path) in SUPPORTED_INPUT or path.suffix.lower() == ".zip"


def folder_meshes(folder: str | os.PathLike) -> list[Path]:
    """The mesh files in ``folder`` (by :func:`is_mesh_input`), sorted by name, not recursing."""
    return sorted(p for p in Path(folder).iterdir() if p.is_file() and is_mesh_input(p))


def mesh_files(inputs) -> list[Path]:
    """The mesh files ``inputs`` name: a file as it is, a folder its mesh files (by
    :func:`is_mesh_input`, sorted, not recursing).

    Raises:
        InputError: a folder holds no mesh file.
    """
    files: list[Path] = []
    for item in map(Path, inputs):
        if item.is_dir() and not _is_stdin(item):
            found = folder_meshes(item)
            if not found:
                raise InputError(f"{item}: no mesh files in this folder")
            files += found
        else:
            files.append(item)
    return files


def mesh_stem(path: str | os.PathLike) -> str:
    """An input's name without its mesh and archive extensions (``part.stl.gz`` -> ``part``),
    for naming what is made from it."""
    if _is_stdin(path):
        return "stdin"
    path = Path(path)
    return Path(path.stem).stem if path.suffix.lower() == ".gz" else path.stem


class _RecordingResolver(trimesh.resolvers.FilePathResolver):
    """Reads the files a .gltf refers to from beside it, and keeps what it read (so the
    input's digest covers its buffers, where a .gltf keeps its geometry)."""

    def __init__(self, folder: str):
        super().__init__(folder)
        self.read: dict[str, bytes] = {}

    def get(self, name):
        data = super().get(name)
        self.read[str(name)] = data
        return data


def _beside(path: Path, ext: str):
    """A resolver for the buffer files of a .gltf (which lie beside it), else ``None``."""
    return _RecordingResolver(str(path.resolve().parent)) if ext == ".gltf" else None


def _unpack(path: Path, label: str, ext: str, data: bytes,
            max_bytes: int) -> tuple[str, str, bytes, object, str | None]:
    """The mesh inside an archive input, or the input itself: ``data``, read as ``ext``
    (see :func:`_input_format`), from ``path`` (called ``label`` in messages).

    Returns ``(name for messages, mesh extension, mesh bytes, gltf resolver, zip member)``. A zip must
    hold exactly one mesh file (macOS's ``__MACOSX`` copies are not counted); no member is
    decompressed beyond ``max_bytes``, so a zip bomb is refused, not unpacked.
    """
    stdin = _is_stdin(path)
    if ext == ".gz":
        try:
            with gzip.GzipFile(fileobj=io.BytesIO(data)) as fh:
                out = fh.read(max_bytes + 1)
        except EOFError as exc:  # "Compressed file ended before the end-of-stream marker was reached"
            raise InputError(f"{label}: gzip file that ends before its end-of-stream marker (a truncated "
                             "file?)") from exc
        except (OSError, zlib.error) as exc:
            raise InputError(f"{label}: not a readable gzip file ({exc})") from exc
        if len(out) > max_bytes:
            raise InputError(f"{label}: unpacks to over {max_bytes / 1e6:,.0f} MB, too large for the face limit; "
                             "simplify it first or raise --max-faces")
        inner = _inner_extension(path) if path.suffix.lower() == ".gz" and not stdin else ""
        if inner not in SUPPORTED_INPUT:
            inner = _format_from_bytes(out) or ""
            if inner not in SUPPORTED_INPUT:
                raise InputError(f"{label}: a gzip file, but not of a mesh: its contents are none of "
                                 f"{', '.join(SUPPORTED_INPUT)}")
        return label, inner, out, None if stdin else _beside(path, inner), None
    if ext != ".zip":
        return label, ext, data, None if stdin else _beside(path, ext), None
    try:
        archive = zipfile.ZipFile(io.BytesIO(data))
        infos = [i for i in archive.infolist() if not i.is_dir()]
    except (zipfile.BadZipFile, OSError, ValueError) as exc:
        if _zip_cut(data):
            raise InputError(f"{label}: zip archive without the directory that ends it (a truncated "
                             "file?)") from exc
        raise InputError(f"{label}: not a readable zip archive ({exc})") from exc
    meshes = [i for i in infos if Path(i.filename).suffix.lower() in SUPPORTED_INPUT
              and not i.filename.startswith("__MACOSX/") and not Path(i.filename).name.startswith("._")]
    if not meshes:  # a download of the CAD model alone is named as such
        for i in infos:
            other = _other_kind(Path(i.filename).suffix.lower(), b"")
            if other:
                raise InputError(f"{label} ({i.filename}): {other}")
    if len(meshes) != 1:
        names = ", ".join(i.filename for i in meshes[:4]) + (", ..." if len(meshes) > 4 else "")
        raise InputError(f"{label}: holds {len(meshes)} mesh files ({names}); extract the one to use"
                         if meshes else f"{label}: holds no mesh file ({', '.join(SUPPORTED_INPUT)})")
    info = meshes[0]
    name, inner = f"{label} ({info.filename})", Path(info.filename).suffix.lower()
    if info.file_size > max_bytes:
        raise InputError(f"{name}: {info.file_size / 1e6:,.0f} MB unpacked is too large for the face limit; "
                         "simplify it first or raise --max-faces")
    try:
        out = archive.read(info)
        resolver = None
        if inner == ".gltf":  # its buffers lie beside it in the archive
            folder = str(Path(info.filename).parent).replace("\\", "/").strip(".")
            files = {i.filename: archive.read(i) for i in infos
                     if i.file_size <= max_bytes and i.filename.startswith(folder)}
            resolver = trimesh.resolvers.ZipResolver(files, namespace=folder or None)
    except (zipfile.BadZipFile, OSError, RuntimeError, NotImplementedError, ValueError, EOFError, zlib.error) as exc:
        # RuntimeError: encrypted; NotImplementedError: a compression method zipfile lacks;
        # ValueError: a member's recorded offset lies before the archive's start (bytes lost)
        raise InputError(f"{name}: cannot be unpacked ({exc})") from exc
    return name, inner, out, resolver, info.filename


def _stl_direct(data: bytes) -> trimesh.Trimesh | None:
    """An STL file of one solid through trimesh's own STL reader, without ``trimesh.load``'s
    scene around it, which it then flattens again: the same vertices and faces, 1.0-1.7 s ->
    0.06 s parsing a 1.3M-face binary STL. ``None`` (the caller goes through
    ``trimesh.load``) for an ASCII file of several solids, or one the reader refuses."""
    try:
        kwargs = trimesh.exchange.stl.load_stl(io.BytesIO(data))
    except Exception:  # the caller's trimesh.load reports it in its own words
        return None
    if not isinstance(kwargs, dict) or "vertices" not in kwargs or "faces" not in kwargs:
        return None
    return trimesh.Trimesh(vertices=kwargs["vertices"], faces=kwargs["faces"], process=False, validate=False)


#: AMF's length units, as trimesh names them.
_AMF_UNITS = {"millimeter": "millimeters", "inch": "inches", "feet": "feet", "meter": "meters", "micron": "microns",
              "micrometer": "microns", "centimeter": "centimeters"}


def _amf_mesh(path: str, data: bytes, max_faces: int) -> trimesh.Trimesh:
    """The triangles of an AMF file (XML: objects of vertices and volumes of triangles, placed
    by the constellation's instances where it has them; an object no instance places is read
    where it is), joined, ``units`` set from the file's ``unit``. A slicer's modifier, negative
    and support volumes (PrusaSlicer's ``slic3r.volume_type``) are left out: they are settings,
    not the part. Curved edges (``<edge>``) are read as straight. Raises ``InputError`` for XML that does not parse, a triangle naming
    a vertex its object does not have, or more than ``max_faces`` triangles."""
    from lxml import etree

    objects: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    placed: list[tuple[str, np.ndarray]] = []
    unit, vertices, triangles, volume, count = "millimeter", [], [], [], 0

    def number(el, name: str, default: float = 0.0) -> float:
        text = el.findtext(name)
        return float(text) if text is not None and text.strip() else default

    try:
        for event, el in etree.iterparse(io.BytesIO(data), events=("start", "end"), resolve_entities=False,
                                         no_network=True, huge_tree=True, remove_comments=True):
            tag = el.tag.rsplit("}", 1)[-1].lower() if isinstance(el.tag, str) else ""
            if event == "start":
                if tag == "amf":
                    unit = (el.get("unit") or "millimeter").strip().lower()
                elif tag == "object":
                    vertices, triangles = [], []
                continue
            if tag == "vertex":
                c = el.find("coordinates")
                vertices.append((number(c, "x"), number(c, "y"), number(c, "z")) if c is not None else (0.0,) * 3)
            elif tag == "triangle":
                volume.append((int(el.findtext("v1")), int(el.findtext("v2")), int(el.findtext("v3"))))
                count += 1
                if count > max_faces:
                    raise InputError(f"{path}: over {max_faces:,} faces, the limit; simplify it first or raise "
                                     "--max-faces")
            elif tag == "volume":  # a slicer's modifier, negative or support volume is no part
                kind = (el.findtext("metadata[@type='slic3r.volume_type']") or "ModelPart").strip()
                if kind == "ModelPart" and (el.findtext("metadata[@type='slic3r.modifier']") or "0").strip() != "1":
                    triangles.extend(volume)
                volume = []
            elif tag == "object":
                v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
                f = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
                if len(f) and (f.min() < 0 or f.max() >= len(v)):
                    bad = int(f.max() if f.max() >= len(v) else f.min())
                    raise InputError(f"{path}: a triangle of object {el.get('id')} refers to vertex {bad}, but "
                                     f"the object's vertices are 0..{len(v) - 1}")
                objects[str(el.get("id"))] = (v, f)
            elif tag == "instance":
                r = [np.radians(number(el, k)) for k in ("rx", "ry", "rz")]
                m = trimesh.transformations.euler_matrix(*r, axes="sxyz")  # x first, then y, then z
                m[:3, 3] = [number(el, k) for k in ("deltax", "deltay", "deltaz")]
                placed.append((str(el.get("objectid")), m))
            if tag in ("vertex", "triangle", "volume", "object", "instance"):
                el.clear()
    except etree.XMLSyntaxError as exc:
        cut = ("it ends inside its XML (a truncated file?)" if not data.rstrip().lower().endswith(b"</amf>")
               else f"not a readable AMF file ({str(exc).splitlines()[0][:120]})")
        raise InputError(f"{path}: {cut}") from exc
    except (ValueError, TypeError) as exc:  # a coordinate or an index that is not a number
        raise InputError(f"{path}: not a readable AMF file (a vertex or triangle that is not numbers: {exc})") from exc
    used = {oid for oid, _ in placed}
    parts = [(v, f) for oid, (v, f) in objects.items() if oid not in used]
    for oid, m in placed:
        if oid in objects:
            v, f = objects[oid]
            parts.append((v @ m[:3, :3].T + m[:3, 3], f))
    mesh = trimesh.Trimesh(*_joined(parts), process=False)
    mesh.units = _AMF_UNITS.get(unit, unit)
    return mesh


def _joined(parts: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """``(V, 3)`` vertices and ``(F, 3) int64`` faces of ``parts`` (vertices, faces) side by side."""
    offsets = np.cumsum([0] + [len(v) for v, _ in parts])
    v = np.concatenate([v for v, _ in parts]) if parts else np.zeros((0, 3))
    f = np.concatenate([f + o for (_, f), o in zip(parts, offsets)]) if parts else np.zeros((0, 3), np.int64)
    return v, f


#: USD's metres per unit that trimesh has a name for (a stage that declares none is in
#: centimetres, USD's default).
_USD_UNITS = {1.0: "meters", 0.01: "centimeters", 0.001: "millimeters", 0.0254: "inches", 0.3048: "feet"}


def _usd_mesh(path: str, ext: str, data: bytes, max_faces: int) -> trimesh.Trimesh:
    """The visible meshes of a USD scene (USDZ, binary or text), each placed by its transforms
    and posed by its skeleton (:func:`_bake_skins`), its polygons cut into triangle fans,
    joined; ``units`` from the stage's metres per unit.
    Guide geometry and invisible prims are left out. Raises ``InputError`` where usd-core is
    not installed, the scene does not open, or it holds over ``max_faces`` triangles."""
    try:
        from pxr import Usd, UsdGeom
    except ImportError as exc:
        raise InputError(f"{path}: a USD scene (Apple's AR and Object Capture format); reading it needs the "
                         "usd-core package (pip install usd-core), or export it as GLB, OBJ or STL") from exc
    parts, total = [], 0
    with tempfile.TemporaryDirectory() as tmp:
        scene = Path(tmp) / f"scene{ext}"
        scene.write_bytes(data)
        try:
            stage = Usd.Stage.Open(str(scene))
        except Exception as exc:  # pxr.Tf.ErrorException: "Error in 'Func' at line N in file F : 'what'" lines
            said = [e.split(" : '", 1)[1].strip().rstrip("'").strip() for e in re.split(r"\s*Error in ", str(exc))
                    if " : '" in e]
            detail = (said[0] if said else type(exc).__name__).replace(f"{scene}:", "at ").replace(str(scene), "it")
            detail = " ".join(detail.split())
            stage, detail = None, re.sub(r"pxrInternal_\w+?::", "", detail)[:120]
        else:
            detail = "no stage"
        if stage is None:
            raise InputError(f"{path}: not a readable USD scene ({detail})")
        _bake_skins(stage)
        when = Usd.TimeCode.EarliestTime()
        cache = UsdGeom.XformCache(when)
        for prim in Usd.PrimRange(stage.GetPseudoRoot(), Usd.TraverseInstanceProxies()):
            if not prim.IsA(UsdGeom.Mesh):
                continue
            seen = UsdGeom.Imageable(prim)
            if seen.ComputeVisibility(when) == UsdGeom.Tokens.invisible or \
                    seen.ComputePurpose() == UsdGeom.Tokens.guide:
                continue
            mesh = UsdGeom.Mesh(prim)
            points, counts, corners = (mesh.GetPointsAttr().Get(when), mesh.GetFaceVertexCountsAttr().Get(when),
                                       mesh.GetFaceVertexIndicesAttr().Get(when))
            if points is None or counts is None or corners is None:
                continue
            v = np.asarray(points, dtype=np.float64).reshape(-1, 3)
            counts, corners = np.asarray(counts, dtype=np.int64), np.asarray(corners, dtype=np.int64)
            f = _fan_triangles(counts, corners)
            if f is None or (len(f) and (f.min() < 0 or f.max() >= len(v))):
                raise InputError(f"{path}: its mesh {prim.GetPath()} has faces that name points it does not have")
            if mesh.GetOrientationAttr().Get() == UsdGeom.Tokens.leftHanded:
                f = f[:, ::-1]
            total += len(f)
            if total > max_faces:
                raise InputError(f"{path}: over {max_faces:,} faces, the limit; simplify it first or raise --max-faces")
            world = np.asarray(cache.GetLocalToWorldTransform(prim), dtype=np.float64)  # row vectors
            parts.append((v @ world[:3, :3] + world[3, :3], f))
        metres = float(UsdGeom.GetStageMetersPerUnit(stage))
    v, f = _joined(parts)
    named = next((name for m, name in _USD_UNITS.items() if math.isclose(m, metres, rel_tol=1e-6)), None)
    out = trimesh.Trimesh(v if named else v * metres, f, process=False)
    out.units = named or "meters"
    return out


def _bake_skins(stage) -> None:
    """Pose a USD stage's skinned meshes (UsdSkel) as its skeletons pose them, in memory:
    their points then hold the posed positions (at the first frame of an animation; without
    one, at the skeleton's rest pose), not the bind pose they are stored in, as a viewer shows
    the model. A skeleton that cannot be baked leaves its meshes as stored."""
    from pxr import UsdSkel

    try:
        if any(prim.IsA(UsdSkel.Root) for prim in stage.Traverse()):
            UsdSkel.BakeSkinning(stage.Traverse())
    except Exception:  # pxr.Tf.ErrorException from a malformed skeleton: the bind pose is read
        pass


def _fan_triangles(counts: np.ndarray, corners: np.ndarray) -> np.ndarray | None:
    """``(F, 3) int64`` the triangles of polygons with ``counts (P,)`` corners each, listed in
    ``corners``: each polygon fanned from its first corner, ``(c0, c1, c2), (c0, c2, c3), ...``,
    in the polygons' order (faces under 3 corners dropped); ``None`` where the counts do not
    add up to the corners."""
    if counts.min(initial=3) < 0 or counts.sum() != len(corners):
        return None
    starts = np.cumsum(counts) - counts
    keep = counts >= 3
    n = counts[keep] - 2
    first = np.repeat(starts[keep], n)
    k = np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n) + 1
    return np.stack([corners[first], corners[first + k], corners[first + k + 1]], axis=1)


def _read_trimesh(path: str, ext: str, data: bytes, resolver=None,
                  max_faces: int = DEFAULT_MAX_FACES) -> trimesh.Trimesh:
    """Parse ``data``, a mesh file named ``path`` (for messages) of format ``ext``, into one
    concatenated triangle mesh; ``resolver`` finds a .gltf's buffer files; ``max_faces``
    bounds what a GLB's GPU instancing may expand to."""
    if _looks_like_text_document(data[:4096]):
        raise InputError(f"{path}: an HTML/XML document, not a {ext[1:].upper()} mesh")
    _refuse_other_format(path, ext, data)
    head = _gltf_json(ext, data) if ext in (".glb", ".gltf") else b""
    doc = _gltf_doc(head) if head else {}  # parsed once for every check below
    required = _gltf_required(doc)
    for name in required:
        if name in _UNDECODABLE_GLTF:
            raise InputError(f"{path}: its meshes are compressed with {name}, which sculpt cannot decode; "
                             "re-export the file without it")
    draco = _DRACO in head
    if draco:
        import importlib.util

        if importlib.util.find_spec("DracoPy") is None:
            raise InputError(f"{path}: its meshes are Draco-compressed, which needs the DracoPy package "
                             "(pip install DracoPy), or re-export the file without Draco compression")
    data = _text_safe(ext, data)
    if ext == ".stl":
        data = _ascii_stl_ended(path, _binary_stl_counted(path, data))
    cut = _cut_before_parsing(ext, data)
    if cut is not None:
        raise InputError(f"{path}: {cut}")
    if ext == ".amf":
        return _amf_mesh(path, data, max_faces)
    if ext in _USD:
        return _usd_mesh(path, ext, data, max_faces)
    # used as trimesh misreads it (instances, quantized or sparse positions, fans, morphs, skins)?
    if any(word in head for word in (_INSTANCING.encode(), b"normalized", b'"mode"', b'"skin"', b'"sparse"',
                                     b'"targets"')):
        try:
            if ext == ".gltf" and _misread_gltf(doc):  # its buffers packed with it, read as a .glb
                try:
                    data = _gltf_as_glb(doc, resolver)
                except FileNotFoundError as exc:
                    raise InputError(f"{path}: refers to {exc}, which is not beside it (copy the .gltf's "
                                     "buffer files with it, or use the single-file .glb)") from exc
                ext, head = ".glb", _gltf_json(".glb", data)
            if ext == ".glb":
                data = _glb_prepared(path, data, head, doc, max_faces)
        except (TypeError, AttributeError, KeyError, IndexError, ValueError):
            pass  # a document not laid out as glTF's: its reader below says what is wrong with it
    # sculpt reads geometry only: materials are skipped, so a textured model's images are never
    # decoded (a GLB of 8 parts with a 2048 px texture each read in 13.4 s and 3.0 GB with them,
    # trimesh packing every texture into one atlas as it joins the parts; 1.1 s and 0.4 GB without)
    kwargs: dict = {"skip_materials": True} if ext in (".obj", ".glb", ".gltf") else {}
    if ext == ".gltf":  # its buffers are usually separate .bin files beside it
        kwargs["resolver"] = resolver
    if ext == ".ply":
        fast = _ascii_ply_triangles(data)
        if fast is not None:
            return fast
    if ext == ".stl":
        direct = _stl_direct(data)
        if direct is not None:
            return direct
    try:
        loaded = trimesh.load(
            io.BytesIO(data), file_type=ext[1:], force="mesh", process=False, **kwargs
        )
    except InputError:
        raise
    except Exception as exc:  # parsers raise anything from ValueError to IndexError
        if ext == ".ply":  # plyfile reads it once, for its polygons or for where it ends
            ply, cut = _plyfile_read(data)
            mixed = _ply_polygons(ply) if ply is not None else None
            if mixed is not None:
                return mixed
        else:
            cut = _counted_cut(ext, data)
        if cut is not None:
            raise InputError(f"{path}: {cut}") from exc
        detail = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        if ext == ".gltf" and isinstance(exc, FileNotFoundError):
            raise InputError(f"{path}: refers to {detail}, which is not beside it (copy the .gltf's "
                             "buffer files with it, or use the single-file .glb)") from exc
        if isinstance(exc, IndexError) and "out of bounds" in detail:
            # numpy's "index 6 is out of bounds for axis 0 with size 3", in the file's own numbering
            m = re.search(r"index (-?\d+) is out of bounds for axis 0 with size (\d+)", detail)
            first = 1 if ext == ".obj" else 0
            detail = ("a face refers to a vertex the file does not have" if m is None else
                      f"a face refers to vertex {int(m.group(1)) + first}, but the file's vertices are "
                      f"{first}..{int(m.group(2)) - 1 + first}")
        needs = f"; it requires the glTF extensions {', '.join(required)}" if required else ""
        raise InputError(f"{path}: not a readable {ext[1:].upper()} mesh ({detail[:120]}){needs[:200]}") from exc
    if isinstance(loaded, trimesh.Scene):  # an empty scene: nothing with faces inside
        raise InputError(f"{path}: no faces; a point cloud or empty file cannot be used")
    if not isinstance(loaded, trimesh.Trimesh):
        raise InputError(f"{path}: holds a {type(loaded).__name__}, not a triangle mesh")
    declared = _declared_faces(ext, data[:65536], len(data)) if ext in (".ply", ".off") else None
    if declared is not None and len(loaded.faces) < declared:
        # trimesh reads what is there of a cut-off OFF, or none of an ASCII PLY's faces
        cut = _counted_cut(ext, data)
        if cut is not None:
            raise InputError(f"{path}: {cut}")
    if draco and len(loaded.vertices) and not np.any(loaded.vertices):
        # a trimesh that cannot decode the extension leaves its placeholder zeros
        raise InputError(f"{path}: its Draco-compressed meshes could not be decoded (a damaged file, "
                         f"or a trimesh too old for them: {trimesh.__version__})")
    return loaded


#: A file larger than this many bytes per allowed face is refused before it is read: even a
#: textured OBJ with normals takes under 200 bytes a face (a 2M-face limit allows 1 GB).
MAX_BYTES_PER_FACE = 512
_GEOMETRY_ONLY = (".obj", ".stl", ".ply", ".off")


def _declared_faces(ext: str, head: bytes, size: int) -> int | None:
    """The face count a binary STL, PLY or OFF header (``head``, the first bytes of a file of
    ``size`` bytes read as ``ext``) declares, without reading the rest."""
    if ext == ".stl" and len(head) >= 84:
        count = int.from_bytes(head[80:84], "little")
        return count if 84 + 50 * count == size else None  # binary (even if it starts "solid")
    if ext == ".ply" and head.startswith(b"ply"):
        match = re.search(rb"\belement\s+face\s+(\d+)", head.split(b"end_header")[0])
        return int(match.group(1)) if match else None
    if ext == ".off":
        header = _off_header(_COMMENT.sub(b"", head))
        return header[1] if header else None
    return None


def _refuse_oversized(path: Path, limit: int) -> None:
    """Refuse a file over the face limit from its header or size, before reading it all
    (a multi-gigabyte scan would otherwise be parsed whole, and may exhaust memory, first)."""
    head, size = _head(path)
    if size is None:
        return  # reported by the read itself
    ext = path.suffix.lower()
    if ext not in SUPPORTED_INPUT + ARCHIVES:  # named otherwise: what its bytes are
        ext = _EXTENSION_OF.get(_content_format(head, size), ext)
    declared = _declared_faces(ext, head[:4096], size)
    if declared is not None and declared > limit:
        raise InputError(f"{path}: {declared:,} faces is over the limit of {limit:,}; "
                         "simplify it first or raise --max-faces")
    # (GLB and 3MF may carry textures of any size, so only the geometry-only formats)
    if ext in _GEOMETRY_ONLY and size > MAX_BYTES_PER_FACE * max(limit, 1000):
        raise InputError(f"{path}: {size / 1e6:,.0f} MB is too large for the limit of {limit:,} faces; "
                         "simplify it first or raise --max-faces")


def check_input_path(path: str | os.PathLike) -> Path:
    """The cheap checks of an input file, before any work: it exists, is a file, and has a
    mesh extension sculpt reads. Commands run these first, so a mistyped input is reported
    as such even where the output would also be refused (an existing ``blends/``).

    Raises:
        InputError: naming the file and the problem.
    """
    path = Path(path)
    if _is_stdin(path):
        return path  # what it holds is known only once it is read
    if not path.exists():
        raise InputError(f"{path}: no such file")
    if path.is_dir():
        raise InputError(f"{path}: is a folder, not a mesh file")
    ext = path.suffix.lower()
    head, size = _head(path) if ext not in SUPPORTED_INPUT + ARCHIVES and _regular(path) else (None, None)
    found = _content_format(head, size) if head is not None else ""
    if found is None or found == "a zip archive":  # a Fusion archive is a zip too, but no download
        other = _other_kind(ext, head)
        if other:
            raise InputError(f"{path}: {other}")
    if found is None:
        raise InputError(
            f"{path}: unknown mesh extension {ext or '(none)'!r}, and its bytes are no mesh format sculpt "
            f"knows; expected one of {', '.join(SUPPORTED_INPUT)} (or a .zip, or one of them gzip-compressed)"
        )
    return path


_EXPORT = "not a mesh sculpt reads; export it from the program that made it as STL, OBJ or 3MF"
_EXPORT_SCENE = "not a mesh sculpt reads; export it as GLB, OBJ or STL (scanning apps and Blender do)"

#: Files makers have that are not meshes sculpt reads, by extension or first bytes, and what to
#: do instead: the refusal names them.
_OTHER_KINDS = (
    ((".step", ".stp"), b"ISO-10303-21", f"a STEP CAD model, {_EXPORT}"),
    ((".iges", ".igs"), None, f"an IGES CAD model, {_EXPORT}"),
    ((".f3d", ".f3z", ".sldprt", ".ipt", ".catpart", ".prt", ".x_t", ".sat", ".dwg", ".dxf"), b"AC10",
     f"a CAD file, {_EXPORT}"),
    ((".fbx",), b"Kaydara FBX Binary", f"an FBX scene, {_EXPORT}"),
    ((".blend",), b"BLENDER", f"a Blender file, {_EXPORT}"),
    ((".dae",), None, f"a COLLADA scene, {_EXPORT}"),
    ((".skp",), None, f"a SketchUp model, {_EXPORT}"),
    ((".3dm",), b"3D Geometry File Format", f"a Rhino model, {_EXPORT}"),
    ((".wrl", ".vrml"), b"#VRML", f"a VRML scene, {_EXPORT_SCENE}"),
    ((".x3d", ".x3dv", ".x3db"), None, f"an X3D scene, {_EXPORT_SCENE}"),
    ((".3ds", ".max", ".c4d", ".ma", ".mb", ".lwo", ".ztl", ".zpr"), None,
     f"a 3D program's own file, {_EXPORT}"),
    ((".gcode", ".bgcode"), None, "sliced G-code, the printer's moves rather than the part's shape; "
                                  "use the STL or 3MF it was sliced from"),
)


def _other_kind(ext: str, head: bytes) -> str | None:
    """What a file that is no mesh sculpt reads is, and what to do instead, where its
    extension or first bytes say."""
    for extensions, magic, kind in _OTHER_KINDS:
        if ext in extensions or (magic is not None and head.lstrip()[:len(magic)] == magic):
            return kind
    return None


def _regular(path: Path) -> bool:
    """Whether ``path`` is a regular file, which can be read more than once (a pipe, such as
    ``<(gunzip -c part.stl.gz)`` or ``/dev/stdin`` fed by one, gives its bytes only once)."""
    return path.is_file()


def _head(path: Path) -> tuple[bytes, int | None]:
    """A file's first 64 KiB and its size (``b"", None`` where it cannot be read: the read
    itself then says why), to tell its format by."""
    try:
        with path.open("rb") as fh:
            return fh.read(65_536), path.stat().st_size
    except OSError:
        return b"", None


def _read_stdin(limit: int) -> bytes:
    """Standard input's bytes, at most ``limit`` (more is refused as too large)."""
    stream = getattr(sys.stdin, "buffer", None)
    if stream is None:
        raise InputError(f"{STDIN_LABEL}: no standard input to read a mesh from")
    if stream.isatty():  # nothing piped in: reading would wait for typing
        raise InputError(f"{STDIN_LABEL}: is a terminal, not a mesh; pipe one in (cat part.stl | sculpt check -)")
    data = stream.read(limit + 1)
    if len(data) > limit:
        raise InputError(f"{STDIN_LABEL}: over {limit / 1e6:,.0f} MB, too large for the face limit; "
                         "simplify it first or raise --max-faces")
    return data


def _declared_units(mesh: trimesh.Trimesh, ext: str) -> str | None:
    """The length unit a file declares, where its format has one: a 3MF's ``unit`` attribute
    (millimetres by default; inch, centimetre, metre, micron and foot too), a glTF's metres
    (its specification's unit). ``None`` when it is millimetres or the format has none."""
    if ext not in (".3mf", ".amf", ".glb", ".gltf") + _USD:
        return None
    units = str(getattr(mesh, "units", None) or ("meters" if ext in (".glb", ".gltf") else "millimeters")).lower()
    try:
        return None if _mm_per(units) == 1.0 else units
    except (ValueError, KeyError):
        return None  # a unit trimesh does not know: taken as millimetres, like unitless formats


def _mm_per(units: str) -> float:
    """Millimetres in one ``units`` (trimesh's unit names: ``inch``, ``meters``, ``micron``, ...)."""
    return float(trimesh.units.unit_conversion(units, "millimeters"))


def _digest(data: bytes, resolver) -> str:
    """sha256 of an input's bytes, then of each file its resolver read (by name, sorted)."""
    h = hashlib.sha256(data)
    for name, body in sorted(getattr(resolver, "read", {}).items()):
        h.update(name.encode("utf-8", "replace") + b"\0" + bytes(body))
    return h.hexdigest()


def load_mesh(path: str | os.PathLike, *, max_faces: int | None = None) -> LoadedMesh:
    """Read a mesh file, check it, and clean it into a usable triangle mesh.

    Args:
        path: an OBJ, STL, PLY, OFF, GLB/glTF, 3MF or AMF file, a gzip-compressed one
            (``part.stl.gz``), or a zip archive holding exactly one of them.
        max_faces: refuse files with more triangles than this (default 2,000,000).

    Returns:
        The cleaned mesh with its provenance; see :func:`~sculpt_cli.geometry.clean_mesh`.

    Raises:
        InputError: the file is missing, unreadable, not a mesh, has no faces, has NaN or
            infinite coordinates, out-of-range face indices, no extent, or too many faces.
    """
    path = check_input_path(path)
    limit = DEFAULT_MAX_FACES if max_faces is None else int(max_faces)
    if limit < 1:
        raise UsageError(f"--max-faces must be at least 1, got {limit}")
    max_bytes = MAX_BYTES_PER_FACE * max(limit, 1000)
    label = STDIN_LABEL if _is_stdin(path) else str(path)
    if _is_stdin(path):
        data = _read_stdin(max_bytes)
    else:
        if _regular(path):
            _refuse_oversized(path, limit)
        try:
            with path.open("rb") as fh:  # at most a byte over the limit from a pipe
                data = fh.read() if _regular(path) else fh.read(max_bytes + 1)
        except OSError as exc:
            raise InputError(f"{path}: cannot be read ({exc.strerror or exc})") from exc
        if len(data) > max_bytes:
            raise InputError(f"{path}: over {max_bytes / 1e6:,.0f} MB, too large for the face limit; "
                             "simplify it first or raise --max-faces")
    if not data.strip():
        raise InputError(f"{label}: empty file")
    name, ext, body, resolver, member = _unpack(path, label, _input_format(path, label, data), data, max_bytes)
    if not body.strip():
        raise InputError(f"{name}: empty file")
    raw = _read_trimesh(name, ext, body, resolver, max_faces=limit)
    units = _declared_units(raw, ext)
    vertices = np.asarray(raw.vertices) * (_mm_per(units) if units else 1.0)
    faces = np.asarray(raw.faces)
    if len(faces) == 0:
        if ext == ".stl":
            raise InputError(f"{name}: {_faceless_stl(body)}")
        raise InputError(f"{name}: no faces ({_faceless_kind(ext, body)}); sculpt needs triangles")
    if len(faces) > limit:
        raise InputError(
            f"{name}: {len(faces):,} faces is over the limit of {limit:,}; "
            "simplify it first or raise --max-faces"
        )
    mesh = mesh_from_arrays(vertices, faces, name=name)
    cleaned, report = clean_mesh(mesh, name=name)
    return LoadedMesh(
        path=path,
        mesh=cleaned,
        sha256=_digest(data, resolver),
        raw_vertices=int(len(vertices)),
        raw_faces=int(len(faces)),
        report=report,
        member=member,
        units=units,
    )


_LINE_ELEMENTS = {".obj": re.compile(rb"^[ \t]*(l|curv|curv2|cstype)[ \t]", re.M),
                  ".ply": re.compile(rb"^element[ \t]+edge[ \t]+[1-9]", re.M)}


def _faceless_stl(body: bytes) -> str:
    """Why an STL file read with no triangles has none, for its error message: an ASCII file
    cut before any whole facet, or a binary one that is only a header (robosuite's Kinova
    end-effector link is 80 NUL bytes, which was called an ASCII STL missing its
    ``endsolid``) or declares 0 triangles."""
    if _stl_is_ascii(body):
        if b"endsolid" not in body[-4096:].lower():
            return "ASCII STL that stops before its 'endsolid' (a truncated file?)"
        return "ASCII STL with no facets (an empty export?); sculpt needs triangles"
    if len(body) < 84:
        return (f"{len(body)} bytes, shorter than a binary STL's 80-byte header and triangle count "
                "(an empty or truncated file?)")
    return "binary STL of 0 triangles (an empty export?); sculpt needs triangles"


def _faceless_kind(ext: str, body: bytes) -> str:
    """What a file read with no faces holds instead, for its error message: lines or curves
    (an OBJ's ``l``/``curv`` records, a PLY's edges: a wireframe) or points."""
    pattern = _LINE_ELEMENTS.get(ext)
    head = body if ext == ".obj" else body[:4096]
    if pattern is not None and pattern.search(head):
        return "only lines or curves: a wireframe or curve network, not a surface"
    return "a point cloud?"


#: The largest coordinate magnitude accepted: far beyond any part in any unit, and safely
#: inside 32-bit floats (STL, 3MF, manifold3d's meshes), whose range ends at 3.4e38 (a file at
#: 1e39 became infinities there and `check` failed with an internal error).
MAX_COORDINATE = 1e30


def mesh_from_arrays(vertices, faces, *, name: str = "mesh") -> trimesh.Trimesh:
    """Build a mesh from arrays after checking them.

    Args:
        vertices: ``(V, 3)`` float coordinates, all finite.
        faces: ``(F, 3)`` integer indices into ``vertices``.
        name: how the mesh is named in error messages (usually its file).

    Raises:
        InputError: wrong shapes, non-finite or absurdly large coordinates, or out-of-range
            indices.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3:
        raise InputError(f"{name}: vertices must be (V, 3), got shape {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        raise InputError(f"{name}: no faces (a point cloud?); sculpt needs triangles")
    if not np.issubdtype(f.dtype, np.integer):
        raise InputError(f"{name}: face indices must be integers, got {f.dtype}")
    if not np.isfinite(v).all():
        bad = int((~np.isfinite(v)).any(axis=1).sum())
        raise InputError(f"{name}: {bad} vertices have NaN or infinite coordinates")
    big = float(np.abs(v).max()) if len(v) else 0.0
    if big > MAX_COORDINATE:
        raise InputError(f"{name}: coordinates reach {big:.3g}; beyond {MAX_COORDINATE:.0e} no real part "
                         "fits, and STL and 3MF store 32-bit floats (a corrupt file, or wrong units?)")
    if f.min() < 0 or f.max() >= len(v):
        raise InputError(
            f"{name}: face indices out of range (0..{len(v) - 1} allowed, "
            f"found {int(f.min())}..{int(f.max())})"
        )
    return trimesh.Trimesh(vertices=v, faces=f.astype(np.int64), process=False, validate=False)


@contextmanager
def write_atomic(path: str | os.PathLike, *, force: bool = True) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success rename it onto ``path``.

    A failed or interrupted write removes the temporary file and leaves any existing
    ``path`` untouched, so no half-written output is ever visible under the final name.

    Raises:
        OutputError: the folder cannot be created or written, writing fails (a full disk,
            a quota), or ``path`` exists and ``force`` is false.
    """
    path = Path(path)
    if path.exists() and not force:
        raise OutputError(f"{path}: already exists; pass --force to overwrite")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{path.parent}: cannot write here ({exc.strerror or exc})") from exc
    with StagedFiles() as staged:  # a set of one
        tmp = staged.stage(path)
        try:
            yield tmp
        except OSError as exc:
            raise OutputError(f"{path}: could not be written ({exc.strerror or exc})") from exc
        staged.commit()


class StagedFiles:
    """Files that appear together or not at all (a blend's frames and its report).

    :meth:`stage` names a temporary file beside each one to write into; :meth:`commit`
    renames them all into place, in the order staged; leaving the ``with`` block on an
    error (a full disk at frame 5, Ctrl-C) removes them instead. So a failed run adds none
    of its files and replaces none of an earlier run's, where files written one by one left
    the frames finished before the failure beside an older ``blend.json``.
    """

    def __init__(self) -> None:
        import threading

        self._staged: list[tuple[Path, Path]] = []
        self._lock = threading.Lock()  # frames are staged from the export's threads

    def stage(self, path: str | os.PathLike) -> Path:
        """A new temporary file beside ``path`` that :meth:`commit` renames onto it.

        Raises:
            OutputError: the folder cannot be written.
        """
        path = Path(path)
        try:
            fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
            os.close(fd)
        except OSError as exc:
            raise OutputError(f"{path.parent}: cannot write here ({exc.strerror or exc})") from exc
        with self._lock:
            self._staged.append((Path(tmp), path))
        return Path(tmp)

    def write_bytes(self, path: str | os.PathLike, data: bytes) -> Path:
        """Stage ``data`` as the contents of ``path``; returns ``path``.

        Raises:
            OutputError: it cannot be written (a full disk, a quota).
        """
        tmp = self.stage(path)
        try:
            tmp.write_bytes(data)
        except OSError as exc:
            raise OutputError(f"{path}: could not be written ({exc.strerror or exc})") from exc
        return Path(path)

    def commit(self) -> None:
        """Rename every staged file onto its path."""
        with self._lock:
            staged, self._staged = self._staged, []
        try:
            for tmp, path in staged:
                os.chmod(tmp, 0o644)
                os.replace(tmp, path)
        except OSError as exc:
            for tmp, _ in staged:
                tmp.unlink(missing_ok=True)
            raise OutputError(f"{path}: could not be written ({exc.strerror or exc})") from exc

    def discard(self) -> None:
        """Remove every staged file."""
        with self._lock:
            staged, self._staged = self._staged, []
        for tmp, _ in staged:
            tmp.unlink(missing_ok=True)

    def __enter__(self) -> "StagedFiles":
        return self

    def __exit__(self, kind, value, tb) -> None:
        self.discard()  # after a commit nothing is left to remove


def check_writable_dir(folder: str | os.PathLike) -> Path:
    """Create ``folder`` if needed and check that files can be written into it.

    Raises:
        OutputError: it is a file, cannot be created, or is not writable.
    """
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise OutputError(f"{folder}: exists and is not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".sculpt-write-test.", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise OutputError(f"{folder}: cannot write here ({exc.strerror or exc})") from exc
    return folder


def check_format(fmt: str) -> str:
    """Normalise an output format name (``stl``, ``obj``, ``ply``, ``3mf``)."""
    f = fmt.lower().lstrip(".")
    if f not in ("stl", "obj", "ply", "3mf"):
        raise UsageError(f"--format {fmt!r}: expected one of stl, obj, ply, 3mf")
    return f
