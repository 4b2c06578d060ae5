"""Is a triangle mesh a printable solid? And simplification that keeps it one.

manifold3d decides whether a mesh is a closed oriented 2-manifold; note that it accepts
self-intersecting and inside-out meshes (status NoError), so volume signs are checked here
as well.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import NamedTuple

import fast_simplification
import manifold3d
import numpy as np

from ..geometry._arrays import norm3, unique_ints
from ..geometry.sampling import body_volumes, drop_small_bodies, face_bodies
from .intersect import self_intersections


@dataclass
class SolidCheck:
    """What :func:`check_solid` found.

    Attributes:
        status: manifold3d's status name (``NoError`` when it accepts the mesh).
        watertight: manifold3d built a non-empty closed manifold from it.
        volume: enclosed volume in the mesh's units cubed (signed; > 0 when outward).
        bodies: connected bodies.
        min_body_volume: smallest volume of any body.
        genus: holes through the solid: the sum of each body's genus (0 for balls, 1 for a torus).
        faces: triangle count.
        self_intersections: pairs of non-adjacent triangles that cross each other (``None``:
            not searched, see :func:`check_solid`).
        crossing_pairs: ``(P, 2)`` those pairs' face indices, when they were searched (kept
            so a repair can start from them instead of searching again; not in ``as_dict``).
        crossings_uncounted: the search gave up (``self_intersections`` ``None``): more
            overlapping triangles than it holds in memory, so surely crossings; not printable.
        surfaces: vertex-connected closed surfaces of a watertight mesh (a hollow ball's two
            count; 0 when not watertight or not known); not in ``as_dict``.
        nested_bodies: bodies lying wholly inside another body's material (a ball inside a
            ball, both wound outward): the space between is enclosed twice, which slicers read
            as solid or as hollow, each their own way; not printable (:func:`_nested_parts`).
    """

    status: str
    watertight: bool
    volume: float
    bodies: int
    min_body_volume: float
    genus: int
    faces: int
    self_intersections: int | None = 0
    crossing_pairs: np.ndarray | None = field(default=None, repr=False, compare=False)
    crossings_uncounted: bool = False
    surfaces: int = field(default=0, repr=False, compare=False)
    nested_bodies: int = 0

    @property
    def closed_outward(self) -> bool:
        """Closed and oriented with every body of positive volume (crossings aside)."""
        return self.watertight and self.volume > 0 and self.min_body_volume > 0

    @property
    def printable(self) -> bool:
        """Closed, oriented, every body with positive volume, none inside another, no crossing
        triangles."""
        return self.closed_outward and self.self_intersections == 0 and self.nested_bodies == 0

    def as_dict(self) -> dict:
        d = asdict(self)
        d.pop("crossing_pairs")
        d.pop("surfaces")
        d["printable"] = self.printable
        return d


# manifold3d 4 raises ManifoldError where 3.x returned a solid with an error status
_REFUSED = getattr(manifold3d, "ManifoldError", ())


def to_manifold(vertices: np.ndarray, faces: np.ndarray) -> tuple[manifold3d.Manifold | None, str]:
    """manifold3d's solid of ``vertices (V, 3)`` and ``faces (F, 3)``, and its status name.

    Returns ``(solid, "NoError")``, or ``(None, name)`` when manifold3d refuses the mesh
    (``"NotManifold"``, ``"NonFiniteVertex"``, ...), the same on manifold3d 3.x (which returns
    a solid with an error status) and 4.x (whose constructor raises). The solid may be empty.
    """
    mesh = manifold3d.Mesh(
        vert_properties=np.ascontiguousarray(vertices, dtype=np.float32),
        tri_verts=np.ascontiguousarray(faces, dtype=np.uint32),
    )
    try:
        m = manifold3d.Manifold(mesh)
    except _REFUSED as e:
        return None, getattr(getattr(e, "code", None), "name", None) or "NotManifold"
    status = m.status().name
    return (m, status) if status == "NoError" else (None, status)


def solid_of(vertices: np.ndarray, faces: np.ndarray) -> manifold3d.Manifold | None:
    """:func:`to_manifold`'s solid when manifold3d accepts the mesh and it is not empty, else
    ``None``."""
    m, _ = to_manifold(vertices, faces)
    return None if m is None or m.is_empty() else m


def is_valid(m: manifold3d.Manifold) -> bool:
    """Whether a manifold3d result (a Boolean's, say) has no error status and is not empty;
    4.x raises from ``is_empty`` on an errored one, so the status is read first."""
    return m.status().name == "NoError" and not m.is_empty()


def without_degenerates(m: manifold3d.Manifold) -> manifold3d.Manifold:
    """``m`` without degenerate triangles (zero-length edges, slivers of no area), which
    manifold3d's constructor removed before 4.0 and now leaves to ``remove_degenerates``: a
    decimation's collapses that put two vertices on one point came through as faces a reader
    welds into nothing, and no decimation of a rebuilt fold stayed a solid (the benchmark's
    folded frame: rebuilt on a coarser grid, 13.7 s, where 3.5.5 took 4.8 s). It also merges
    coplanar triangles, so flat faces come out with fewer (a 100 x 100 x 1 mm plate's rebuild:
    6,496 faces against 49,998, the same volume)."""
    remove = getattr(m, "remove_degenerates", None)
    return remove() if remove is not None else m


def _signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    v = np.asarray(vertices, dtype=np.float64)
    a, b, c = v[faces[:, 0]], v[faces[:, 1]], v[faces[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def _has_duplicate_faces(faces: np.ndarray, n_vertices: int) -> bool:
    """Whether two faces use the same three vertices (in any order)."""
    from ..geometry.metrics import corner_set_keys

    key = np.sort(corner_set_keys(faces, n_vertices))
    return bool((key[1:] == key[:-1]).any())


def shared_edges(vertices: np.ndarray, faces: np.ndarray, *, welded: bool = False) -> int:
    """Edges used by more than two faces once coincident vertices are welded: places where
    parts of the surface touch along an edge, with zero width there.

    manifold3d pairs such an edge's half-edges two by two and accepts the mesh (so does
    :func:`check_solid`); most slicers do too, but other mesh checkers call these
    non-manifold edges, and a joint of zero width may print fused or apart. ``welded``: the
    mesh is already welded (:attr:`SolidInspection.welded_faces`), so it is not welded again.
    """
    from ..geometry.clean import weld

    if len(faces) == 0:
        return 0
    wv, wf = (vertices, faces) if welded else weld(vertices, faces)
    u, w = wf.ravel().astype(np.int64), wf[:, [1, 2, 0]].ravel().astype(np.int64)
    key = np.minimum(u, w) * len(wv) + np.maximum(u, w)
    _, count = np.unique(key, return_counts=True)
    return int((count > 2).sum())


class SolidInspection(NamedTuple):
    """:func:`inspect_solid`'s result: the check and what it was made from, for callers that
    report more (``sculpt check``) without welding and building the solid again."""

    check: SolidCheck
    welded_vertices: np.ndarray
    """``(V', 3)`` the mesh's vertices as a reader welds them"""
    welded_faces: np.ndarray
    """``(F, 3)`` its faces on those vertices"""
    manifold: manifold3d.Manifold | None
    """manifold3d's solid of the welded mesh, ``None`` when it refused it or it is empty"""
    part_volumes: list[float]
    """every part's volume as manifold3d decomposes the solid (a part with its cavities)"""


def check_solid(vertices: np.ndarray, faces: np.ndarray, *, intersections: bool | str = True) -> SolidCheck:
    """Check a mesh: manifold3d status, signed volumes (whole and per body), and crossing
    triangle pairs (skipped with ``intersections=False``; with ``"if_closed"`` searched only
    for a closed outward solid, whose repair they decide: any other mesh is rebuilt whatever
    crosses, and the search is the dearest part of a check, 4 of 5 s on an 871k-face scan;
    ``self_intersections`` is then ``None``, not searched).

    The mesh is judged as a reader of the written file sees it: float32 coordinates with
    coincident vertices welded (:func:`~sculpt_cli.geometry.clean.weld`), so two sheets that
    touch only through distinct but coincident vertices do not pass as a manifold.
    """
    return inspect_solid(vertices, faces, intersections=intersections).check


def inspect_solid(vertices: np.ndarray, faces: np.ndarray, *, intersections: bool | str = True) -> SolidInspection:
    """:func:`check_solid`, with the welded mesh and manifold3d's solid it was judged on."""
    from ..geometry.clean import repeated_corners, weld

    if len(faces) == 0:
        empty = np.zeros((0, 3))
        return SolidInspection(SolidCheck("Empty", False, 0.0, 0, 0.0, 0, 0, 0), empty,
                               np.zeros((0, 3), dtype=np.int64), None, [])
    wv, wf = weld(vertices, faces)
    m, status = to_manifold(wv, wf)
    collapsed = repeated_corners(wf)
    if status == "NoError" and collapsed.any():
        status = "CollapsedFaces"
    elif status == "NoError" and _has_duplicate_faces(wf, len(wv)):
        status = "DuplicateFaces"
    ok = status == "NoError" and not m.is_empty()
    volume = _signed_volume(vertices, faces)
    body_volumes: list[float] = []
    if ok:
        parts = m.decompose()
        # manifold3d normalises orientation; the mesh's own signed volume says if it was inside-out
        body_volumes = [p.volume() for p in parts]
        solids = _without_cavities(parts, body_volumes)
        bodies = len(solids) or len(parts)
        genus, surfaces = _surface_genus(m)
        min_body = float(min(solids or body_volumes)) if volume > 0 else -abs(volume)
        nested = _nested_parts(parts, body_volumes) if volume > 0 and solids else 0
    else:
        bodies, genus, min_body, surfaces, nested = 0, 0, 0.0, 0, 0
    check = SolidCheck(status, ok, volume, bodies, min_body, genus, int(len(faces)), 0, surfaces=surfaces,
                       nested_bodies=nested)
    if intersections == "if_closed":
        check = with_crossings(check, vertices, faces)
    elif intersections:
        check = with_crossings(check, vertices, faces, always=True)
    return SolidInspection(check, wv, wf, m if ok else None, body_volumes)


def _surface_genus(m: manifold3d.Manifold) -> tuple[int, int]:
    """``(genus, surfaces)``: the genus of every closed surface of the solid ``m``, summed (a
    ball 0, a torus 1, a hollow ball 0), from the Euler characteristic of each of its
    ``surfaces`` (vertex-connected), ``g = 1 - chi / 2``. manifold3d's ``genus`` is ``1 - chi /
    2`` of a whole part, and from 4.0 a part keeps its cavities, so a hollow ball read -1 (two
    spheres' chi, 4)."""
    from ..geometry.sampling import face_bodies

    out = m.to_mesh()
    f = np.asarray(out.tri_verts, dtype=np.int64)
    if len(f) == 0:
        return 0, 0
    surfaces = len(unique_ints(face_bodies(len(out.vert_properties), f)))
    chi = len(unique_ints(f)) - len(f) / 2  # V - E + F, with E = 3F / 2 on a closed surface
    return int(round(surfaces - chi / 2)), surfaces


def _without_cavities(parts: list, volumes: list[float]) -> list[float]:
    """The volumes of the solid parts, each net of the cavities inside it: a part of negative
    volume is a cavity (a hollow part's inner wall, facing in) when a few of its vertices lie
    inside a part of positive volume. ``[]`` when some negative part is no cavity (an
    inside-out body), which leaves the plain per-part volumes to decide."""
    if all(vol > 0 for vol in volumes):
        return list(volumes)
    from .repair import winding_number

    meshes = [p.to_mesh() for p in parts]
    boxes = [p.bounding_box() for p in parts]  # (min x, y, z, max x, y, z)
    solid = [i for i, vol in enumerate(volumes) if vol > 0]
    net = {i: volumes[i] for i in solid}
    for c in (i for i, vol in enumerate(volumes) if vol <= 0):
        pts = np.asarray(meshes[c].vert_properties[:, :3], dtype=np.float64)
        pts = pts[np.linspace(0, len(pts) - 1, min(8, len(pts))).astype(int)]
        home = None
        for i in solid:
            if not all(boxes[i][k] <= boxes[c][k] and boxes[c][k + 3] <= boxes[i][k + 3] for k in range(3)):
                continue  # its box is not inside the solid's: it cannot lie inside it
            mv = np.asarray(meshes[i].vert_properties[:, :3], dtype=np.float64)
            mf = np.asarray(meshes[i].tri_verts, dtype=np.int64)
            if (winding_number(mv, mf, pts) > 0.5).all():
                home = i if home is None or volumes[i] < volumes[home] else home  # the innermost
        if home is None:
            return []
        net[home] += volumes[c]
    return [net[i] for i in solid]


def _nested_parts(parts: list, volumes: list[float]) -> int:
    """How many of manifold3d's ``parts`` (each a body with the cavities it encloses, of
    ``volumes``) lie inside another's material: one vertex of each, tested by the winding
    number of every part whose box holds its box. One vertex decides for a body whose
    surface crosses no other (a crossing one fails the check on its crossings anyway); a
    body inside another's cavity has winding number 0 there and is not nested (a captive
    part, which prints loose inside)."""
    solid = [i for i, vol in enumerate(volumes) if vol > 0]
    if len(solid) < 2:
        return 0
    from .repair import winding_number

    boxes = np.array([parts[i].bounding_box() for i in solid], dtype=np.float64)  # (S, 6) min, max
    inside = np.zeros(len(solid), dtype=bool)
    probe: dict[int, np.ndarray] = {}  # one vertex of each solid part, taken once

    def vertex_of(b: int) -> np.ndarray:
        if b not in probe:
            probe[b] = np.asarray(parts[solid[b]].to_mesh().vert_properties[0, :3], dtype=np.float64)
        return probe[b]

    for a, i in enumerate(solid):
        holds = np.all(boxes[a, :3] <= boxes[:, :3], axis=1) & np.all(boxes[:, 3:] <= boxes[a, 3:], axis=1)
        holds[a] = False
        held = np.flatnonzero(holds & ~inside)
        if len(held) == 0:
            continue
        mesh = parts[i].to_mesh()
        mv = np.asarray(mesh.vert_properties[:, :3], dtype=np.float64)
        mf = np.asarray(mesh.tri_verts, dtype=np.int64)
        probes = np.stack([vertex_of(b) for b in held])
        inside[held[winding_number(mv, mf, probes) > 0.5]] = True
    return int(inside.sum())


def with_crossings(check: SolidCheck, vertices: np.ndarray, faces: np.ndarray, *,
                   always: bool = False) -> SolidCheck:
    """``check`` (made without the crossing search) completed by it: for a closed outward
    solid, where the crossings decide its repair, or ``always``; otherwise marked not
    searched (``self_intersections`` ``None``)."""
    from dataclasses import replace

    if not (always or check.closed_outward):
        return replace(check, self_intersections=None, crossing_pairs=None)
    try:
        pairs = self_intersections(vertices, faces)
    except MemoryError:  # more candidate pairs than the search holds (a soup of big triangles)
        return replace(check, self_intersections=None, crossing_pairs=None, crossings_uncounted=True)
    return replace(check, self_intersections=int(len(pairs)), crossing_pairs=pairs)


def refine_to_faces(vertices: np.ndarray, faces: np.ndarray, target_faces: int, longer_than: float = 1.0
                    ) -> tuple[np.ndarray, np.ndarray, float]:
    """Split the edges of a closed solid until it has about ``target_faces`` triangles, or
    with ``longer_than`` above 1, only its edges over that many times the length that gives so many.

    manifold3d splits every edge longer than ``longer_than * L``, with ``L`` the edge of an
    equilateral triangle of area ``surface area / target_faces``; new vertices lie on the
    old faces, so the shape and volume do not change. Long thin triangles (CAD exports) are
    split along their length first, so the result can have more triangles than asked.

    Returns:
        ``(vertices (V', 3) float64, faces (F', 3) int64, longer_than * L)``; the input
        unchanged (and ``0``) when manifold3d does not accept it as a solid.
    """
    centre = np.asarray(vertices, dtype=np.float64).mean(axis=0)  # float32 inside manifold3d:
    m = solid_of(vertices - centre, faces)  # centred, a part far from the origin keeps its detail
    if m is None:
        return vertices, faces, 0.0
    length = longer_than * float(np.sqrt(m.surface_area() / (target_faces * np.sqrt(3) / 4)))
    out = m.refine_to_length(length).to_mesh()
    return (np.asarray(out.vert_properties[:, :3], dtype=np.float64) + centre,
            np.asarray(out.tri_verts, dtype=np.int64), length)


def simplify_solid(
    vertices: np.ndarray, faces: np.ndarray, target_faces: int
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Reduce to about ``target_faces`` triangles with fast-simplification, keeping a solid.

    The result goes through a manifold3d round trip, which removes the opposite duplicate
    faces quadric decimation can leave. If the result is not a printable solid, gentler
    reductions are tried; if none works the input is returned unchanged.

    Returns:
        ``(vertices (V', 3), faces (F', 3) int64, record)`` with what was done.
    """
    v, f, record, _ = simplify_checked(vertices, faces, target_faces)
    return v, f, record


#: A decimation that leaves at most this many crossing triangle pairs (where it collapsed edges
#: across a thin fold) has them smoothed away in place rather than being redone gentler: the
#: benchmark's folded 82k-face frame, thickened as blend rebuilds frames, decimated to its
#: budget with 10 crossing pairs, and the gentler attempts and a rebuild on a coarser grid
#: took 6 s.
MEND_PAIRS = 40
#: ... moving no vertex further than this fraction of the bounding-box diagonal (about an edge
#: of a 50k-face decimation of a 100 mm part, which is what decimation itself moves the surface
#: by; the folded frame's 10 pairs: 1.7 mm of 166), or, where a move is longer, leaving no moved
#: vertex further than this from the surface before the decimation (see :func:`_mend_crossings`).
MEND_MAX_MOVE = 0.02
#: A decimation is also mended with up to this fraction of its faces crossing, if that is more
#: than :data:`MEND_PAIRS`: a warehouse shelf of 172 thin parts
#: (pybullet's kiva pod), rebuilt in its own units on a grid fine enough for its walls, decimated
#: to its 50k budget with 105 crossing pairs (0.2 %), and every gentler decimation also crossed
#: (94-209 pairs), so it came out at 270,228 faces; mended, 49,426. (Scaled to 100 mm first, as
#: ``repair`` does, its decimation to 50k crosses at 403 pairs, over this limit, and the next
#: try's 233 pairs in 195,624 faces mend only by moving a vertex 2.5 mm, 2.2 % of the diagonal,
#: over :data:`MEND_MAX_MOVE`: still 270,228 there, and 245,780 under manifold3d 4, until a
#: mend was judged by how far its moved vertices end from the undecimated surface: 145,356.)
MEND_FRACTION = 0.005


def mend_limit(faces: int) -> int:
    """The most crossing pairs a decimation of ``faces`` triangles has mended
    in place (:data:`MEND_PAIRS`, :data:`MEND_FRACTION`)."""
    return max(MEND_PAIRS, int(MEND_FRACTION * faces))


def _mend_crossings(v: np.ndarray, f: np.ndarray, check: SolidCheck,
                    surface: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, SolidCheck, int]:
    """Smooth a decimated solid's few crossing pairs in place (vertices only), changing its
    shape by no more than :data:`MEND_MAX_MOVE` of the diagonal: ``(vertices, check, pairs
    mended)``, or the input's with 0.

    The change is each vertex's move, or, where a move is longer and ``surface`` (the
    undecimated ``(vertices, faces)``) is given, how far the moved vertices end from that
    surface: smoothing mostly slides vertices along it. Sponza's 94,742-face decimation mended
    its 180 pairs by moving a vertex 2.28 % of the diagonal, yet no moved vertex ended more
    than 0.26 % from the surface it was decimated from (the decimation's own vertices lie up
    to 0.05 % from it)."""
    from .repair import untangle

    v2, left = untangle(v, f, pairs=check.crossing_pairs)
    if len(left):
        return v, check, 0
    moved = norm3(v2 - v) if len(v) else np.zeros(0)
    bound = MEND_MAX_MOVE * float(np.linalg.norm(np.ptp(v, axis=0)))
    if len(moved) and moved.max() > bound and (surface is None or _farthest(surface, v2[moved > 0]) > bound):
        return v, check, 0
    after = check_solid(v2, f, intersections=False)  # untangle's search ended exact: none cross
    if not after.printable:
        return v, check, 0
    return v2, replace(after, self_intersections=0), int(check.self_intersections)


def _farthest(surface: tuple[np.ndarray, np.ndarray], points: np.ndarray) -> float:
    """The largest distance from ``points (N, 3)`` to the triangles of ``surface``."""
    from ..geometry.metrics import nearest_on_surface

    return float(np.max(nearest_on_surface(points, *surface)[0]))


#: A body that a decimation leaves under this fraction of the input's smallest body (by
#: volume) is a sliver it pinched off, not a part: it is dropped from the result.
PINCHED_OFF_FRACTION = 1e-3


def _smallest_body(vertices, faces) -> float:
    """The smallest ``|volume|`` among the bodies (vertex-connected surfaces) of a mesh."""
    f = np.asarray(faces, dtype=np.int64)
    body = face_bodies(len(vertices), f)
    return float(np.abs(body_volumes(vertices, f, body)[unique_ints(body)]).min())


def _drop_pinched_off(v: np.ndarray, f: np.ndarray, smallest: float) -> tuple[np.ndarray, np.ndarray, int]:
    """Remove the bodies of a decimated solid under :data:`PINCHED_OFF_FRACTION` of
    ``smallest`` (the input's smallest body): ``(vertices, faces, removed)``.

    Quadric decimation collapses a thin neck to a point, and :func:`~.repair.separate_pinches`
    then parts the point, so what lay beyond the neck becomes a body of its own, often a
    tetrahedron of almost no volume. The 50k-face rebuild of Crytek's Sponza kept two of
    1.7e-8 and 2.9e-8 mm3 (its smallest part otherwise 9.3 mm3), which every frame of a blend
    from it carried; a print service counts each as a shell. The input's own small parts are
    kept: the bound is relative to the smallest of them, not to the whole.
    """
    return drop_small_bodies(v, f, lambda _: PINCHED_OFF_FRACTION * smallest)


#: A body of a closed solid smaller than a cube this fraction of the whole mesh's
#: bounding-box diagonal on a side is a speck: about 0.17 mm on a side (0.005 mm3) on a part
#: printed 100 mm across, under any printer's detail, where a print service counts it as a
#: shell of its own and slicers leave it out.
TINY_BODY_SIDE = 1e-3


def tiny_body_volume(vertices: np.ndarray) -> float:
    """The volume under which a body of a mesh with ``vertices (V, 3)`` is a speck
    (:data:`TINY_BODY_SIDE`), in the mesh's units cubed."""
    v = np.asarray(vertices, dtype=np.float64)
    diag = float(np.linalg.norm(np.ptp(v, axis=0))) if len(v) else 0.0
    return (TINY_BODY_SIDE * diag) ** 3


def drop_tiny_bodies(vertices: np.ndarray, faces: np.ndarray,
                     check: SolidCheck | None = None) -> tuple[np.ndarray, np.ndarray, int]:
    """A closed mesh without its speck bodies (vertex-connected surfaces under
    :func:`tiny_body_volume`): ``(vertices, faces, removed)``, the input itself when there are
    none or every body is one (a part that small is the part). A speck of void (a cavity's
    wall) goes too, filling it. ``check``: the mesh's :func:`check_solid`, whose count of
    surfaces spares a mesh of one surface the search (12 ms on a 20k-face frame)."""
    if len(faces) == 0 or (check is not None and check.surfaces == 1):
        return vertices, faces, 0
    bound = tiny_body_volume(vertices)
    return drop_small_bodies(vertices, faces, lambda _: bound)


def tiny_bodies(vertices: np.ndarray, faces: np.ndarray) -> int:
    """How many bodies of a closed mesh :func:`drop_tiny_bodies` would remove."""
    return drop_tiny_bodies(vertices, faces)[2]


#: A decimation that kept a solid only gentler than asked (so over budget) is decimated again
#: from its result, at most this many stages in all, ...
SIMPLIFY_STAGES = 4
#: ... while each stage removes at least this share of its input's faces. The kiva shelf's
#: 274,082-face level set (at 100 mm): 50k crossed at 403 pairs, so 145,356 faces, then 96,836,
#: then 44,904 (its surface within 0.57 % of the diagonal of the level set's, 0.02 % on average).
SIMPLIFY_STAGE_GAIN = 0.15


def simplify_checked(vertices, faces, target_faces: int, attempts: int = 4, mend_up_to: int | None = None,
                     genus: int | None = None):
    """:func:`simplify_solid`, also returning the :class:`SolidCheck` of a simplified
    result (``None`` when nothing was simplified), so callers need not check it again.
    ``attempts``: how many ever gentler reductions are tried before giving up.
    ``mend_up_to``: the most crossing pairs of a decimation mended in place (default
    :func:`mend_limit`; a caller whose input may cross already passes :data:`MEND_PAIRS`, as
    those crossings are the input's, not the decimation's).

    A decimation that kept a solid only at a gentler reduction (over ``target_faces``) is
    decimated again from its own result (:data:`SIMPLIFY_STAGES`, :data:`SIMPLIFY_STAGE_GAIN`):
    a decimation crosses where it collapses edges across a thin wall, and from an already
    coarser solid the same reduction collapses fewer of them at once. Every stage's mend is
    judged against the input's surface, and its slivers against the input's smallest body.
    ``genus``: the input's (its check's), when the caller knows it; a result of another genus is
    kept (it is a solid) but recorded as ``genus_from`` and ``genus_to``: a decimation can close
    holes narrower than its edges (two 1.2-1.6 mm holes of a 60 mm plate decimated from 22,528
    faces for a budget of 5,000), and the user should hear of it."""
    n = len(faces)
    if n <= target_faces:
        return vertices, faces, {"simplified": False}, None
    surface = (vertices, faces)
    smallest = _smallest_body(vertices, faces)
    v, f, record, check = _decimate_checked(vertices, faces, target_faces, attempts, mend_up_to, surface, smallest)
    if check is None:
        return vertices, faces, {"simplified": False, "reason": "every simplification broke the solid"}, None
    stages = 1
    while stages < SIMPLIFY_STAGES and len(f) > target_faces:
        v2, f2, more, check2 = _decimate_checked(v, f, target_faces, attempts, None, surface, smallest)
        if check2 is None or len(f2) >= len(f):
            break
        small_gain = len(f2) > (1.0 - SIMPLIFY_STAGE_GAIN) * len(f)
        v, f, check, stages = v2, f2, check2, stages + 1
        for key in ("crossings_smoothed", "pinched_off_bodies_dropped"):
            if more.get(key):
                record[key] = record.get(key, 0) + more[key]
        if small_gain:  # kept, but the next stage would gain as little for as much time
            break
    if stages > 1:
        record.update(to_faces=int(len(f)), stages=stages)
    if genus is not None and check.genus != genus:
        record.update(genus_from=int(genus), genus_to=int(check.genus))
    return v, f, record, check


def _decimate_checked(vertices, faces, target_faces: int, attempts: int, mend_up_to: int | None,
                      surface: tuple[np.ndarray, np.ndarray], smallest: float):
    """One stage of :func:`simplify_checked`: decimations ever gentler until one keeps a
    printable solid, ``(vertices, faces, record, check)``, or the input with ``check`` ``None``."""
    n = len(faces)
    reduction = 1.0 - target_faces / n
    for attempt in range(attempts):
        v2, f2 = fast_simplification.simplify(
            np.asarray(vertices, dtype=np.float32), np.asarray(faces, dtype=np.int32),
            target_reduction=reduction,
        )
        m = solid_of(v2, f2)
        if m is not None:
            from .repair import separate_pinches

            out = without_degenerates(m).to_mesh()
            f3 = np.asarray(out.tri_verts, dtype=np.int64)
            # collapses place the copies of a separated pinch back on one point (both quadrics'
            # best point is where the sheets meet): a reader would weld them into a 4-face edge
            v3, _ = separate_pinches(np.asarray(out.vert_properties[:, :3], dtype=np.float64), f3)
            v3, f3, pinched_off = _drop_pinched_off(v3, f3, smallest)
            check = check_solid(v3, f3)
            mended = 0
            limit = mend_limit(len(f3)) if mend_up_to is None else mend_up_to
            if not check.printable and check.closed_outward and 0 < (check.self_intersections or 0) <= limit:
                v3, check, mended = _mend_crossings(v3, f3, check, surface=surface)
            if check.printable:
                record = {"simplified": True, "from_faces": n, "to_faces": int(len(f3)),
                          "reduction": round(reduction, 4), "attempts": attempt + 1}
                if mended:
                    record["crossings_smoothed"] = mended
                if pinched_off:
                    record["pinched_off_bodies_dropped"] = pinched_off
                return v3, f3, record, check
        reduction *= 0.5
    return vertices, faces, {}, None


def surface_ray_distances(vertices: np.ndarray, faces: np.ndarray, samples: int = 2048, seed: int = 0,
                          *, both_ways: bool = False, facing: bool = False):
    """From area-uniform surface samples, the distance along each sample's face normal to the
    next surface: inward (against the normal: a wall's thickness), or with ``both_ways`` the
    nearer of inward and outward (a wall's thickness or a gap's width, whichever is less, and
    orientation-free). ``(S,) float64``, ``inf`` where a ray meets nothing. With ``facing``
    (inward rays only), also ``(S,) float64``: the cosine between each sample's normal and that
    of the face its ray meets (-1: a face looking straight back, the far side of a wall; 1
    where the ray meets nothing).

    Rays are cast all at once (point-cloud-utils' Embree intersector): 2,048 take a few
    milliseconds.
    """
    import point_cloud_utils as pcu

    from ..geometry.sampling import SurfaceSampler

    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    face, w = SurfaceSampler(v, f).barycentric(samples, np.random.default_rng(seed))
    tri = v[f[face]]
    pts = np.einsum("nk,nkd->nd", w, tri)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    centre = v.mean(axis=0)  # Embree works in float32: intersect near the origin
    eps = 1e-5 * float(np.ptp(v, axis=0).max())
    signs = (-1.0, 1.0) if both_ways else (-1.0,)
    d = np.concatenate([sign * n for sign in signs])  # one intersector for all the rays
    origin = np.tile(pts - centre, (len(signs), 1)) + eps * d
    hit, _, t = pcu.ray_mesh_intersection(
        np.ascontiguousarray(v - centre, dtype=np.float32), np.ascontiguousarray(f, dtype=np.int32),
        np.ascontiguousarray(origin, dtype=np.float32), np.ascontiguousarray(d, dtype=np.float32))
    t = np.asarray(t, dtype=np.float64).reshape(len(signs), -1) + eps
    hit = np.asarray(hit).reshape(len(signs), -1)
    met = np.isfinite(t) & (hit >= 0)
    t[~met] = np.inf
    if not facing or both_ways:
        return t.min(axis=0)
    met_faces = f[hit[0][met[0]]]  # the normals of the faces met only (2,048, not every face)
    far = np.cross(v[met_faces[:, 1]] - v[met_faces[:, 0]], v[met_faces[:, 2]] - v[met_faces[:, 0]])
    cos = np.ones(len(n))
    cos[met[0]] = np.einsum("ij,ij->i", n[met[0]], far) / np.maximum(np.linalg.norm(far, axis=1), 1e-300)
    return t[0], cos
