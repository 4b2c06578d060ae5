"""The exact union of a closed mesh's overlapping bodies (manifold3d's booleans).

CAD exports of assemblies and kit-bashed models are often several closed bodies pushed into
each other: each is a clean solid, but their triangles cross where they overlap, so the file
as a whole is not one. Their union is exact where a level-set rebuild is not: the bodies'
own triangles are kept and cut only along the lines where they meet, so flat faces and sharp
edges survive and the face count stays near the input's (a 14-part robot body: 21,812 faces in
0.4 s, against a 258,534-face level set in 54 s that still missed the face budget).
"""

from __future__ import annotations

import manifold3d
import numpy as np

from ..geometry._arrays import unique_ints
from ..geometry.sampling import body_volumes, face_bodies, keep_faces
from .solid import SolidCheck, is_valid, solid_of


def may_overlap(check: SolidCheck) -> bool:
    """Whether ``check`` is of a closed outward mesh of several bodies with crossing triangles
    (or too many to count), or with a body inside another: bodies that may overlap, the case
    for :func:`union_bodies`. Which
    crossings are between bodies is not asked: manifold3d's bodies are joined through edges
    only, so parts that share a vertex and cross each other count as one body of the mesh's
    faces (a 668-part soup read as 167), and a body that crosses only itself fails the check
    of the union instead, at the cost of one boolean (a few tenths of a second)."""
    return (check.closed_outward and check.bodies > 1
            and (check.crossings_uncounted or bool(check.self_intersections) or check.nested_bodies > 0))


def union_bodies(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict] | None:
    """The union of the closed bodies of ``vertices (V, 3)``, ``faces (F, 3)``.

    Returns ``(vertices (V', 3) float64, faces (F', 3) int64, info)`` with ``info``'s
    ``bodies_in`` / ``bodies_out`` (connected bodies before and after), ``separated``
    (vertices moved apart where two bodies meet along an edge or at a point, see
    :func:`~sculpt_cli.printable.repair.separate_pinches`) and ``dropped`` (bodies left out:
    specks whose triangles a reader of the file would collapse). ``None`` where the union
    does not apply: the mesh is not a closed manifold, has one body, or has an inner wall
    wound inward that no body encloses (an inside-out body: the rebuild decides). A cavity
    enclosed by a body stays with it (manifold3d 4's ``decompose``) and is kept by the union,
    filled only where another body overlaps it. The result is not checked: the caller checks it, crossings included (a body
    that crosses itself stays crossed).
    """
    from ..geometry.clean import repeated_corners, weld
    from .repair import SPECK_FRACTION, separate_pinches

    m = solid_of(vertices, faces)
    if m is None:
        return None
    parts = m.decompose()
    if len(parts) < 2 or any(p.volume() <= 0 for p in parts):
        return None
    u = manifold3d.Manifold.batch_boolean(parts, manifold3d.OpType.Add)
    if not is_valid(u):
        return None
    out = u.to_mesh()
    v = np.asarray(out.vert_properties[:, :3], dtype=np.float64)
    f = np.asarray(out.tri_verts, dtype=np.int64)
    # Where two bodies touch along an edge or at a point, manifold3d keeps a copy of the
    # vertex for each (joined by an edge of zero length): a reader welds them. Moved apart.
    v, separated = separate_pinches(v, f)
    collapsed = repeated_corners(weld(v, f)[1])
    body = face_bodies(len(v), f)
    dropped = 0
    volume = body_volumes(v, f, body)
    if collapsed.any():  # copies separate_pinches could not move without crossing: speck bodies go
        bad = unique_ints(body[collapsed])
        if np.any(volume[bad] >= SPECK_FRACTION * volume.sum()):
            return None  # a real part would go: the rebuild decides instead
        keep = ~np.isin(body, bad)
        (v, f), body, dropped = keep_faces(v, f, keep), body[keep], len(bad)
    # a cavity's wall (manifold3d 4 keeps it with the body enclosing it) is no body of its own
    info = {"bodies_in": len(parts), "bodies_out": int((volume[unique_ints(body)] > 0).sum()), "separated": int(separated),
            "dropped": int(dropped)}
    return v, f, info
