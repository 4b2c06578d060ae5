"""Placing a part on the print bed and writing it as STL, OBJ, PLY or 3MF, atomically."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from ..geometry.io import write_atomic


def place_on_bed(vertices: np.ndarray, size_mm: float) -> np.ndarray:
    """Scale ``vertices (V, 3)`` so the longest extent is ``size_mm``; centre x, y; min z = 0."""
    v = np.asarray(vertices, dtype=np.float64)
    lo, hi = v.min(axis=0), v.max(axis=0)
    longest = float((hi - lo).max())
    scale = size_mm / longest if longest > 0 else 1.0
    out = (v - (lo + hi) / 2.0) * scale
    out[:, 2] -= out[:, 2].min()
    return out


def _stl_bytes(vertices: np.ndarray, faces: np.ndarray) -> bytes:
    """Binary STL with a fixed header, so the same mesh always gives the same bytes."""
    tri = np.asarray(vertices, dtype=np.float64)[faces]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    lengths = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.divide(normals, lengths, out=np.zeros_like(normals), where=lengths > 0)
    record = np.zeros(len(faces), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    record["n"] = normals
    record["v"] = tri
    header = b"sculpt binary STL, units: mm".ljust(80, b" ")
    return header + np.uint32(len(faces)).tobytes() + record.tobytes()


_3MF_CONTENT_TYPES = (
    '<?xml version="1.0" encoding="UTF-8"?>\n'
    '<Types xmlns="http://schemas.openxmlformats.org/package/2006/content-types">'
    '<Default Extension="rels" ContentType="application/vnd.openxmlformats-package.relationships+xml"/>'
    '<Default Extension="model" ContentType="application/vnd.ms-package.3dmanufacturing-3dmodel+xml"/>'
    "</Types>\n")
_3MF_RELS = (
    '<?xml version="1.0" encoding="UTF-8"?>\n'
    '<Relationships xmlns="http://schemas.openxmlformats.org/package/2006/relationships">'
    '<Relationship Target="/3D/3dmodel.model" Id="rel0" '
    'Type="http://schemas.microsoft.com/3dmanufacturing/2013/01/3dmodel"/>'
    "</Relationships>\n")


def _3mf_bytes(vertices: np.ndarray, faces: np.ndarray) -> bytes:
    """A core-spec 3MF package (one object, millimetres) with fixed timestamps and no
    UUIDs, so the same mesh always gives the same bytes (trimesh's writer adds random
    production-extension UUIDs)."""
    import io
    import zipfile

    v = np.asarray(vertices, dtype=np.float32)
    f = np.asarray(faces, dtype=np.int64)
    vert_xml = "".join(f'<vertex x="{x:.9g}" y="{y:.9g}" z="{z:.9g}"/>' for x, y, z in v.tolist())
    tri_xml = "".join(f'<triangle v1="{a}" v2="{b}" v3="{c}"/>' for a, b, c in f.tolist())
    model = (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<model unit="millimeter" xml:lang="en-US" '
        'xmlns="http://schemas.microsoft.com/3dmanufacturing/core/2015/02">'
        '<metadata name="Application">sculpt</metadata>'
        f'<resources><object id="1" type="model"><mesh><vertices>{vert_xml}</vertices>'
        f"<triangles>{tri_xml}</triangles></mesh></object></resources>"
        '<build><item objectid="1"/></build></model>\n')
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for name, text in (("[Content_Types].xml", _3MF_CONTENT_TYPES), ("_rels/.rels", _3MF_RELS),
                           ("3D/3dmodel.model", model)):
            info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            zf.writestr(info, text.encode("utf-8"))
    return buf.getvalue()


def mesh_bytes(vertices: np.ndarray, faces: np.ndarray, fmt: str) -> bytes:
    """A mesh in millimetres as the bytes of a ``fmt`` file (``stl``, ``obj``, ``ply``, ``3mf``).

    Faces that the file's float32 coordinates put on one line (a near-collinear sliver of a
    CAD export, scaled to size) are flipped away first (:func:`~sculpt_cli.geometry.clean.flip_caps`):
    readers drop faces without area, which would open a slit in the solid.
    """
    from ..geometry.clean import flip_caps

    faces, _ = flip_caps(np.asarray(vertices, dtype=np.float32).astype(np.float64), faces)
    if fmt == "stl":
        return _stl_bytes(vertices, faces)
    if fmt == "3mf":
        return _3mf_bytes(vertices, faces)
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
    mesh.units = "millimeters"
    data = mesh.export(file_type=fmt)
    return data if isinstance(data, bytes) else data.encode()


def write_mesh(path: str | Path, vertices: np.ndarray, faces: np.ndarray, fmt: str,
               *, force: bool = True) -> Path:
    """Write a mesh in millimetres as ``fmt`` (``stl``, ``obj``, ``ply``, ``3mf``) atomically."""
    path = Path(path)
    with write_atomic(path, force=force) as tmp:
        tmp.write_bytes(mesh_bytes(vertices, faces, fmt))
    return path
