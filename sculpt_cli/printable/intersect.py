"""Self-intersecting triangle pairs: a vectorised grid broad phase and exact segment tests.

manifold3d accepts self-intersecting meshes without complaint, so printability needs its
own check. Two triangles that share a vertex are neighbours and are not tested (a fold at a
shared vertex is caught by the flipped-face metric instead).

Narrow phase: two non-coplanar triangles intersect iff an edge of one crosses the other
(the intersection segment's ends lie on edges). Each candidate pair is thus six
segment-triangle tests (Moller-Trumbore), all vectorised. Coplanar overlaps, and crossings
that fall exactly on edges or vertices of both triangles (a measure-zero, symmetric
coincidence), are not reported.
"""

from __future__ import annotations

import numpy as np

from ..geometry._arrays import all3, any3, max3, min3, norm3, unique_ints

#: Relative tolerance: contacts closer than this (in barycentric / segment units) do not count.
EPS = 1e-9


def _segment_hits_triangle(s0, s1, a, e1, e2, e12) -> np.ndarray:
    """``(K,) bool``: segment ``s0 -> s1`` crosses the interior of the triangle with corner
    ``a`` and edges ``e1 = b - a``, ``e2 = c - a`` (all ``(K, 3)``; ``e12 (K,)``: ``|e1| |e2|``,
    which the three segment tests against one triangle share)."""
    d = s1 - s0
    p = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, p)
    scale = e12 * norm3(d)
    ok = np.abs(det) > 1e-12 * np.maximum(scale, 1e-300)
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    tv = s0 - a
    u = np.einsum("ij,ij->i", tv, p) * inv
    q = np.cross(tv, e1)
    v = np.einsum("ij,ij->i", d, q) * inv
    t = np.einsum("ij,ij->i", e2, q) * inv
    return ok & (u > EPS) & (v > EPS) & (u + v < 1 - EPS) & (t > EPS) & (t < 1 - EPS)


def triangles_intersect(tri_a: np.ndarray, tri_b: np.ndarray) -> np.ndarray:
    """``(K,) bool`` for pairs of triangles ``tri_a (K, 3, 3)`` and ``tri_b (K, 3, 3)``.

    Pairs where one triangle lies clearly on one side of the other's plane cannot cross and
    skip the six segment tests (on a clean mesh that is nearly every candidate pair).
    """
    hit = np.zeros(len(tri_a), dtype=bool)
    todo = np.flatnonzero(~_separated(tri_a, tri_b))
    todo = todo[~_separated(tri_b[todo], tri_a[todo])]
    if len(todo) == 0:
        return hit
    hit[todo] = _edges_cross(tri_a[todo], tri_b[todo])
    return hit


def _edges_cross(tri_a: np.ndarray, tri_b: np.ndarray) -> np.ndarray:
    """``(K,) bool``: an edge of one triangle crosses the other (the six exact tests)."""
    found = np.zeros(len(tri_a), dtype=bool)
    for s, t in ((tri_a, tri_b), (tri_b, tri_a)):
        a = t[:, 0]
        e1, e2 = t[:, 1] - a, t[:, 2] - a
        e12 = norm3(e1) * norm3(e2)
        for i, j in ((0, 1), (1, 2), (2, 0)):
            found |= _segment_hits_triangle(s[:, i], s[:, j], a, e1, e2, e12)
    return found


#: Relative margin of the plane test: a corner nearer the other plane than this (times the
#: pair's size) leaves the pair to the exact segment tests.
_PLANE_MARGIN = 1e-7


def _separated(tri: np.ndarray, other: np.ndarray) -> np.ndarray:
    """``(K,) bool``: all corners of ``other (K, 3, 3)`` lie strictly on one side of the
    plane of ``tri (K, 3, 3)``, by more than a relative margin, so no edge of either can
    cross the other's interior. Degenerate ``tri`` (no plane) never counts as separated."""
    a = tri[:, 0]
    n = np.cross(tri[:, 1] - a, tri[:, 2] - a)
    d = np.einsum("kij,kj->ki", other - a[:, None, :], n)  # (K, 3) signed, times |n|
    size = max3(max3(np.abs(other - a[:, None, :])))
    tol = _PLANE_MARGIN * np.sqrt(np.einsum("ij,ij->i", n, n)) * size
    return (tol > 0) & ((min3(d) > tol) | (max3(d) < -tol))


def _grid_entries(clo: np.ndarray, span: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every (box, cell) incidence of boxes with low cells ``clo (B, 3)`` spanning ``span
    (B, 3)`` cells: ``owner (E,)``, ``cells (E, 3)`` and a 3-bit tag per entry whose bit k says
    the cell is the box's low cell along axis k (see :func:`_candidate_pairs`)."""
    count = span.prod(axis=1)
    owner = np.repeat(np.arange(len(clo)), count)
    local = np.arange(len(owner)) - np.repeat(np.cumsum(count) - count, count)
    sx, sy = span[owner, 0], span[owner, 1]
    offset = np.stack([local % sx, (local // sx) % sy, local // (sx * sy)], axis=1)
    low = offset == 0
    bits = (low[:, 0] | (low[:, 1] << 1) | (low[:, 2] << 2)).astype(np.uint8)
    return owner, clo[owner] + offset, bits


def _cell_keys(cells: np.ndarray, dims: np.ndarray) -> np.ndarray:
    """``(E,)`` one integer per grid cell ``cells (E, 3)`` of a grid ``dims (3,)`` cells wide."""
    return (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]


def _boxes_meet(a: np.ndarray, b: np.ndarray, lo_t: np.ndarray, hi_t: np.ndarray):
    """The pairs of faces ``(a, b)`` whose boxes overlap, tested one axis at a time on the
    survivors; ``lo_t``, ``hi_t``: ``(3, F)`` box corners."""
    for k in range(3):
        keep = (lo_t[k][a] <= hi_t[k][b]) & (lo_t[k][b] <= hi_t[k][a])
        a, b = a[keep], b[keep]
    return a, b


def _apart(a: np.ndarray, b: np.ndarray, faces: np.ndarray):
    """The pairs of faces ``(a, b)`` that share no vertex (neighbours touch, they do not cross)."""
    fa, fb = faces[a], faces[b]
    shares = any3((fa[:, 0:1] == fb) | (fa[:, 1:2] == fb) | (fa[:, 2:3] == fb))
    return a[~shares], b[~shares]


def _candidate_pairs(lo: np.ndarray, hi: np.ndarray, faces: np.ndarray, cell: float,
                     max_pairs: int, hot: np.ndarray | None = None) -> np.ndarray:
    """Unique ``(P, 2)`` pairs of faces that share no vertex and whose AABBs overlap, via a
    uniform grid; with ``hot`` (``(F,) bool``), only the pairs with a hot face, formed only
    in the cells that hold one.

    Each box is entered in every cell it touches; a pair is kept only in the cell that
    holds the low corner of the two boxes' overlap, so no pair is produced twice. That cell
    is the per-axis maximum of the two boxes' low cells (``floor`` is monotonic), found from
    one 3-bit tag per entry. All of a cell's pairs are formed at once (in chunks); the
    box-overlap test runs first, one axis at a time, and the shared-vertex test last, on the
    few pairs left (on an 8.6k-face blend frame: 362k raw pairs, 213k in their own cell, 71k
    with overlapping boxes, 16k of those not neighbours).
    """
    origin = lo.min(axis=0)
    clo = np.floor((lo - origin) / cell).astype(np.int64)
    chi = np.floor((hi - origin) / cell).astype(np.int64)
    dims = chi.max(axis=0) + 1

    span = chi - clo + 1
    if span.prod(axis=1).sum() > max_pairs:
        raise MemoryError("too many grid entries")
    owner, cells, bits = _grid_entries(clo, span)
    key = _cell_keys(cells, dims)
    order = np.argsort(key, kind="stable")
    key, owner, bits = key[order], owner[order], bits[order]
    if hot is not None:  # the entries of cells that hold a hot face
        run = np.cumsum(np.r_[0, (np.diff(key) != 0).astype(np.int64)])
        hot_run = np.zeros(int(run[-1]) + 1 if len(run) else 0, dtype=bool)
        hot_run[run[hot[owner]]] = True
        sel = hot_run[run]
        key, owner, bits = key[sel], owner[sel], bits[sel]
        if len(key) == 0:
            return np.empty((0, 2), dtype=np.int64)
    # every entry is paired with the entries after it in its cell: ``later`` of them
    run_start = np.concatenate([[0], np.flatnonzero(np.diff(key)) + 1])
    run_size = np.diff(np.concatenate([run_start, [len(key)]]))
    later = np.repeat(run_start + run_size, run_size) - np.arange(len(key)) - 1
    cum = np.cumsum(later)  # raw pairs formed up to each entry
    if int(cum[-1]) > 20 * max_pairs:
        raise MemoryError("too many faces in one grid cell")
    f_int = np.asarray(faces, dtype=np.int32 if len(faces) < 2**31 else np.int64)
    lo_t, hi_t = np.ascontiguousarray(lo.T), np.ascontiguousarray(hi.T)  # (3, F): one axis at a time
    pairs = []
    total = 0
    chunk = 2_000_000  # raw pairs at a time, so memory stays bounded on dense cells
    first = 0
    while first < len(key):
        last = int(np.searchsorted(cum, (cum[first - 1] if first else 0) + chunk, side="right"))
        last = max(last, first + 1)
        n_after = later[first:last]
        i = np.repeat(np.arange(first, last), n_after)
        j = i + 1 + np.arange(len(i)) - np.repeat(np.cumsum(n_after) - n_after, n_after)
        keep = (bits[i] | bits[j]) == 7
        if hot is not None:
            keep &= hot[owner[i]] | hot[owner[j]]
        a, b = _apart(*_boxes_meet(owner[i[keep]], owner[j[keep]], lo_t, hi_t), f_int)
        total += len(a)
        if total > max_pairs:
            raise MemoryError("too many candidate pairs")
        pairs.append(np.stack([np.minimum(a, b), np.maximum(a, b)], axis=1))
        first = last
    if not pairs:
        return np.empty((0, 2), dtype=np.int64)
    return np.concatenate(pairs).astype(np.int64, copy=False)


def _cell_size(lo: np.ndarray, hi: np.ndarray, vertices: np.ndarray) -> float:
    """The broad phase's grid cell for faces with boxes ``lo``, ``hi`` ``(F, 3)``: their median
    longest side (measured best of 0.75-3x on 82k and 291k faces), or a hundredth of the
    vertices' extent where most faces have no size."""
    cell = float(np.median(max3(hi - lo)))
    if not cell > 0:
        cell = float(np.ptp(vertices, axis=0).max()) / 100.0 or 1.0
    return cell


def self_intersections(vertices: np.ndarray, faces: np.ndarray, *, max_pairs: int = 50_000_000) -> np.ndarray:
    """Pairs of faces that cross each other: ``(K, 2) int64``, each row sorted.

    Args:
        vertices: ``(V, 3)`` coordinates.
        faces: ``(F, 3)`` indices.
        max_pairs: give up (``MemoryError``) past this many broad-phase candidates.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    tri = v[f]
    lo, hi = min3(tri), max3(tri)
    pairs = _candidate_pairs(lo, hi, f, _cell_size(lo, hi, v), max_pairs)
    if len(pairs) == 0:
        return pairs
    out = []
    for start in range(0, len(pairs), 200_000):
        chunk = pairs[start:start + 200_000]
        hit = triangles_intersect(tri[chunk[:, 0]], tri[chunk[:, 1]])
        out.append(chunk[hit])
    return np.concatenate(out) if out else np.empty((0, 2), dtype=np.int64)


def self_intersections_bruteforce(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Reference: every pair of non-adjacent faces through the same narrow phase (tests)."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    i, j = np.triu_indices(len(f), k=1)
    shares = (f[i][:, :, None] == f[j][:, None, :]).any(axis=(1, 2))
    i, j = i[~shares], j[~shares]
    hit = triangles_intersect(v[f[i]], v[f[j]])
    return np.stack([i[hit], j[hit]], axis=1)


class FaceBoxes:
    """The boxes (``lo``, ``hi``: ``(F, 3)``) of a mesh's faces, updated face by face as
    vertices move, so that a search around a few moved faces need not recompute them all (on
    a 327k-face frame that recomputation was most of :func:`crossings_near`'s time)."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        self.faces = np.asarray(faces, dtype=np.int64)
        self.lo, self.hi = self._of(np.asarray(vertices, dtype=np.float64), slice(None))

    def _of(self, v: np.ndarray, idx):
        tri = v[self.faces[idx]]
        return min3(tri), max3(tri)

    def update(self, vertices: np.ndarray, moved_faces: np.ndarray) -> None:
        """Recompute the boxes of ``moved_faces`` (indices) from ``vertices``."""
        self.lo[moved_faces], self.hi[moved_faces] = self._of(vertices, moved_faces)


#: In :func:`crossings_near`, faces whose boxes span more grid cells than this are paired
#: with the hot faces by their boxes directly instead of through the grid (a fold's straddling
#: slivers would otherwise fill thousands of cells each).
LARGE_FACE_CELLS = 64


def _box_pairs(a_faces: np.ndarray, b_faces: np.ndarray, lo: np.ndarray, hi: np.ndarray,
               chunk: int = 4_000_000) -> tuple[np.ndarray, np.ndarray]:
    """Pairs ``(a in a_faces, b in b_faces)``, ``a != b``, whose boxes (``lo``, ``hi``: ``(F,
    3)``) overlap (closed boxes: touching counts), each pair once per ``(a, b)`` order.

    A join on a grid as coarse as the larger of the two sets' median box (so a large face
    spans a few cells, not thousands): both sets' boxes are entered in the cells they touch,
    boxes sharing a cell are tested, and a pair is kept only in the cell holding the low
    corner of the two boxes' overlap, so it is found once. At most ``chunk`` tests at a time.
    Where that grid would test more pairs than testing every ``a`` against every ``b``, the
    boxes are tested that way instead (:func:`_box_pairs_all`). Measured on a frame of
    Sponza -> Suzanne (89k faces, 400 stretched hot faces against the 87k in their reach):
    1.2-2.8 s a search by testing every pair, which was most of its 45 s of untangling.
    """
    a_faces = np.asarray(a_faces, dtype=np.int64)
    b_faces = np.asarray(b_faces, dtype=np.int64)
    if len(a_faces) == 0 or len(b_faces) == 0:
        return np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64)
    alo, ahi, blo, bhi = lo[a_faces], hi[a_faces], lo[b_faces], hi[b_faces]
    cell = max(float(np.median(max3(ahi - alo))), float(np.median(max3(bhi - blo))))
    origin = np.minimum(alo.min(axis=0), blo.min(axis=0))
    top = np.maximum(ahi.max(axis=0), bhi.max(axis=0))
    if not (cell > 0 and np.isfinite(cell) and np.all(np.isfinite(origin)) and np.all(np.isfinite(top))):
        return _box_pairs_all(a_faces, b_faces, lo, hi, chunk)
    dims = np.floor((top - origin) / cell).astype(np.int64) + 1
    if float(np.prod(dims.astype(np.float64))) > 2.0 ** 62:
        return _box_pairs_all(a_faces, b_faces, lo, hi, chunk)
    a_clo = np.floor((alo - origin) / cell).astype(np.int64)
    a_span = np.floor((ahi - origin) / cell).astype(np.int64) - a_clo + 1
    b_clo = np.floor((blo - origin) / cell).astype(np.int64)
    b_span = np.floor((bhi - origin) / cell).astype(np.int64) - b_clo + 1
    budget = 4 * chunk
    if (a_span.astype(np.float64).prod(axis=1).sum() > budget
            or b_span.astype(np.float64).prod(axis=1).sum() > budget):  # as floats: no overflow
        return _box_pairs_all(a_faces, b_faces, lo, hi, chunk)

    a_own, a_cells, _ = _grid_entries(a_clo, a_span)
    b_own, b_cells, _ = _grid_entries(b_clo, b_span)
    a_key, b_key = _cell_keys(a_cells, dims), _cell_keys(b_cells, dims)
    order = np.argsort(b_key, kind="stable")
    b_key, b_own = b_key[order], b_own[order]
    first = np.searchsorted(b_key, a_key, side="left")
    count = np.searchsorted(b_key, a_key, side="right") - first
    if int(count.sum()) > len(a_faces) * len(b_faces):  # no pruning: every pair costs less
        return _box_pairs_all(a_faces, b_faces, lo, hi, chunk)
    cum = np.cumsum(count)
    out_a, out_b = [np.empty(0, dtype=np.int64)], [np.empty(0, dtype=np.int64)]
    start = 0
    while start < len(a_key):
        base = cum[start - 1] if start else 0
        stop = max(int(np.searchsorted(cum, base + chunk, side="right")), start + 1)
        n = count[start:stop]
        e = np.repeat(np.arange(start, stop), n)  # the a entry of each test
        j = np.repeat(first[start:stop] - (np.cumsum(n) - n), n) + np.arange(len(e))
        fa, fb = a_own[e], b_own[j]
        keep = all3((blo[fb] <= ahi[fa]) & (bhi[fb] >= alo[fa]))
        # found once: in the cell that holds the overlap's low corner
        keep &= all3(np.maximum(a_clo[fa], b_clo[fb]) == a_cells[e])
        fa, fb = a_faces[fa[keep]], b_faces[fb[keep]]
        distinct = fa != fb
        out_a.append(fa[distinct])
        out_b.append(fb[distinct])
        start = stop
    return np.concatenate(out_a), np.concatenate(out_b)


def _box_pairs_all(a_faces: np.ndarray, b_faces: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                   chunk: int = 4_000_000) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_box_pairs` by testing every ``a`` against every ``b``, in blocks of at most
    ``chunk`` tests."""
    out_a, out_b = [np.empty(0, dtype=np.int64)], [np.empty(0, dtype=np.int64)]
    step = max(1, chunk // max(len(b_faces), 1))
    blo, bhi = lo[b_faces], hi[b_faces]
    for start in range(0, len(a_faces), step):
        h = a_faces[start:start + step]
        i, j = np.nonzero(np.all((blo[None] <= hi[h][:, None]) & (bhi[None] >= lo[h][:, None]), axis=2))
        keep = h[i] != b_faces[j]
        out_a.append(h[i][keep])
        out_b.append(b_faces[j][keep])
    return np.concatenate(out_a), np.concatenate(out_b)


#: :func:`_near_hot`'s coarse grid has at most about this many cells; :func:`crossings_near`
#: asks it only with more than ``NEAR_FILTER_FACES`` faces in the hot faces' common box.
NEAR_GRID_CELLS = 1_000_000
NEAR_FILTER_FACES = 10_000


def _near_hot(lo: np.ndarray, hi: np.ndarray, hot_lo: np.ndarray, hot_hi: np.ndarray) -> np.ndarray:
    """``(B,) bool``: which boxes ``lo``, ``hi`` ``(B, 3)`` may overlap one of the hot boxes
    ``hot_lo``, ``hot_hi`` ``(H, 3)`` (never False for one that does).

    Hot faces scattered over a large mesh (an 870k-face scan's 700 crossing faces) have a
    common box holding a quarter of its faces, every one of which the search would enter in its
    grid. Here the hot boxes mark the cells of a coarse grid (a few times the median box, at
    most :data:`NEAR_GRID_CELLS` cells) they touch, and a box is kept if its own cells hold a
    mark, counted with a summed-volume table (eight lookups a box). Where the hot boxes would
    fill too many cells, every box is kept.
    """
    keep = np.ones(len(lo), dtype=bool)
    if len(lo) == 0 or len(hot_lo) == 0:
        return keep
    origin = np.minimum(lo.min(axis=0), hot_lo.min(axis=0))
    extent = np.maximum(hi.max(axis=0), hot_hi.max(axis=0)) - origin
    cell = max(4.0 * float(np.median(max3(hi - lo))),
               float(np.prod(np.maximum(extent, 1e-300))) ** (1.0 / 3.0) / NEAR_GRID_CELLS ** (1.0 / 3.0))
    if not (cell > 0 and np.isfinite(cell)) or not np.all(np.isfinite(extent)):
        return keep
    dims = np.floor(extent / cell).astype(np.int64) + 1
    if float(np.prod(dims.astype(np.float64))) > 4 * NEAR_GRID_CELLS:  # flat or needle-like after all
        return keep
    h_lo = np.floor((hot_lo - origin) / cell).astype(np.int64)
    h_hi = np.floor((hot_hi - origin) / cell).astype(np.int64)
    span = h_hi - h_lo + 1
    if float(span.astype(np.float64).prod(axis=1).sum()) > 4 * NEAR_GRID_CELLS:
        return keep
    _, cells, _ = _grid_entries(h_lo, span)
    marks = np.zeros(dims + 1, dtype=np.int32)  # a zero plane in front along each axis
    marks[cells[:, 0] + 1, cells[:, 1] + 1, cells[:, 2] + 1] = 1
    table = marks.cumsum(axis=0, dtype=np.int32).cumsum(axis=1, dtype=np.int32).cumsum(axis=2, dtype=np.int32)
    b_lo = np.floor((lo - origin) / cell).astype(np.int64)  # cell c sits at c + 1 in the table
    b_hi = np.floor((hi - origin) / cell).astype(np.int64) + 1
    x0, y0, z0 = b_lo.T
    x1, y1, z1 = b_hi.T
    count = (table[x1, y1, z1] - table[x0, y1, z1] - table[x1, y0, z1] - table[x1, y1, z0]
             + table[x0, y0, z1] + table[x0, y1, z0] + table[x1, y0, z0] - table[x0, y0, z0])
    return count > 0


def crossings_near(vertices: np.ndarray, faces: np.ndarray, hot_faces: np.ndarray,
                   boxes: FaceBoxes | None = None, *, max_pairs: int = 50_000_000) -> np.ndarray:
    """Crossing pairs ``(K, 2)`` that involve at least one face of ``hot_faces`` (indices).

    Cheaper than :func:`self_intersections` when few faces moved: the same grid broad phase,
    over only the faces whose boxes reach the hot faces' box, forms pairs only in the cells
    that hold a hot face. ``boxes``: the faces' :class:`FaceBoxes` for ``vertices``, when
    the caller keeps them up to date.

    Faces spanning more than :data:`LARGE_FACE_CELLS` cells (a fold's straddling slivers, a
    frame's stretched webs) are paired by boxes directly: a large face with the hot ones, a
    large hot face with every face in reach. (Before, bounding-sphere ball queries on a KD-tree
    found the candidates: on a CAD gear ring of long slivers, 8.6 million sphere pairs for 0.55
    million box pairs, 4.3 s a search.)
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    hot = unique_ints(np.asarray(hot_faces, dtype=np.int64))
    if len(hot) == 0:
        return np.empty((0, 2), dtype=np.int64)
    boxes = FaceBoxes(v, f) if boxes is None else boxes
    lo, hi = boxes.lo, boxes.hi
    is_hot = np.zeros(len(f), dtype=bool)
    is_hot[hot] = True
    reach_lo, reach_hi = lo[hot].min(axis=0), hi[hot].max(axis=0)
    sub = np.flatnonzero(all3(lo <= reach_hi) & all3(hi >= reach_lo))
    if len(sub) > NEAR_FILTER_FACES:  # the search's grid over only the faces near a hot one
        sub = sub[_near_hot(lo[sub], hi[sub], lo[hot], hi[hot])]
    cell = _cell_size(lo[sub], hi[sub], v)
    origin = lo[sub].min(axis=0)
    span = np.floor((hi[sub] - origin) / cell) - np.floor((lo[sub] - origin) / cell) + 1
    large = span.prod(axis=1) > LARGE_FACE_CELLS
    in_grid, big = sub[~large], sub[large]
    pairs = [np.empty((0, 2), dtype=np.int64)]
    if is_hot[in_grid].any():
        pairs.append(in_grid[_candidate_pairs(lo[in_grid], hi[in_grid], f[in_grid], cell, max_pairs,
                                              hot=is_hot[in_grid])])
    if len(big):
        big_hot = big[is_hot[big]]
        a1, b1 = _box_pairs(hot, big, lo, hi)  # large faces with the hot ones
        a2, b2 = _box_pairs(big_hot, sub, lo, hi)  # large hot faces with every face in reach
        a, b = _apart(np.concatenate([a1, a2]), np.concatenate([b1, b2]), f)
        pairs.append(np.stack([np.minimum(a, b), np.maximum(a, b)], axis=1))
    cand = np.concatenate(pairs)
    found = []
    for start in range(0, len(cand), 200_000):  # the narrow phase in blocks: bounded memory
        ca, cb = cand[start:start + 200_000, 0], cand[start:start + 200_000, 1]
        hit = triangles_intersect(v[f[ca]], v[f[cb]])
        found.append(np.stack([ca[hit], cb[hit]], axis=1))
    out = np.concatenate(found) if found else np.empty((0, 2), dtype=np.int64)
    return np.unique(out, axis=0) if len(out) else out
