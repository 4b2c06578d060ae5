"""Turn downloaded triangle soups into indexed, consistently wound meshes.

Real files rarely arrive clean: STL exports repeat every vertex per triangle (often with
float noise), textured OBJ files split vertices along UV seams, and CAD exporters leave
degenerate slivers and duplicated faces. :func:`clean_mesh` fixes what can be fixed without
changing the shape.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ..errors import InputError
from ._arrays import any3, unique_ints
from .metrics import corner_set_keys
from .sampling import face_areas

#: Vertices closer than this fraction of the bounding-box diagonal are merged.
MERGE_TOLERANCE = 1e-6


@dataclass
class CleanReport:
    """What :func:`clean_mesh` changed.

    Attributes:
        merged_vertices: vertices merged into a neighbour within the tolerance.
        degenerate_faces: faces dropped because two corners coincide or area is zero.
        flipped_caps: zero-area faces removed by an edge flip instead (see :func:`flip_caps`).
        duplicate_faces: faces dropped because another face has the same corners.
        unreferenced_vertices: vertices dropped because no face uses them.
        flipped_faces: faces whose winding was reversed to agree with their neighbours
            and point outward.
        bodies: connected components after cleaning.
        watertight: every edge is shared by exactly two faces after cleaning.
        winding_consistent: every edge shared by exactly two faces runs opposite ways in them
            (trimesh's ``is_winding_consistent``, from the same edge table).
    """

    merged_vertices: int = 0
    degenerate_faces: int = 0
    flipped_caps: int = 0
    duplicate_faces: int = 0
    unreferenced_vertices: int = 0
    flipped_faces: int = 0
    bodies: int = 0
    watertight: bool = False
    winding_consistent: bool = False

    def as_dict(self) -> dict:
        """Plain-dict form for JSON reports."""
        return asdict(self)


#: rows of a vertex array looked at for repeats (see :func:`_merge_close`)
_SOUP_PROBE = 4096


def _merge_close(vertices: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Merge vertices within ``tol`` of each other (transitively).

    Returns ``(new_vertices (V', 3), old_to_new (V,) int64)``; each merged cluster is
    represented by its lowest-index member, so results do not depend on float summation.
    """
    n = len(vertices)
    if tol <= 0:
        # exact duplicates are still merged
        _, first, inverse = np.unique(vertices, axis=0, return_index=True, return_inverse=True)
        order = np.argsort(first)
        remap = np.empty_like(order)
        remap[order] = np.arange(len(order))
        return vertices[np.sort(first)], remap[inverse.ravel()].astype(np.int64)
    # a triangle soup (STL) repeats each vertex about 6 times: there the KD-tree is built on
    # the distinct positions only (983,040 corners of a 327,680-face STL: 0.96 s -> 0.41 s);
    # sorting the rows to find them would cost a welded mesh more than it saves (0.11 ->
    # 0.19 s at 163,842 vertices), so it is done where the first rows repeat
    head = vertices[:_SOUP_PROBE]
    if len(head) > 1 and len(np.unique(head, axis=0)) < 0.9 * len(head):
        first, group = _distinct_rows(vertices)
    else:
        first, group = np.arange(n), np.arange(n)
    pairs = cKDTree(vertices[first]).query_pairs(tol, output_type="ndarray")
    if len(pairs) == 0 and len(first) == n:  # no two vertices within tol, so none coincide either
        return vertices.copy(), np.arange(n, dtype=np.int64)
    if len(pairs):
        graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(first), len(first)))
        labels = connected_components(graph, directed=False)[1][group]
    else:
        labels = group
    # representative = first vertex of each label, in order of first appearance
    _, first = np.unique(labels, return_index=True)
    order = np.argsort(first)
    label_to_new = np.empty(len(first), dtype=np.int64)
    label_to_new[order] = np.arange(len(first))
    old_to_new = label_to_new[labels]
    return vertices[np.sort(first)], old_to_new


def _distinct_rows(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``points (V, 3)``'s distinct rows (``-0.0`` equal to ``0.0``): ``(first (U,)``, the
    lowest index of each, ``group (V,)``, each row's distinct row as an index into ``first)``."""
    order = np.lexsort(points.T[::-1])  # stable: the lowest index leads each run of equal rows
    ranked = points[order]
    starts = np.ones(len(points), dtype=bool)
    np.any(ranked[1:] != ranked[:-1], axis=1, out=starts[1:])
    group = np.empty(len(points), dtype=np.int64)
    group[order] = np.cumsum(starts) - 1
    return order[starts], group


def weld(vertices: np.ndarray, faces: np.ndarray, tolerance: float = MERGE_TOLERANCE):
    """Faces re-indexed onto merged vertices, as a reader of the written file would see them.

    Coordinates are rounded to float32 (what STL stores) and vertices within
    ``tolerance`` of the bounding-box diagonal are merged. Returns
    ``(vertices (V', 3) float64, faces (F, 3) int64)``; no face is removed.
    """
    v = np.asarray(vertices, dtype=np.float32).astype(np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if len(v) == 0:
        return v, f
    diag = float(np.linalg.norm(np.ptp(v, axis=0)))
    v_new, remap = _merge_close(v, tolerance * diag)
    return v_new, remap[f]


def _agree_winding(mesh: trimesh.Trimesh) -> np.ndarray:
    """``mesh``'s faces ``(F, 3) int64`` with neighbours wound alike: trimesh's
    ``repair.fix_winding``, the same faces turned, without its numpy calls for every face.

    The traversal is trimesh's own (networkx's breadth-first tree of the face adjacency, from
    the face it starts each part at), so a part that cannot be wound consistently (a Moebius
    band, sheets meeting at edges of four faces) comes out as it did; whether a face is turned
    is then one vectorised test per tree edge (it runs the shared edge the same way as the face
    it was reached from, after that one's own turn), where trimesh calls ``group_rows`` for each:
    11.4 of the 12.8 s it took to read a 124k-face scene of 5,062 pieces (pybullet's samurai
    monastery).
    """
    import networkx as nx

    f = np.asarray(mesh.faces, dtype=np.int64)
    if len(f) == 0 or mesh.is_winding_consistent:
        return f.copy()
    pairs = np.asarray(mesh.face_adjacency, dtype=np.int64)
    if len(pairs) == 0:
        return f.copy()
    graph = nx.from_edgelist(pairs.tolist())
    tree = []
    for part in nx.connected_components(graph):
        sub = graph.subgraph(part)
        tree.extend(nx.bfs_edges(sub, next(iter(sub.nodes()))))
    parent, child = np.array(tree, dtype=np.int64).reshape(-1, 2).T
    # the edge each tree pair shares: the one of the parent's three that the child also has
    corners = f[parent]
    edges = np.stack([corners, np.roll(corners, -1, axis=1)], axis=2)  # (P, 3, 2) parent's edges, as run
    kid = f[child]
    has = np.zeros(edges.shape[:2], dtype=bool)
    same_way = np.zeros(edges.shape[:2], dtype=bool)
    for k in range(3):  # the child's edge k, as it runs
        a, b = kid[:, k, None], kid[:, (k + 1) % 3, None]
        same_way |= (edges[..., 0] == a) & (edges[..., 1] == b)
        has |= ((edges[..., 0] == a) & (edges[..., 1] == b)) | ((edges[..., 0] == b) & (edges[..., 1] == a))
    first = np.argmax(has, axis=1)  # trimesh takes the first shared edge
    rows = np.arange(len(parent))
    disagree = has[rows, first] & same_way[rows, first]
    flip = np.zeros(len(f), dtype=bool)
    for p, c, d in zip(parent.tolist(), child.tolist(), disagree.tolist()):  # parents come first
        flip[c] = flip[p] ^ d
    out = f.copy()
    out[flip] = out[flip][:, ::-1]
    return out


def _cyclic_parity(f: np.ndarray) -> np.ndarray:
    """+1 for faces whose corners are an even rotation of their sorted order, -1 if odd."""
    order = np.argsort(f, axis=1)
    # the parity of a permutation of 3: even iff it is a rotation of (0, 1, 2)
    even = ((order[:, 1] - order[:, 0]) % 3 == 1) & ((order[:, 2] - order[:, 1]) % 3 == 1)
    return np.where(even, 1.0, -1.0)


def _orient_bodies(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, int, bool, bool]:
    """Turn every closed, consistently wound body outward, but those inside another body (a
    hollow part's cavity), which keep their winding relative to it: ``(faces, bodies,
    watertight, winding_consistent)``.

    The same rule as trimesh's ``fix_inversion(multibody=True)``, vectorised, with the body
    count and watertightness (which took trimesh two more passes) from the same edge table:
    2.1 s -> 1.0 s on an 871k-face scan. Bodies are groups of faces joined by
    edges that exactly two faces share; a body of at least 4 faces whose every edge (counted
    within the body) has exactly two faces, wound oppositely, is reversed if its signed
    volume is negative. Anything else is left as it is (flipping it could only make it worse).
    ``watertight``: every edge of the whole mesh has exactly two faces; ``winding_consistent``:
    every edge with two faces runs opposite ways in them (turning whole bodies keeps that).
    """
    n_faces, n = len(f), int(f.max()) + 1
    u, w = f.ravel(), f[:, [1, 2, 0]].ravel()  # directed edges, 3 per face
    face = np.repeat(np.arange(n_faces), 3)
    key = np.minimum(u, w) * n + np.maximum(u, w)
    order = np.argsort(key, kind="stable")
    sorted_key = key[order]
    start = np.flatnonzero(np.r_[True, sorted_key[1:] != sorted_key[:-1]])
    count = np.diff(np.r_[start, len(key)])
    watertight = bool((count == 2).all())
    pair = start[count == 2]  # edges joining exactly two faces: the adjacency
    a, b = face[order[pair]], face[order[pair + 1]]
    forward_all = u < w
    consistent = bool((forward_all[order[pair]] != forward_all[order[pair + 1]]).all())
    graph = coo_matrix((np.ones(len(a), dtype=np.int8), (a, b)), shape=(n_faces, n_faces))
    bodies, label = connected_components(graph, directed=False)
    # per body: every edge (keyed by body too) must have two faces, in opposite directions
    edge_id = np.empty(len(key), dtype=np.int64)
    edge_id[order] = np.repeat(np.arange(len(start)), count)
    body_key = label[face].astype(np.int64) * len(start) + edge_id
    order = np.argsort(body_key, kind="stable")
    sorted_key = body_key[order]
    start = np.flatnonzero(np.r_[True, sorted_key[1:] != sorted_key[:-1]])
    count = np.diff(np.r_[start, len(body_key)])
    forward = (u < w)[order]
    two = count == 2
    bad = ~two
    bad[two] = forward[start[two]] == forward[start[two] + 1]  # same direction: not wound
    edge_body = label[face[order[start]]]
    closed = np.bincount(edge_body, weights=bad, minlength=bodies) == 0
    closed &= np.bincount(label, minlength=bodies) >= 4
    tri = v[f]
    volume = np.bincount(label, weights=np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])),
                         minlength=bodies)
    # a body inside another keeps its winding relative to it (a cavity faces the other way)
    holder = _holders(v, f, label, closed)
    turn = closed & (volume < 0)
    for body in sorted(np.flatnonzero(holder >= 0), key=lambda b: _depth(holder, b)):
        turn[body] = turn[holder[body]]
    flip = turn[label]
    out = f.copy()
    out[flip] = out[flip][:, ::-1]
    return out, int(bodies), watertight, consistent


#: Above this many bodies the nesting test is skipped and every closed one is turned outward.
MAX_NESTING_BODIES = 2000


def _depth(holder: np.ndarray, body: int) -> int:
    """How many bodies hold ``body``, one inside the next."""
    depth = 0
    while holder[body] >= 0:
        body, depth = int(holder[body]), depth + 1
    return depth


def _holders(v: np.ndarray, f: np.ndarray, label: np.ndarray, closed: np.ndarray) -> np.ndarray:
    """Per body: the innermost body it lies inside (-1 for none), for closed bodies (up to 8
    of their vertices, spread over them, all have winding number over 1/2 with respect to
    the other body, which may have holes: a scanned hollow part's outer wall). Such a body
    keeps its winding relative to the one holding it: a hollow part's cavity faces inward,
    and turning it outward (as every body was) filled the hollow (a 0.8 mm shell read as two
    overlapping balls)."""
    holder = np.full(len(closed), -1, dtype=np.int64)
    sizes = np.bincount(label, minlength=len(closed))
    ids = np.flatnonzero(sizes >= 4)  # bodies that can hold others
    if not closed.any() or len(ids) < 2 or len(ids) > MAX_NESTING_BODIES:
        return holder
    corner_body = np.repeat(label, 3)
    corners = f.ravel()
    lo = np.full((len(closed), 3), np.inf)
    hi = np.full((len(closed), 3), -np.inf)
    np.minimum.at(lo, corner_body, v[corners])
    np.maximum.at(hi, corner_body, v[corners])
    inside_box = ((lo[ids][:, None] >= lo[ids][None]) & (hi[ids][:, None] <= hi[ids][None])).all(axis=2)
    np.fill_diagonal(inside_box, False)  # [i, j]: body ids[i]'s box lies in body ids[j]'s
    inside_box &= closed[ids][:, None]  # only closed bodies are turned, so only they are asked
    if not inside_box.any():
        return holder
    import point_cloud_utils as pcu

    order = np.argsort(label, kind="stable")
    first = np.searchsorted(label[order], np.arange(len(closed)))
    box_volume = np.prod(hi - lo, axis=1)
    def picks(body: int) -> np.ndarray:  # up to 8 vertices spread over the body
        faces = order[first[body]:first[body] + sizes[body]]
        return f[faces[np.linspace(0, len(faces) - 1, min(8, len(faces))).astype(int)], 0]

    for j in sorted(np.flatnonzero(inside_box.any(axis=0)), key=lambda j: -box_volume[ids[j]]):
        container = order[first[ids[j]]:first[ids[j]] + sizes[ids[j]]]
        held = np.flatnonzero(inside_box[:, j])
        points = [picks(ids[i]) for i in held]
        w = pcu.triangle_soup_fast_winding_number(  # every candidate's points in one query
            np.ascontiguousarray(v, dtype=np.float64), np.ascontiguousarray(f[container], dtype=np.int64),
            np.ascontiguousarray(v[np.concatenate(points)], dtype=np.float64))
        inside = np.abs(np.asarray(w, dtype=np.float64).reshape(-1)) > 0.5
        ends = np.cumsum([len(p) for p in points])
        for i, chunk in zip(held, np.split(inside, ends[:-1])):
            if chunk.all():
                holder[ids[i]] = ids[j]  # containers go largest first, so the last is innermost
    return holder


#: A face whose corners span less than this times the squared bounding-box diagonal (twice
#: its area) has no area: its corners lie on one line.
ZERO_AREA = 1e-12


def repeated_corners(faces: np.ndarray) -> np.ndarray:
    """``(F,) bool``: faces ``(F, 3)`` with a corner index repeated (collapsed to a line or a point)."""
    f = np.asarray(faces)
    return (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])


def _doubled_areas(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """``(F,)`` twice each face's area (its corners' cross product): what :data:`ZERO_AREA` bounds."""
    return 2.0 * face_areas(v, f)


def flip_caps(vertices: np.ndarray, faces: np.ndarray, tolerance: float = ZERO_AREA) -> tuple[np.ndarray, int]:
    """Remove "caps" by edge flips: ``(faces (F, 3) int64, flipped)``.

    A cap is a face of three distinct corners on one line (its area under ``tolerance`` times
    the squared diagonal): the middle corner lies on the long edge, where a CAD exporter or a
    boolean cut put a vertex of the next strip (a T-junction). Dropping it, as a reader may,
    opens a slit; flipping the long edge with the face beyond it splits that face at the middle
    corner instead, so the surface is the same point for point and stays closed. A cap is left
    as it is where its long edge has no single face beyond it, that face is a cap too, the
    new edge exists already, or a new face would have no area either.
    """
    faces, flipped, _ = _flip_caps(vertices, faces, tolerance)
    return faces, flipped


def _flip_caps(vertices: np.ndarray, faces: np.ndarray, tolerance: float) -> tuple[np.ndarray, int, np.ndarray]:
    """:func:`flip_caps`, with the result's doubled face areas ``(F,)`` (see :func:`_doubled_areas`)."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.array(faces, dtype=np.int64)
    if len(f) == 0:
        return f, 0, np.empty(0)
    limit = tolerance * float(np.ptp(v, axis=0) @ np.ptp(v, axis=0))
    n = len(v)
    flipped = 0
    areas = _doubled_areas(v, f)  # kept up to date as faces are flipped (a flip keeps the rest)
    for _ in range(4):  # a flip can leave a cap on the far side: a few rounds
        caps = np.flatnonzero(~repeated_corners(f) & (areas <= limit))
        if len(caps) == 0:
            break
        directed = np.concatenate([f[:, 0] * n + f[:, 1], f[:, 1] * n + f[:, 2], f[:, 2] * n + f[:, 0]])
        order = np.argsort(directed, kind="stable")
        sorted_keys = directed[order]
        undirected = np.sort(np.minimum(directed // n, directed % n) * n + np.maximum(directed // n, directed % n))
        busy = np.zeros(len(f), dtype=bool)
        done = 0
        for i in caps:
            if busy[i]:
                continue
            tri = v[f[i]]
            lengths = [np.sum((tri[(k + 1) % 3] - tri[k]) ** 2) for k in range(3)]
            k = int(np.argmax(lengths))  # the long edge: corner k -> k + 1
            a, b, c = f[i, k], f[i, (k + 1) % 3], f[i, (k + 2) % 3]
            lo, hi = np.searchsorted(sorted_keys, [b * n + a, b * n + a + 1])
            if hi - lo != 1:
                continue
            j = int(order[lo] % len(f))
            if busy[j] or j == i:
                continue
            d = int(next(x for x in f[j] if x != a and x != b))
            key = min(c, d) * n + max(c, d)
            at = np.searchsorted(undirected, key)
            if d == c or (at < len(undirected) and undirected[at] == key):
                continue
            new = np.array([[a, d, c], [d, b, c]], dtype=np.int64)
            new_areas = _doubled_areas(v, new)
            if np.any(new_areas <= limit):
                continue
            f[i], f[j] = new
            areas[[i, j]] = new_areas
            busy[[i, j]] = True
            done += 1
        flipped += done
        if done == 0:
            break
    return f, flipped, areas


def clean_mesh(mesh: trimesh.Trimesh, *, name: str = "mesh", tolerance: float = MERGE_TOLERANCE):
    """Merge close vertices, drop bad faces, and wind every body consistently outward.

    Args:
        mesh: input mesh; not modified.
        name: how the mesh is named in error messages.
        tolerance: merge distance as a fraction of the bounding-box diagonal.

    Returns:
        ``(cleaned, report)``: a new :class:`trimesh.Trimesh` and a :class:`CleanReport`.

    Raises:
        InputError: the mesh has no extent (all vertices at one point) or no faces with
            area survive cleaning.
    """
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    used = unique_ints(f)
    diag = float(np.linalg.norm(np.ptp(v[used], axis=0)))
    if not diag > 0:
        raise InputError(f"{name}: all vertices are at one point; the mesh has no extent")
    report = CleanReport()

    v_new, remap = _merge_close(v, tolerance * diag)
    report.merged_vertices = int(len(v) - len(v_new))
    f = remap[f]

    # degenerate: repeated corner or (numerically) zero area; a zero-area face of three
    # distinct corners is first flipped away where that keeps the surface as it is
    f, report.flipped_caps, areas = _flip_caps(v_new, f, ZERO_AREA)
    repeated = repeated_corners(f)
    zero_area = areas <= (ZERO_AREA * diag * diag)
    bad = repeated | zero_area
    report.degenerate_faces = int(bad.sum())
    f = f[~bad]
    if len(f) == 0:
        raise InputError(f"{name}: no faces with area; the mesh is flat or degenerate")

    # duplicates: same corner set. Same winding: keep the first. Opposite winding (a
    # back-to-back "fin" with no volume): drop both.
    key = corner_set_keys(f, len(v_new))
    _, first, inverse, counts = np.unique(key, return_index=True, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    parity = _cyclic_parity(f)
    parity_sum = np.bincount(inverse, weights=parity, minlength=len(first))
    fin = (counts[inverse] > 1) & (np.abs(parity_sum[inverse]) < counts[inverse])
    keep = np.zeros(len(f), dtype=bool)
    keep[first] = True
    keep &= ~fin
    report.duplicate_faces = int(len(f) - keep.sum())
    f = f[keep]
    if len(f) == 0:
        # (only back-to-back pairs empty it: a group of same-wound copies keeps its first)
        raise InputError(f"{name}: every face has a twin on the same corners facing the other way (a flat "
                         "shape whose two sides lie on each other: no thickness, nothing to print)")

    used = unique_ints(f)
    report.unreferenced_vertices = int(len(v_new) - len(used))
    compact = np.full(len(v_new), -1, dtype=np.int64)
    compact[used] = np.arange(len(used))
    v_new = v_new[used]
    f = compact[f]

    out = trimesh.Trimesh(vertices=v_new, faces=f, process=False, validate=False)
    oriented, report.bodies, report.watertight, report.winding_consistent = _orient_bodies(
        v_new, _agree_winding(out))  # neighbours agree, then every closed body outward
    if not report.watertight:
        oriented = _turn_open_bodies_outward(v_new, oriented)
    report.flipped_faces = int(any3(oriented != f).sum())
    out = trimesh.Trimesh(vertices=v_new, faces=oriented, process=False, validate=False)
    return out, report


def _turn_open_bodies_outward(v: np.ndarray, f: np.ndarray, samples: int = 4000) -> np.ndarray:
    """Turn the bodies of an open surface that are wound inside out: ``faces (F, 3)``.

    A closed body is turned by its signed volume (:func:`_orient_bodies`); an open one has no
    volume to go by, but the whole surface's generalized winding number at its points does:
    about 1/2 on a body wound outward (less its holes' share), -1/2 inward, 0 on a sheet
    with nothing behind it (:func:`~sculpt_cli.geometry.sampling.body_windings`). A body
    whose median is under ``-FLAT_SHEET_WINDING`` (-0.1) is turned; a flat sheet is left. A
    downloaded Utah teapot of open patches, every face wound inward, read -0.46 to -0.52 on
    its bodies and was refused by repair as enclosing nothing; inward balls and tori with a
    third of their faces gone read -0.33 to -0.37, and are now rebuilt as the same bodies
    wound outward are. Only asked when the surface's signed volume is negative, so an
    outward mesh pays nothing."""
    tri = v[f]
    if np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() >= 0:
        return f
    from .sampling import FLAT_SHEET_WINDING, SurfaceSampler, body_windings, face_bodies, unit_normals

    sampler = SurfaceSampler(v, f)
    point_faces, weights = sampler.barycentric(samples, np.random.default_rng(0))
    median = body_windings(v, f, sampler.points(point_faces, weights), point_faces, unit_normals(v, f)[point_faces])
    body = face_bodies(len(v), f)  # as body_windings groups them
    inward = unique_ints(body[point_faces][median < -FLAT_SHEET_WINDING])
    if len(inward) == 0:
        return f
    out = f.copy()
    turn = np.isin(body, inward)
    out[turn] = out[turn][:, ::-1]
    return out
