"""Turn any triangle mesh into a printable solid.

Meshes that already are closed, outward, non-self-intersecting solids keep their own
triangles. Anything else is rebuilt as the level set (manifold3d ``Manifold.level_set``,
marching tetrahedra) of a generalised winding-number inside test (point-cloud-utils' fast
winding number), which is robust to holes, flipped or duplicated faces, internal sheets and
overlapping bodies: inside is where the surface winds around a point at least half a turn.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import manifold3d
import numpy as np

from ..geometry._arrays import any3, norm3, unique_ints
from ..geometry.sampling import (SHEET_WINDING, drop_small_bodies, face_areas, keep_faces, mostly_flat_sheet,
                                 sheet_windings, unit_normals)
from .solid import (MEND_MAX_MOVE, MEND_PAIRS, TINY_BODY_SIDE, SolidCheck, check_solid, drop_tiny_bodies,
                    simplify_checked, solid_of, with_crossings, without_degenerates)
from .union import may_overlap, union_bodies

#: Triangles per (area / edge^2) that manifold3d's level set produces (measured on spheres).
_TRIANGLES_PER_AREA_OVER_EDGE2 = 5.2


@dataclass
class RepairRecord:
    """What :func:`make_printable` did.

    Attributes:
        actions: in order, e.g. ``["remeshed (winding-number level set, edge 0.91)", ...]``.
        before: the check of the input.
        after: the check of the result.
        simplify: what simplification did.
    """

    actions: list[str] = field(default_factory=list)
    before: SolidCheck | None = None
    after: SolidCheck | None = None
    simplify: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {
            "actions": list(self.actions),
            "before": self.before.as_dict() if self.before else None,
            "after": self.after.as_dict() if self.after else None,
            "simplify": self.simplify,
        }


def winding_number(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``(N,) float64`` generalised winding numbers of ``points (N, 3)`` w.r.t. the mesh."""
    import point_cloud_utils as pcu

    w = pcu.triangle_soup_fast_winding_number(
        np.ascontiguousarray(vertices, dtype=np.float64),
        np.ascontiguousarray(faces, dtype=np.int64),
        np.ascontiguousarray(points, dtype=np.float64),
    )
    return np.asarray(w, dtype=np.float64).reshape(-1)  # one query point gives a scalar


def _closed_oriented(faces: np.ndarray) -> bool:
    """Whether every directed edge appears once and its reverse too: a closed, consistently
    wound surface (possibly self-intersecting), whose winding number is an integer off it."""
    f = np.asarray(faces, dtype=np.int64)
    if len(f) == 0:
        return False
    a = f.reshape(-1)
    b = f[:, [1, 2, 0]].reshape(-1)
    n = int(f.max()) + 1
    fwd = np.sort(a * n + b)
    if (fwd[1:] == fwd[:-1]).any():
        return False
    rev = np.sort(b * n + a)
    return bool(np.array_equal(fwd, rev))


def _lattice_labels(points: np.ndarray, spacing: float) -> tuple[int, np.ndarray] | None:
    """Connected groups of grid points that are neighbours on the level set's lattice.

    manifold3d evaluates its field on two interleaved cubic grids half a cell apart, so each
    point's coordinates are among a few evenly spaced values per axis, about ``spacing / 2``
    apart. Indexed by their rank in those values, points whose indices differ by at most one
    on every axis are at most ``sqrt(3)`` such steps apart, no farther than ``spacing``;
    labelling the occupied index grid (26-connected, scipy.ndimage) joins exactly such
    neighbours. Returns ``(count, label (N,))``, or ``None`` when the points do not lie on
    such a lattice (a gap between an axis's values wider than ``spacing / sqrt(3)``).
    """
    from scipy import ndimage

    key, shape = np.zeros(len(points), dtype=np.int64), []
    for k in range(3):  # one flat index per point, built axis by axis (memory: N, not N x 3)
        values, rank = np.unique(points[:, k], return_inverse=True)
        if len(values) > 1 and float(np.diff(values).max()) > spacing / math.sqrt(3.0):
            return None
        key = key * len(values) + rank
        shape.append(len(values))
    if math.prod(shape) > 64e6:
        return None
    occupied = np.zeros(shape, dtype=bool)
    occupied.ravel()[key] = True
    grid, count = ndimage.label(occupied, structure=np.ones((3, 3, 3), dtype=bool))
    return count, grid.ravel()[key].astype(np.int64) - 1


def _far_groups(points: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """The regions of grid points all far from a closed, oriented surface on which the
    winding number is constant: ``(first (G,), label (N,))``, one point of each region and
    each point's region.

    Grid neighbours (at most ``spacing`` apart) that are both farther than ``spacing`` from
    the surface are joined by a segment the surface does not cross, so the (integer) winding
    number is the same at both: it is constant on each connected group of such points, and
    one exact query per group answers them all. The groups come from the grid's lattice
    (:func:`_lattice_labels`; 0.68 -> 0.07 s for the 579k far points of a cow's rebuild),
    or for points on no lattice from the pairs within ``spacing`` of each other (KD-tree).
    """
    labelled = _lattice_labels(points, spacing)
    if labelled is not None:
        count, label = labelled
    else:
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components
        from scipy.spatial import cKDTree

        pairs = cKDTree(points).query_pairs(1.01 * spacing, output_type="ndarray")
        graph = coo_matrix((np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])),
                           shape=(len(points), len(points)))
        count, label = connected_components(graph, directed=False)
    first = np.full(count, len(points), dtype=np.int64)
    np.minimum.at(first, label, np.arange(len(points)))
    return first, label


def _beside_samples(points: np.ndarray, samples: np.ndarray, size: float) -> np.ndarray:
    """``(N,) bool``: points in or next to (26 neighbours) a cube of side ``size`` that holds
    one of ``samples (S, 3)``, on a grid of such cubes: a superset of the points within
    ``size`` of some sample (such a sample is at most one cube away on every axis)."""
    from scipy import ndimage

    origin = np.minimum(points.min(axis=0), samples.min(axis=0))
    shape = [int((max(points[:, k].max(), samples[:, k].max()) - origin[k]) // size) + 1 for k in range(3)]
    if math.prod(shape) > 64e6:
        return np.ones(len(points), dtype=bool)

    def cells(x: np.ndarray) -> np.ndarray:  # flat cube index, axis by axis
        key = np.zeros(len(x), dtype=np.int64)
        for k in range(3):
            key = key * shape[k] + np.minimum(((x[:, k] - origin[k]) // size).astype(np.int64), shape[k] - 1)
        return key

    occupied = np.zeros(shape, dtype=bool)
    occupied.ravel()[cells(samples)] = True
    occupied = ndimage.binary_dilation(occupied, structure=np.ones((3, 3, 3), dtype=bool))
    return occupied.ravel()[cells(points)]


def _signed_distance(v: np.ndarray, f: np.ndarray, points: np.ndarray, band: float = np.inf,
                     spacing: float | None = None, known: tuple | None = None):
    """Distance to the surface, positive inside (winding number > 1/2).

    Exact (point-cloud-utils) within ``band`` of the surface. Farther out, where only the
    sign matters to the level set, the distance is estimated from dense surface samples.
    The sign there comes, for a closed oriented surface sampled on a grid of ``spacing``,
    from one exact query per connected far region (:func:`_far_groups`); otherwise from a
    decimated copy of the mesh, which is much cheaper for large inputs and robust: winding
    numbers barely change under decimation away from the surface.

    ``known`` is ``(values, exact)`` from an earlier call on the same points with a band no
    wider: its exact values and all its signs are reused, so widening the band only costs
    the newly near points. Returns ``(values (N,), exact (N,) bool)``.
    """
    import point_cloud_utils as pcu

    from ..geometry.metrics import point_tree
    from ..geometry.sampling import SurfaceSampler

    points = np.ascontiguousarray(points, dtype=np.float64)
    v = np.ascontiguousarray(v, dtype=np.float64)
    f = np.ascontiguousarray(f, dtype=np.int64)
    out = np.empty(len(points))
    # exact everywhere only where that is cheap: few faces and few points (a 2,452-face mesh
    # on 2.2 million grid points spent 4 s in exact queries)
    if np.isfinite(band) and (len(f) > 5000 or len(points) > 250_000):
        sampler = SurfaceSampler(v, f)
        area = float(face_areas(v, f).sum())
        # spacing ~ band / 6: a surface point farther than band / 2 from every sample is
        # then vanishingly unlikely (about e^-28 per band-sized patch), so a point is taken
        # for far (approx >= band) only if it is at least band / 2 from the surface
        n = int(np.clip(area / (band / 6.0) ** 2, 10_000, 400_000))
        samples = sampler.sample(n, np.random.default_rng(0))
        # far points only need a sign; their magnitude is capped at the band. Only points in
        # or beside a band-sized cell holding a sample can be within the band of one, so only
        # those are queried (a third of a cow's rebuild grid: 0.51 -> 0.2 s)
        approx = np.full(len(points), np.inf)
        maybe = _beside_samples(points, samples, band)
        # point_tree: the kiva shelf's 1.09 s of these trees and queries 0.66 s
        approx[maybe] = point_tree(samples).query(points[maybe], distance_upper_bound=band, workers=1)[0]
        near = np.isfinite(approx)
        approx = np.where(near, approx, band)
    else:
        approx, near = None, np.ones(len(points), dtype=bool)
    todo = near if known is None else near & ~known[1]
    if known is not None:
        reuse = near & known[1]
        out[reuse] = known[0][reuse]
    far = ~near
    groups = None  # far regions answered by one point each, in the near points' query
    if far.any() and known is None and spacing is not None and band >= 2.0 * spacing and _closed_oriented(f):
        far_points = points[far]
        groups = _far_groups(far_points, spacing)
    if todo.any() or groups is not None:
        # one winding-number query (one tree over the surface: 0.7-0.9 s on 871k faces)
        reps = far_points[groups[0]] if groups is not None else np.empty((0, 3))
        near_points = points[todo]
        inside = winding_number(v, f, np.concatenate([near_points, reps])) > 0.5
        n = len(near_points)
        if n:
            d, _, _ = pcu.closest_points_on_mesh(near_points, v, f)
            d = np.asarray(d, dtype=np.float64).reshape(-1)
            out[todo] = np.where(inside[:n], d, -d)
    if far.any() and known is not None:
        out[far] = np.where(known[0][far] > 0, approx[far], -approx[far])
    elif groups is not None:
        out[far] = np.where(inside[n:][groups[1]], approx[far], -approx[far])
    elif far.any():
        import fast_simplification

        cv, cf = fast_simplification.simplify(v.astype(np.float32), f.astype(np.int32),
                                              target_reduction=max(0.0, 1.0 - 5000 / len(f)))
        inside = winding_number(np.asarray(cv, np.float64), np.asarray(cf, np.int64), points[far]) > 0.5
        out[far] = np.where(inside, approx[far], -approx[far])
    return out, near


def grid_edge(vertices: np.ndarray, faces: np.ndarray, target_faces: int,
              max_grid_points: int = 3_000_000, feature: float = math.inf) -> float:
    """The level-set grid spacing :func:`winding_remesh` uses for this mesh and budget: sized
    for ``target_faces``, but fine enough for walls and gaps of ``feature`` (at most
    :data:`FEATURE_REFINE` times finer), and coarse enough for ``max_grid_points``."""
    v = np.asarray(vertices, dtype=np.float64)
    area = float(face_areas(v, np.asarray(faces)).sum())
    ext = v.max(axis=0) - v.min(axis=0)
    edge = math.sqrt(_TRIANGLES_PER_AREA_OVER_EDGE2 * area / max(target_faces, 100))
    if feature < edge:
        edge = max(feature / FEATURE_CELLS, edge / FEATURE_REFINE)
    box = float(np.prod(ext + 0.1 * float(ext.max())))
    return max(edge, (2.0 * box / max_grid_points) ** (1.0 / 3.0), 1e-6 * float(ext.max()))


#: manifold3d's level set (3.5) keeps the grid points near the surface in a hash table that
#: it enlarges when full, reading the last vertex it has moved onto the surface; if none has
#: moved yet it reads before the start of its array and crashes the process (SIGSEGV). A
#: sheet or plate thinner than about 0.8 grid cells moves none (each grid point is about as
#: far from one side as the other), and one over about 25 cells wide fills the table: a
#: 100 x 100 x 0.5 mm plate rebuilt for 50k faces, or a sheet given a thin wall. So every
#: level set starts with a ball of radius ``_SEED_RADIUS`` cells in ``_SEED_CELLS`` cells
#: added below the grid's low-x end, which the level set reaches first and whose vertices
#: move; its body, apart from the mesh by the grid's padding, is dropped afterwards.
_SEED_CELLS = 4
_SEED_RADIUS = 0.9


def _without_seed(v: np.ndarray, f: np.ndarray, x0: float) -> tuple[np.ndarray, np.ndarray]:
    """A level set without the seed ball's body: the faces below ``x0`` and their vertices."""
    keep = ~any3(v[f, 0] < x0)
    return (v, f) if keep.all() else keep_faces(v, f, keep)


def winding_remesh(
    vertices: np.ndarray,
    faces: np.ndarray,
    target_faces: int,
    *,
    thicken: float = 0.0,
    max_grid_points: int = 3_000_000,
    pad_for: float = 0.0,
    cache: dict | None = None,
    max_faces: int | None = None,
    feature: float = math.inf,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Rebuild a mesh as a closed surface around its winding-number interior.

    The field handed to the level set is a signed distance: the distance to the nearest
    surface point, positive where the generalised winding number exceeds 1/2. A distance
    (unlike the winding number itself, a near step function) gives a smooth surface
    without stair steps. With ``thicken > 0`` the surface is pushed out by that distance,
    which also turns sheets thinner than ``2 * thicken`` (collapsed folds, open panels)
    into solid slabs instead of losing them between grid points.

    The grid spacing is chosen so the result has about ``target_faces`` triangles, finer
    where the mesh has walls or gaps of only ``feature`` (see :func:`grid_edge`), but
    never more than ``max_grid_points`` grid points.

    Repeated rebuilds of one mesh at growing ``thicken`` (the repair ladder) pass the same
    ``pad_for`` (the largest thickening to come), so they share one grid, and the same
    ``cache`` dict, so each reuses the distances the last one computed.

    A level set of more than ``max_faces`` triangles is returned as it came, without the
    clean-up, for the caller to redo on a coarser grid.

    Returns:
        ``(vertices (V', 3) float64, faces (F', 3) int64, edge_length)``.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    lo, hi = v.min(axis=0), v.max(axis=0)
    ext = hi - lo
    edge = grid_edge(v, f, target_faces, max_grid_points, feature)
    # the grid reaches 5 % of the longest side past the mesh (two cells at least), but a grid
    # refined for thin walls only two cells: a flat plate's grid is mostly that margin
    margin = 2.0 * edge if math.isfinite(feature) else max(0.05 * float(ext.max()), 2.0 * edge)
    pad = margin + max(thicken, pad_for)
    bounds = [*(lo - pad), *(hi + pad)]
    # Exact values matter only at the ends of grid edges the level set crosses: within
    # thicken + edge of the surface (a distance changes by at most the edge's length along
    # it). Points are taken as near when their sampled distance is under the band, which
    # it is for those (samples lie within band / 2 of every surface point); far points are
    # then more than band / 2 >= edge from the surface, as the far-sign shortcut needs.
    band = 2.0 * (edge + thicken)
    # A seed ball in cells added below the grid's low-x end, so the level set moves a vertex
    # before it meets the mesh (see _SEED_CELLS); its body is dropped from the result.
    mesh_x0 = bounds[0]
    bounds[0] -= _SEED_CELLS * edge
    seed_at = np.array([bounds[0] + 0.5 * _SEED_CELLS * edge, 0.5 * (bounds[1] + bounds[4]),
                        0.5 * (bounds[2] + bounds[5])])

    def seed(p: np.ndarray) -> np.ndarray:
        """The seed ball's field at points ``(N, 3)``, on the level set's scale."""
        return _SEED_RADIUS * edge - norm3(p - seed_at) - thicken

    cache = {} if cache is None else cache
    grid = (tuple(bounds), edge, v.shape, f.shape, float(v.sum()))  # the grid, for this mesh
    if cache.get("grid") != grid:
        # pass 1: learn which grid points manifold3d evaluates; pass 2: answer from a table
        seen: list[tuple[float, float, float]] = []

        def record(x: float, y: float, z: float) -> float:
            seen.append((x, y, z))
            return -1.0

        manifold3d.Manifold.level_set(record, bounds, edge)
        cache.clear()
        cache.update(grid=grid, seen=seen, pts=np.array(seen, dtype=np.float64).reshape(-1, 3))
    seen, pts = cache["seen"], cache["pts"]
    known = cache.get("known") if cache.get("band", np.inf) <= band else None
    if len(pts):
        values, exact = _signed_distance(v, f, pts, band=band, spacing=edge, known=known)
        cache.update(known=(values, exact), band=band)
    else:
        values = np.empty(0)
    if len(values) == 0 or float(values.max()) <= -thicken:
        # nothing inside: an empty result, without the level set. manifold3d crashed (SIGSEGV)
        # on such a field when it came within rounding of the level along a grid plane (a flat
        # 1 x 1 x 0 sheet lying in one, not thickened)
        return np.empty((0, 3)), np.empty((0, 3), dtype=np.int64), edge
    values = np.maximum(values, seed(pts))
    # grid points on the level (within rounding) are taken as just outside, for the same reason
    near_level = np.abs(values + thicken) <= 1e-9 * edge
    answers = np.where(near_level, -thicken - 1e-9 * edge, values).tolist()
    xs, ys, zs = (pts[:, k].tolist() for k in range(3)) if len(pts) else ([], [], [])
    # The bindings run the level set on one thread, so it asks for the grid points in the
    # order it did in pass 1: answer by position (checked), by lookup should that ever differ.
    state = {"next": 0, "table": None}

    def sdf(x: float, y: float, z: float) -> float:
        i = state["next"]
        state["next"] = i + 1
        if i < len(answers) and xs[i] == x and ys[i] == y and zs[i] == z:
            return answers[i]
        if state["table"] is None:
            state["table"] = dict(zip(seen, answers))
        d = state["table"].get((x, y, z))
        if d is None:
            p = np.array([[x, y, z]])
            d = max(float(_signed_distance(v, f, p)[0][0]), float(seed(p)[0]))
        return d

    solid = manifold3d.Manifold.level_set(sdf, bounds, edge, level=-thicken)
    mesh = solid.to_mesh()
    out_v = np.asarray(mesh.vert_properties[:, :3], dtype=np.float64).reshape(-1, 3)
    out_f = np.asarray(mesh.tri_verts, dtype=np.int64).reshape(-1, 3)
    out_v, out_f = _without_seed(out_v, out_f, mesh_x0)
    if len(out_f) == 0 or (max_faces is not None and len(out_f) > max_faces):
        return out_v, out_f, edge
    out_v, out_f = _tidy(out_v, out_f)
    return out_v, out_f, edge


def _tidy(v: np.ndarray, f: np.ndarray, passes: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Level-set clean-up: weld the coincident vertices it leaves at folds (dropping the
    collapsed and back-to-back faces that exposes), then smooth away crossing folds;
    repeat while either changes something."""
    left = None
    for _ in range(passes):
        v, f, fixed = weld_fins(v, f)
        if left == 0 and not fixed:
            break  # the last smoothing left nothing crossing and this weld changed nothing
        welded = v
        v, crossing = untangle(v, f)
        left = len(crossing)
        if not left and (not fixed or np.array_equal(v, welded)):
            break  # nothing crosses, and nothing moved since the weld: another pass finds nothing
    return v, f


class _Rings:
    """The one-rings of a mesh's vertices: ``src -> dst`` over every edge both ways."""

    def __init__(self, faces: np.ndarray, n_vertices: int):
        from ..geometry.metrics import unique_edges

        edges = unique_edges(faces)
        self.src = np.concatenate([edges[:, 0], edges[:, 1]])
        self.dst = np.concatenate([edges[:, 1], edges[:, 0]])
        self.degree = np.bincount(self.src, minlength=n_vertices).astype(np.float64)

    def means(self, v: np.ndarray, idx: np.ndarray | None = None) -> np.ndarray:
        """``(V, 3)`` the mean of every vertex's neighbours in ``v`` (itself if it has none);
        with ``idx`` (``(K,)`` distinct vertex indices) only theirs, ``(K, 3)``, the same values
        (each sum taken in the same order) at a fraction of the cost on a large mesh."""
        if idx is None:
            total = np.zeros_like(v)
            np.add.at(total, self.src, v[self.dst])
            alone = self.degree == 0
            total[alone] = v[alone]
            return total / np.maximum(self.degree, 1)[:, None]
        pos = np.full(len(self.degree), -1, dtype=np.int64)
        pos[idx] = np.arange(len(idx))
        at = pos[self.src]
        sel = at >= 0
        total = np.zeros((len(idx), 3), dtype=v.dtype)
        np.add.at(total, at[sel], v[self.dst[sel]])
        degree = self.degree[idx]
        alone = degree == 0
        total[alone] = v[idx][alone]
        return total / np.maximum(degree, 1)[:, None]


def _vertex_normals(v: np.ndarray, f: np.ndarray, idx: np.ndarray | None = None) -> np.ndarray:
    """``(V, 3)`` unit area-weighted vertex normals (zero where a vertex has no area); with
    ``idx`` (``(K,)`` vertex indices) only theirs, ``(K, 3)``: the same values, from only the
    faces around them (each sum taken in the same order)."""
    if idx is not None:
        near = np.zeros(len(v), dtype=bool)
        near[idx] = True
        return _vertex_normals(v, f[any3(near[f])])[idx]
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    out = np.zeros_like(v)
    for k in range(3):
        np.add.at(out, f[:, k], n)
    length = norm3(out)[:, None]
    return np.divide(out, length, out=np.zeros_like(out), where=length > 0)


def _wrong_side(v: np.ndarray, f: np.ndarray, idx: np.ndarray, probe: float) -> tuple[np.ndarray, np.ndarray]:
    """Which way each vertex ``idx`` must move along its normal to leave the other sheet.

    A point just behind a vertex of a closed outward surface should be inside (winding number
    1), a point just in front of it outside (0). Behind it outside means the solid there is
    thinner than ``probe`` or inside out (a thin part whose two sides passed through each
    other): the vertex moves out, ``+1``. In front of it inside means another part of the
    solid overlaps it: it moves in, ``-1``. Returns ``(signs (K,), unit normals (K, 3))``.
    """
    n = _vertex_normals(v, f, idx)
    w = winding_number(v, f, np.concatenate([v[idx] - probe * n, v[idx] + probe * n]))
    behind, front = w[:len(idx)], w[len(idx):]
    return (behind < 0.5).astype(np.float64) - (front > 0.5).astype(np.float64), n


def untangle(vertices: np.ndarray, faces: np.ndarray, rounds: int = 40,
             patience: int = 8, pairs: np.ndarray | None = None, *, smooth: float = 0.5,
             push: float = 0.0, probe: float = 0.1, tangential: bool = False,
             rings: "_Rings | None" = None) -> tuple[np.ndarray, np.ndarray]:
    """Move the vertices around crossing triangles until none cross.

    Every round works on the vertices of the crossing pairs and a ring of neighbours that
    widens every eight rounds: ``smooth`` moves them that fraction of the way to their
    neighbours' mean, which irons out small pleats (level sets leave such folds where two
    surfaces pass within a grid cell); ``push`` moves those on the wrong side of another
    sheet (:func:`_wrong_side`) that fraction of the bounding-box diagonal along their
    normals, which separates the two sides of a thin part that passed through each other,
    something smoothing alone makes worse. Only the few vertices involved move, and after
    the first full search only faces next to moved vertices are re-tested. A move can also
    make a fold worse: the state with the fewest crossings is kept, and the search stops
    after ``patience`` rounds without a new best.
    ``pairs``: the mesh's crossing pairs ``(P, 2)`` when the caller has already searched.
    ``probe``: how far behind and in front of a vertex the push's winding-number probes lie,
    as a fraction of the mean edge length. ``tangential``: smoothing moves each vertex only
    within its tangent plane (towards its neighbours' mean, less the part along its normal),
    which evens out a pleat without pulling a thin part's side into the side behind it.
    ``rings``: the mesh's :class:`_Rings`, when the caller untangles the same faces repeatedly
    (sorting an 870k-face scan's 2.6 million edge keys for it takes 0.1-0.2 s a call).
    Returns ``(vertices, crossing pairs left (P', 2))``.
    """
    from .intersect import FaceBoxes, crossings_near, self_intersections

    v = np.array(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    rings = _Rings(f, len(v)) if rings is None else rings
    boxes = None  # the faces' boxes, built at the first round and kept up to date
    src, dst = rings.src, rings.dst
    pairs = self_intersections(v, f) if pairs is None else np.asarray(pairs, dtype=np.int64)
    if push > 0 and len(pairs):
        step = push * float(np.linalg.norm(np.ptp(v, axis=0)))
        probe = probe * float(norm3(v[src] - v[dst]).mean())  # every edge, both ways
    best_v, best_pairs, since, blown = v.copy(), pairs, 0, 0
    for r in range(rounds):
        if len(pairs) == 0 or since >= patience:
            break
        hot = np.zeros(len(v), dtype=bool)
        hot[f[pairs].ravel()] = True
        for _ in range(1 + r // 8):
            grow = np.zeros(len(v), dtype=bool)
            grow[dst[hot[src]]] = True
            hot |= grow
        idx = np.flatnonzero(hot)
        if push > 0:
            sign, normal = _wrong_side(v, f, idx, probe)  # judged before this round's smoothing
        if smooth > 0 and tangential:  # within the surface: no shrinking into a sheet close behind
            move = rings.means(v, idx) - v[idx]
            n = _vertex_normals(v, f, idx)
            v[idx] += smooth * (move - (move * n).sum(axis=1, keepdims=True) * n)
        elif smooth > 0:
            v[idx] = (1.0 - smooth) * v[idx] + smooth * rings.means(v, idx)
        if push > 0:
            v[idx] += step * sign[:, None] * normal
        moved_faces = np.flatnonzero(any3(hot[f]))
        if boxes is None:
            boxes = FaceBoxes(v, f)
        else:
            boxes.update(v, moved_faces)
        pairs = crossings_near(v, f, moved_faces, boxes)  # every crossing left involves a moved face
        blown = blown + 1 if len(pairs) > UNTANGLE_BLOWUP * max(len(best_pairs), LOCAL_MIN_PAIRS) else 0
        if len(pairs) < len(best_pairs):
            best_v, best_pairs, since = v.copy(), pairs, 0
        elif blown >= UNTANGLE_BLOWUP_ROUNDS:
            break  # the moves multiply the crossings: not a fold they undo (see UNTANGLE_BLOWUP)
        else:
            since += 1
    # No final full search is needed: a pair of faces that both stayed put in a round cannot
    # start crossing in it, and every face of a crossing pair is moved in the next round.
    return best_v, best_pairs


#: :func:`untangle` stops at a round that leaves more than this many times the fewest crossings
#: so far: moving the vertices then tangles the surface further instead of undoing a fold. A
#: CAD gear ring of long slivers (pybullet's differential, 57,632 faces, 348 pairs) went to
#: 1,374-2,489 pairs in its rounds of smoothing, each search slower than the last as the
#: moved slivers reached across the part (4-5 s a round, 76 s before its rebuild). Counts under
#: :data:`LOCAL_MIN_PAIRS` count as that many: a few pairs rise and fall as a pleat is ironed
#: out (a decimated fold's 10 pairs went over 30 before none were left).
UNTANGLE_BLOWUP = 3.0
#: ... in this many rounds running: the first round of smoothing a level set's fold can triple
#: its crossings before they fall (the benchmark's folded 82k-face sphere: 120 -> 376 -> 235 ->
#: 147 -> 37 -> ... -> 0; stopped at 376, that rung failed and the next, thickened, rung wrote
#: 50,000 faces in 6.1 s instead of 24,270 in 2.8 s).
UNTANGLE_BLOWUP_ROUNDS = 2

#: A closed solid whose only fault is crossing triangles, at most this fraction of its faces
#: in crossing pairs, is first untangled in place (:func:`_untangle_in_place`), keeping its
#: triangles, before any rebuild. Measured on blend frames: a thin part whose two sides passed
#: through each other (205 pairs on a 14.6k-face vase -> chair frame, 8 on a torus knot ->
#: airplane frame) is pushed apart in 0.4 s with its check, moving no vertex over 0.6 mm on a
#: 100 mm part; each was rebuilt before (1.2 s and 3.0 s) and lost the source's triangles.
PUSH_FRACTION = 0.05

#: How far a push round moves each vertex on the wrong side of another sheet, as a fraction
#: of the bounding-box diagonal (0.2 mm on a 100 mm part), and the most rounds tried (it
#: stops at the first round that does not lower the crossings).
PUSH_STEP = 2e-3
PUSH_ROUNDS = 4

#: Depths of the push's probes, as fractions of the mean edge length, each tried only if
#: the one before could not lower the crossings. Sheets that passed through each other by
#: less than a probe's depth fool it (the point behind a vertex lies beyond the other sheet
#: too): a torus knot -> airplane frame's 7 pairs stayed at 0.1 of an edge and went at 0.3
#: (0.28 mm moves).
PUSH_PROBES = (0.1, 0.3)

#: Rounds of pushing, each followed by smoothing what it left, while a push still lowers the
#: crossings. Measured on the 12 benchmark pairs' frames (seeds 0 and 1): mug -> torus knot's
#: last frame (190 pairs: pushed to 48, smoothed to 11, pushed to 0; 0.5 s, 2.4 mm the largest
#: move) and airplane_1k -> mug's at seed 1 keep their triangles where one push and no
#: smoothing of more than a few pairs left them to a 1.2 s rebuild.
PUSH_CYCLES = 3

#: Crossings are first smoothed (:func:`untangle`) when at most this fraction of the faces
#: cross, or :data:`LOCAL_MIN_PAIRS` pairs, whichever is more.
LOCAL_FRACTION = 0.002

#: The fewest crossing pairs always smoothed in place. Measured on blend frames: 9-33 pairs on
#: a 4k-face frame (chair -> airplane, frames 5-8) smooth away in 0.05-0.11 s moving no vertex
#: more than 3 % of the diagonal, where the rebuild they got under a limit of 8 took
#: 0.7-1.7 s each and lost the source's triangles; a try that fails (27 pairs on an
#: airplane -> vase frame) costs 0.3 s before the rebuild.
LOCAL_MIN_PAIRS = 40

#: :func:`_untangle_in_place` gives up after a push-and-smooth cycle that leaves more than this
#: many crossing pairs, and smooths within the surface only this many or fewer. Traced over the
#: 12 benchmark pairs' frames and the 50 downloaded files' repairs and 27 blends (57 in-place
#: tries): no try that ended with none left had more than 23 after a cycle (a cow's frame: 83 ->
#: 23, then 8, then 0), and smoothing within the surface cleared 2 or 3 pairs, never more (it
#: failed on 4 to 901). Sponza -> Suzanne's frame 4 left 154 after its first cycle and spent 8 of
#: its 11 s on two more and a tangential pass that ended at 133 before its rebuild.
UNTANGLE_GIVE_UP = LOCAL_MIN_PAIRS

#: Rounds of local smoothing tried, and rounds without a new fewest crossings after which
#: smoothing is given up for pushing.
LOCAL_ROUNDS = 40
LOCAL_PATIENCE = 4

#: An in-place fix is kept only if no vertex moved further than this fraction of the
#: bounding-box diagonal (about 10 mm on a 100 mm part; the largest seen on the example
#: blends was 8.6 %, where thin wing edges were pulled in); larger folds are rebuilt instead.
LOCAL_MAX_MOVE = 0.10


def _only_crossings(check: SolidCheck, faces: np.ndarray) -> bool:
    """A closed, outward solid whose only fault is some crossing triangle pairs, each within
    one body: where two bodies overlap, the fix a user expects is their union
    (:func:`~sculpt_cli.printable.union.union_bodies`, or a rebuild), not two parts nudged
    apart until they merely touch."""
    ok = (check.closed_outward and check.self_intersections is not None
          and 0 < check.self_intersections <= PUSH_FRACTION * len(faces))
    if not ok or check.bodies <= 1:
        return ok
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = int(faces.max()) + 1
    a, b = faces.ravel(), faces[:, [1, 2, 0]].ravel()
    _, body = connected_components(coo_matrix((np.ones(len(a), dtype=np.int8), (a, b)), shape=(n, n)),
                                   directed=False)
    pairs = check.crossing_pairs
    return bool(np.all(body[faces[pairs[:, 0], 0]] == body[faces[pairs[:, 1], 0]]))


def _untangle_in_place(v: np.ndarray, f: np.ndarray, pairs: np.ndarray) -> tuple[np.ndarray, np.ndarray, str]:
    """Try to undo crossing pairs ``(P, 2)`` without new triangles: ``(vertices, pairs left, how)``.

    Where few pairs cross (the usual small pleat) they are first smoothed; what still
    crosses, or all of many crossings, is then pushed apart along the normals (a thin part
    turned inside out), starting from the fewest crossings smoothing reached, with the next
    :data:`PUSH_PROBES` depth only where the last moved nothing; what a push leaves is
    smoothed and pushed again, up to :data:`PUSH_CYCLES` pushes, while pushing still lowers
    the count; what is still left, if no more than :data:`UNTANGLE_GIVE_UP` pairs, is smoothed
    within the surface (``untangle(tangential=True)``). A cycle that leaves more than that ends
    the try (the caller rebuilds).
    """
    how: list[str] = []
    few = max(LOCAL_MIN_PAIRS, LOCAL_FRACTION * len(f))
    rings = _Rings(f, len(v))  # shared by every try below

    def note(step: str) -> None:
        if not how or how[-1] != step:
            how.append(step)

    def smooth(v, pairs, tangential=False):
        v2, left = untangle(v, f, rounds=LOCAL_ROUNDS, patience=LOCAL_PATIENCE, pairs=pairs, tangential=tangential,
                            rings=rings)
        if len(left) < len(pairs):
            note("smoothed along the surface" if tangential else "smoothed")
            return v2, left
        return v, pairs

    def push(v, pairs):
        for probe in PUSH_PROBES:  # a deeper probe only where the last could not tell the sides
            v2, left = untangle(v, f, rounds=PUSH_ROUNDS, patience=1, pairs=pairs, smooth=0.0, push=PUSH_STEP,
                                probe=probe, rings=rings)
            if len(left) < len(pairs):
                note("pushed apart along the normals")
                return v2, left
        return v, pairs

    if len(pairs) <= few:
        v, pairs = smooth(v, pairs)
    for _ in range(PUSH_CYCLES):
        if len(pairs) == 0:
            break
        n = len(pairs)
        v, pairs = push(v, pairs)
        if len(pairs) == n:  # nothing here for a push: a fold, not two sheets through each other
            break
        if len(pairs):
            # what a push leaves (the rims of the sheets it separated) are pleats, however
            # many: smoothed, which can open the sheets enough for the next push to tell them apart
            v, pairs = smooth(v, pairs)
        if len(pairs) > UNTANGLE_GIVE_UP:  # more than any cycle that went on to clear them left
            return v, pairs, ", then ".join(how)
    if 0 < len(pairs) <= UNTANGLE_GIVE_UP:
        # a pleat in a thin part, where smoothing towards the neighbours' mean pulls the
        # surface into the sheet behind it (more crossings, not fewer): smoothed within the surface
        v, pairs = smooth(v, pairs, tangential=True)
    return v, pairs, ", then ".join(how)


#: Bodies smaller than this fraction of the total volume are specks left by folds.
SPECK_FRACTION = 1e-3

#: A rebuild over this multiple of the face budget is redone on a coarser grid.
BUDGET_SLACK = 1.05

#: A rebuild whose walls or gaps over half its surface (:func:`_wall_to_resolve`) are under one
#: cell of the face budget's grid uses cells this many times finer than them, but at most
#: ``FEATURE_REFINE`` times finer than the budget's: a level set loses walls under about 0.8
#: of its cells (a 100 x 100 x 1 mm plate with a hole, rebuilt for 50k faces on 1.46 mm cells,
#: came out as lace of genus 4,624).
FEATURE_CELLS = 1.25
FEATURE_REFINE = 3.0
#: Walls or gaps narrower than this fraction of a cell are not counted: near-coincident
#: sheets, which the rebuild fuses (at 0.2, a 0.2 mm plate, 0.14 of its budget's cells, was not
#: seen and came out as lace).
FEATURE_FLOOR = 0.05

#: A level set over this multiple of the face budget is redone on a coarser grid at once,
#: skipping its clean-up, checks and simplification: a raw range scan (face000, 166k faces)
#: rebuilt at 165k faces for a budget of 50k, and no decimation kept that a solid.
OVERSIZE = 2.0


#: How far :func:`separate_pinches` moves each copy of a pinched vertex, as a fraction of
#: the bounding-box diagonal: ten times the distance within which a reader welds vertices
#: (:data:`~sculpt_cli.geometry.clean.MERGE_TOLERANCE`), about 2 um on a 100 mm part.
PINCH_SEPARATION = 1e-5


#: The most groups :func:`separate_pinches` retries one at a time.
PINCH_RETRIES = 64


def separate_pinches(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, int]:
    """Move apart distinct vertices that lie at one position: ``(vertices, moved)``.

    Where a level set's surface touches itself (two sheets meeting at a grid point), it gives
    each sheet its own vertex there, at the same coordinates. A file stores positions only,
    so a reader welds the copies and sees an edge shared by four faces (a non-manifold edge
    that print services refuse). Each copy is moved :data:`PINCH_SEPARATION` of the diagonal
    away from the others, along the line from their neighbours' mean to its own neighbours'
    mean (into its own sheet), so the copies stay apart in float32 and every edge keeps two
    faces. A group whose move would make triangles cross is moved instead towards each copy's
    own neighbours' mean, and left as it was if that crosses too. (In a frame of the benchmark's
    Sponza -> Suzanne blend a pair of copies next to a triple parted only that way; left on one
    point, the two groups gave the file an edge of four faces.)
    """
    from ..geometry.clean import MERGE_TOLERANCE, _merge_close
    from .intersect import FaceBoxes, crossings_near

    v0 = np.array(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if len(f) == 0:
        return v0, 0
    v32 = v0.astype(np.float32).astype(np.float64)
    diag = float(np.linalg.norm(np.ptp(v32, axis=0)))
    _, remap = _merge_close(v32, MERGE_TOLERANCE * diag)
    sizes = np.bincount(remap)
    pinched = np.flatnonzero(sizes[remap] > 1)
    if len(pinched) == 0:
        return v0, 0
    ring = _Rings(f, len(v0)).means(v0, pinched)
    group = remap[pinched]
    total = np.zeros((len(sizes), 3))
    np.add.at(total, group, ring)
    others = (total[group] - ring) / (sizes[group] - 1)[:, None]
    away = ring - others
    weak = norm3(away) < 1e-9 * diag  # symmetric copies: into its own ring
    away[weak] = ring[weak] - v0[pinched][weak]
    away /= np.maximum(np.linalg.norm(away, axis=1, keepdims=True), 1e-300)
    v = v0.copy()
    v[pinched] += PINCH_SEPARATION * diag * away
    keep = np.ones(len(pinched), dtype=bool)
    for _ in range(2):  # undo the groups whose move made triangles cross, then check again
        hot = np.flatnonzero(any3(np.isin(f, pinched[keep])))
        crossing = crossings_near(v, f, hot)
        if len(crossing) == 0:
            break
        bad = np.isin(group, unique_ints(remap[f[crossing.ravel()].ravel()]))
        keep &= ~bad
        v[pinched[~keep]] = v0[pinched[~keep]]
    else:
        if len(crossings_near(v, f, np.flatnonzero(any3(np.isin(f, pinched))))):
            return v0, 0
    # a group left on its point is tried alone, each copy towards its own neighbours' mean
    # (a neighbour's crossing undid it above, whichever group made that crossing)
    retry = unique_ints(group[~keep])[:PINCH_RETRIES]
    boxes = FaceBoxes(v, f) if len(retry) else None
    degree = np.bincount(f.ravel(), minlength=len(v0)) if len(retry) else None
    for g in retry:
        members = np.flatnonzero(group == g)
        near = np.flatnonzero(any3(np.isin(f, pinched[members])))
        inward = ring[members] - v0[pinched[members]]
        inward /= np.maximum(np.linalg.norm(inward, axis=1, keepdims=True), 1e-300)
        # every copy moved; else every copy but one, the copies with most faces left first
        # (at a triple point of a Sponza -> Suzanne frame, moving all three crossed, and so
        # did leaving either small sheet's copy; leaving the main sheet's copy did not)
        order = members[np.argsort(-degree[pinched[members]], kind="stable")] if len(members) > 2 else []
        for fixed in [None, *order]:
            moves = members != fixed  # all True for None
            v[pinched[members[moves]]] = v0[pinched[members[moves]]] + PINCH_SEPARATION * diag * inward[moves]
            boxes.update(v, near)
            if not len(crossings_near(v, f, near, boxes)):
                keep[members] = True
                break
            v[pinched[members]] = v0[pinched[members]]
            boxes.update(v, near)
    return v, int(keep.sum())


def _tiny_actions(removed: int) -> list[str]:
    """The repair action of :func:`~.solid.drop_tiny_bodies` having removed ``removed`` bodies."""
    if not removed:
        return []
    return [f"dropped {removed} speck bod{'y' if removed == 1 else 'ies'} (each smaller than a cube "
            f"{TINY_BODY_SIDE:g} of the diagonal on a side: no printer makes them, a print service counts "
            f"each as a shell)"]


def simplified_action(faces: int, record: dict) -> str:
    """The action line of a simplification that kept a solid of ``faces`` triangles."""
    dropped = record.get("pinched_off_bodies_dropped", 0)
    stages = record.get("stages", 1)
    text = f"simplified to {faces} faces" + (f" in {stages} stages" if stages > 1 else "") + (
        f" (and dropped {dropped} sliver bod{'y' if dropped == 1 else 'ies'} it pinched off)" if dropped else "")
    if "genus_from" in record:
        before, after = record["genus_from"], record["genus_to"]
        n = abs(before - after)
        text += (f"; genus {before} -> {after}: it {'closed' if after < before else 'opened'} {n} "
                 f"hole{'' if n == 1 else 's'} narrower than its edges (a larger face budget keeps more)")
    return text


def drop_specks(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Remove bodies under :data:`SPECK_FRACTION` of the total volume; return the count. A
    cavity (a part of negative volume: a hollow's inner wall) counts by its size, so it is kept
    unless it is a speck of void (it was dropped whatever its size, filling the hollow).

    Bodies are the closed solid's vertex-connected surfaces, each with its own signed volume,
    not manifold3d's ``decompose``, which from 4.0 keeps a cavity with the body around it: the
    specks of void a thickened level set leaves inside a fold (11 in the benchmark's folded
    frame) were then kept, no decimation of the rebuild stayed a solid, and it was redone on
    a coarser grid (13.7 s, where manifold3d 3.5.5 on the same machine took 4.8 s).
    """
    if len(faces) == 0 or solid_of(vertices, faces) is None:
        return vertices, faces, 0
    return drop_small_bodies(vertices, faces, lambda volume: SPECK_FRACTION * volume.sum())


def make_printable(
    vertices: np.ndarray, faces: np.ndarray, target_faces: int = 50_000, *, keep_if_valid: bool = True,
    thicken: float = 0.0, thicken_cells: float = 0.0, before: SolidCheck | None = None, keep_up_to: int = 0,
    settle: bool = False,
) -> tuple[np.ndarray, np.ndarray, RepairRecord]:
    """A printable solid from any mesh, at most about ``target_faces`` triangles.

    A mesh that is already a printable solid keeps its triangles (only simplified if over
    budget), and so does a closed solid whose only fault is some crossing triangle pairs
    (a small fold, or a thin part whose sides passed through each other): its vertices near
    the crossings are smoothed and pushed apart until none cross (:func:`_untangle_in_place`).
    Closed bodies that overlap each other (an assembly exported as one file) are joined by
    their exact union (:func:`~sculpt_cli.printable.union.union_bodies`), keeping their own
    triangles, when that gives a printable solid. Any other is rebuilt by :func:`winding_remesh` (pushed out by ``thicken``, in the mesh's
    units, so thin folds survive as walls). If a rebuild is still not printable
    (near-coincident sheets the grid cannot separate), it is redone thickened by half a
    grid cell, then a whole one, which fuses such sheets. ``thicken_cells`` starts the
    first attempt at that many grid cells of thickening (blend frames use 0.5: their
    rebuilds are nearly always folds, and skipping the doomed attempt halves the time).
    ``before`` is the input's :func:`check_solid` result when the caller already has it.
    ``keep_up_to``: a solid that keeps its own triangles is not simplified if it has at most
    this many (over that, to ``target_faces`` as ever). Blend passes the face count its
    source's rebuild could not be simplified below, so that each frame does not try again
    (Sponza's 115k faces: 8-17 s a frame, ending at 98-107k).
    ``settle``: a rebuild on the face budget's grid that the grid pushed out further than
    ``thicken`` is settled back onto ``thicken`` (:func:`settle_onto_offset`) where that keeps
    it a printable solid of the same genus (blend frames: their folds print as walls
    ``thicken`` a side, not half a grid cell).

    Returns:
        ``(vertices, faces, record)``; ``record.after.printable`` tells whether it worked.
    """
    rec = RepairRecord()
    v0, f0 = np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64)
    # the budget of a mesh that keeps its triangles
    kept_faces = max(target_faces, len(f0)) if len(f0) <= keep_up_to else target_faces
    if before is None and keep_if_valid and len(f0) > kept_faces:
        # Over budget: a closed outward solid is decimated first, and only what gets written
        # is searched for crossings; the whole mesh's own search (the dearest part of its
        # check: 0.9 of 1.3 s on a 327k-face frame) runs only if that does not give a solid.
        before = check_solid(v0, f0, intersections=False)
        if before.closed_outward:
            v1, f1, tiny = drop_tiny_bodies(v0, f0, before)
            v, f, simplify, checked = simplify_checked(v1, f1, kept_faces, attempts=1, mend_up_to=MEND_PAIRS,
                                                        genus=before.genus)
            if checked is not None and checked.printable:
                rec.before = replace(before, self_intersections=None)  # not searched
                rec.actions.extend(_tiny_actions(tiny) + [simplified_action(len(f), simplify)])
                rec.simplify, rec.after = simplify, checked
                return v, f, rec
        before = with_crossings(before, v0, f0)
    rec.before = before or check_solid(v0, f0, intersections="if_closed")
    if keep_if_valid and rec.before.printable:
        v1, f1, tiny = drop_tiny_bodies(v0, f0, rec.before)
        v, f, rec.simplify, checked = simplify_checked(v1, f1, kept_faces, genus=rec.before.genus)
        rec.actions.extend(_tiny_actions(tiny))
        if rec.simplify.get("simplified"):
            rec.actions.append(simplified_action(len(f), rec.simplify))
        if checked is None and tiny:  # whole bodies taken from a crossing-free solid: none cross now
            checked = replace(check_solid(v, f, intersections=False), self_intersections=0)
        rec.after = checked or rec.before  # a failed simplification returns the input unchanged
        return v, f, rec
    if keep_if_valid and _only_crossings(rec.before, f0):
        v1, left, how = _untangle_in_place(v0, f0, rec.before.crossing_pairs)
        diag = float(np.linalg.norm(np.ptp(v0, axis=0)))
        small = float(norm3(v1 - v0).max()) <= LOCAL_MAX_MOVE * diag
        # untangle's incremental search is exact (every face of a crossing pair moves in the
        # next round and is searched again), so its empty result needs no second full search
        after = check_solid(v1, f0, intersections=False) if len(left) == 0 and small else None
        if after is not None and after.printable:
            v, f, rec.simplify, checked = simplify_checked(v1, f0, kept_faces, genus=after.genus)
            moved = norm3(v1 - v0)
            rec.actions.append(f"untangled {rec.before.self_intersections} crossing triangle pair(s) "
                               f"in place ({how}): {int((moved > 0).sum())} vertices moved, at most "
                               f"{moved.max():.3g} (the mesh's own triangles kept)")
            if rec.simplify.get("simplified"):
                rec.actions.append(simplified_action(len(f), rec.simplify))
            rec.after = checked or after
            return v, f, rec
    if keep_if_valid and may_overlap(rec.before):
        joined = union_bodies(v0, f0)
        after = check_solid(joined[0], joined[1]) if joined is not None else None
        if after is not None and after.printable:
            v, f, info = joined
            v, f, rec.simplify, checked = simplify_checked(v, f, kept_faces, genus=after.genus)
            rec.actions.extend(_union_actions(info))
            if rec.simplify.get("simplified"):
                rec.actions.append(simplified_action(len(f), rec.simplify))
            rec.after = checked or after
            return v, f, rec
    windings = None if rec.before.watertight else sheet_windings(v0, f0)
    if thicken <= 0 and thicken_cells <= 0 and mostly_flat_sheet(windings):
        # a relief or a height field: just behind a sheet the winding number is 1/2 plus what
        # the rest of the sheet subtends, near 0 here, so its level set is a perforated skin
        # along the back (a 60 x 60 relief came out "printable" with genus 136), not a solid
        rec.actions.append("not rebuilt: an open sheet with nothing to enclose (thicken it into a wall)")
        rec.after = SolidCheck("NoVolume", False, 0.0, 0, 0.0, 0, len(f0), 0)
        return v0, f0, rec
    feature = _wall_to_resolve(v0, f0, target_faces, thicken, thicken_cells)
    fine = math.isfinite(feature)  # walls or gaps under a cell: a finer grid, kept whatever its faces
    grid_faces = target_faces
    if not fine and windings is not None and np.mean(np.abs(windings) < SHEET_WINDING) > PILOT_SHEET_SHARE:
        growth = _pilot_growth(v0, f0, thicken)  # sheets: how much surface the level set will have
        if growth > PILOT_TOLERANCE:  # (a level set under the budget is left as it comes)
            grid_faces = max(100, int(target_faces / growth))
    why = ""
    asked_thicken = thicken
    if fine:
        cell = grid_edge(v0, f0, target_faces, feature=feature)
        why = (f"grid refined for walls or gaps {feature:.3g} thin (under one cell of the face budget's "
               f"grid, {grid_edge(v0, f0, target_faces):.3g}, which loses them)")
        if feature < 0.999 * FEATURE_CELLS * cell:
            # thinner than even the finest grid allowed keeps: thickened until it does, a solid
            # a little thicker than the file instead of lace
            extra = (FEATURE_CELLS * cell - feature) / 2.0
            thicken += extra
            why += (f"; thickened {extra:.3g} on each side, {feature:.3g} being under {FEATURE_CELLS:g} "
                    f"cells of the finest grid allowed ({cell:.3g})")
    v, f, rec.actions, rec.after, rec.simplify = _rebuild(
        v0, f0, target_faces, grid_faces, thicken, thicken_cells,
        oversize=None if fine else OVERSIZE * target_faces, feature=feature)
    if why:
        rec.actions.insert(0, why)
    if fine and not rec.after.printable:
        # every rung of the refined grid still crossed itself (a humanoid's waist of thin CAD
        # shells: 31 and 6 pairs left on its last two rungs, the mend undoing neither): the
        # budget's coarser grid, thickened by half its cell, so the thin walls come out as one
        # thicker solid (unthickened, that waist's outer shell fell apart into fragments)
        v2, f2, actions2, after2, simplify2 = _rebuild(v0, f0, target_faces, target_faces,
                                                       max(asked_thicken, 0.5 * grid_edge(v0, f0, target_faces)),
                                                       thicken_cells, oversize=OVERSIZE * target_faces)
        if after2.printable:
            actions2.insert(0, f"{why}; its level sets crossed themselves at every thickening, so rebuilt on "
                               f"the face budget's grid instead, thickened by half its cell")
            return v2, f2, replace(rec, actions=actions2, after=after2, simplify=simplify2)
    abandoned = rec.after.status == "OverBudget"
    if not fine and (rec.after.printable or abandoned) and len(f) > BUDGET_SLACK * target_faces:
        # The level set came out over budget (more area than the grid was sized for) and either
        # far over it, or no decimation kept it a solid (thin slabs cross themselves when
        # decimated): rebuild once on a grid coarse enough for it.
        coarser = max(100, int(0.9 * grid_faces * target_faces / len(f)))  # faces go as 1 / edge^2
        v2, f2, actions2, after2, simplify2 = _rebuild(v0, f0, target_faces, coarser, thicken, thicken_cells)
        if after2.printable and (abandoned or len(f2) < len(f)):
            why = (f"over {OVERSIZE:g}x the budget" if abandoned
                   else "which no simplification kept a solid")
            actions2.append(f"rebuilt on a coarser grid (the first level set: {len(f)} faces for a budget "
                            f"of {target_faces}, {why})")
            v, f, rec.actions, rec.after, rec.simplify = v2, f2, actions2, after2, simplify2
        elif abandoned:  # the coarser grid did not give a solid either: finish the first after all
            v, f, rec.actions, rec.after, rec.simplify = _rebuild(v0, f0, target_faces, grid_faces, thicken,
                                                                  thicken_cells)
    if settle and not fine and thicken > 0 and rec.after.printable:
        v = _settle(v, f, v0, f0, thicken, rec)
    return v, f, rec


#: :func:`make_printable`: a surface with over this share of its area on sheets
#: (:data:`~sculpt_cli.geometry.sampling.SHEET_WINDING`) gets a pilot level set
#: (:func:`_pilot_growth`) of this many faces before its rebuild.
PILOT_SHEET_SHARE = 0.05
PILOT_FACES = 4000
#: A pilot that finds the level set under this many times its area's estimate leaves the
#: budget's grid as it is.
PILOT_TOLERANCE = 1.1


def _pilot_growth(v: np.ndarray, f: np.ndarray, thicken: float) -> float:
    """How many times the faces its area predicts (:func:`grid_edge`) a level set of ``v (V,
    3)``, ``f (F, 3)`` has: measured on a level set for :data:`PILOT_FACES` (0.05-0.6 s; within
    10 % of the ratio at 50k faces on two spherical caps, a vault, a tube section, a range scan
    and two files of open and crossing bodies, where it read 0.81-2.9).

    An open sheet's level set has more surface than the sheet (both sides near its rim, and a
    cap where the winding number crosses 1/2): sized for the sheet's area alone, a 342-face
    tube section's first level set came out at 126k faces for a budget of 50k and was thrown
    away (6.5 of 14 s). Bodies pushed into each other have less."""
    _, pf, _ = winding_remesh(v, f, PILOT_FACES, thicken=thicken, max_faces=20 * PILOT_FACES)
    return max(len(pf), 1) / PILOT_FACES


def _union_actions(info: dict) -> list[str]:
    """The repair actions of a :func:`~sculpt_cli.printable.union.union_bodies` result."""
    left = info["bodies_out"]
    actions = [f"joined {info['bodies_in']} overlapping bodies by their exact union ({left} "
               f"bod{'y' if left == 1 else 'ies'} left; their own triangles kept, cut where they meet)"]
    if info["separated"]:
        actions.append(f"separated {info['separated']} vertices where bodies touch along an edge or at a point")
    if info["dropped"]:
        actions.append(f"dropped {info['dropped']} speck bod{'y' if info['dropped'] == 1 else 'ies'} under "
                       f"{SPECK_FRACTION:.1%} of the volume (triangles a reader of the file would collapse)")
    return actions


def _wall_to_resolve(v: np.ndarray, f: np.ndarray, target_faces: int, thicken: float,
                     thicken_cells: float) -> float:
    """The wall or gap thickness of half of the surface (the median of 2,048 surface samples'
    distances, both ways along the normal, to the next surface), if it is under one cell of a
    rebuild for ``target_faces``; else ``inf``.

    A part that thin over so much of its surface (a plate, a shell: their walls read the same
    at every percentile) is lost on coarser cells; thin details and folds are left to the
    budget's grid, which fuses or thickens them (the teapot's lid rim, 3.6 % of its surface
    under one cell: refined, it took three times as long; the benchmark's folded frame, a
    quarter of its surface in folds under 0.75 cells: seven times as long, and no decimation
    reached its budget). Walls count with the first rung's thickening on each side, so a
    rebuild thickened by half a cell or more (blend frames) never refines; gaps under
    :data:`FEATURE_FLOOR` cells (near-coincident sheets, which the rebuild fuses) are not
    counted; a sheet with nothing behind it counts as the wall its thickening makes (a 100 mm
    sheet given a 0.5 mm wall on the budget's 2.3 mm cells came out as lace)."""
    from .solid import surface_ray_distances

    edge = grid_edge(v, f, target_faces)
    first = max(thicken, thicken_cells * edge)
    if 2.0 * first >= edge or len(f) == 0:
        return math.inf
    raw = surface_ray_distances(v, f, 2048, both_ways=True)
    near = np.isfinite(raw) & (raw < FEATURE_FLOOR * edge)  # near-coincident sheets: not counted
    # a ray that meets nothing leaves a sheet: thickened, its wall is the thickening alone
    walls = np.where(np.isfinite(raw), raw, 0.0 if first > 0 else np.inf)[~near] + 2.0 * first
    walls = walls[np.isfinite(walls)]
    if len(walls) < 200:
        return math.inf
    feature = float(np.median(walls))
    return feature if feature < edge else math.inf


def _rebuild(v0: np.ndarray, f0: np.ndarray, target_faces: int, grid_faces: int, thicken: float,
             thicken_cells: float, oversize: float | None = None, feature: float = math.inf):
    """The rebuild ladder of :func:`make_printable`, its grid sized for ``grid_faces`` (and
    for walls of ``feature``, see :func:`grid_edge`).

    A level set of more than ``oversize`` faces is given up at once (its status
    ``OverBudget``), before the clean-up, checks and simplification it would not survive.
    Returns ``(vertices, faces, actions, after (SolidCheck), simplify record)``.
    """
    edge = grid_edge(v0, f0, grid_faces, feature=feature)
    ladder = sorted({max(thicken, thicken_cells * edge), max(thicken, 0.5 * edge), max(thicken, 1.0 * edge)})
    attempt = 0
    grid_cache: dict = {}  # the rungs share one grid and its distances
    simplify: dict = {}
    while True:
        actions: list[str] = []
        limit = None if oversize is None else int(oversize)
        v, f, edge = winding_remesh(v0, f0, grid_faces, thicken=ladder[attempt], pad_for=ladder[-1],
                                    cache=grid_cache, max_faces=limit, feature=feature)
        actions.append(f"remeshed (winding-number level set, edge {edge:.4g}"
                       + (f", thickened {ladder[attempt]:.3g})" if ladder[attempt] else ")"))
        if len(f) == 0:  # nothing encloses any volume: a flat sheet, a line, ...
            return v, f, actions, SolidCheck("NoVolume", False, 0.0, 0, 0.0, 0, 0, 0), simplify
        if limit is not None and len(f) > limit:
            return v, f, actions, SolidCheck("OverBudget", False, 0.0, 0, 0.0, 0, len(f), None), simplify
        v, f, dropped = drop_specks(v, f)
        if dropped:
            actions.append(f"dropped {dropped} speck bod{'y' if dropped == 1 else 'ies'} under "
                           f"{SPECK_FRACTION:.1%} of the volume")
        v, pinched = separate_pinches(v, f)
        if pinched:
            actions.append(f"separated {pinched} vertices where the surface touched itself")
        # Fix the rebuild before simplifying it: simplification of a broken mesh fails every
        # attempt (and costs a check each), and the fixed mesh must still meet the budget.
        after = check_solid(v, f)
        if not after.printable:
            v2, f2, fixed = weld_fins(v, f)
            if fixed:
                v2, _ = untangle(v2, f2)
                after2 = check_solid(v2, f2)
                if after2.printable:
                    v, f, after = v2, f2, after2
                    actions.append(f"welded coincident vertices, removed {fixed} fin face(s)")
        if not after.printable and after.closed_outward and 0 < (after.self_intersections or 0) <= MEND_PAIRS:
            # manifold3d's level set itself can leave a few crossing pairs where sheets pass
            # within a cell of each other (a soup of 668 touching parts: 9, 5 and 2 on the three
            # rungs, so every rung failed, 7 s each): untangled in place, as an input's are
            v2, left, _ = _untangle_in_place(v, f, after.crossing_pairs)
            moved = float(norm3(v2 - v).max())
            near = moved <= MEND_MAX_MOVE * float(np.linalg.norm(np.ptp(v, axis=0)))  # a mend, not a new shape
            after2 = check_solid(v2, f) if len(left) == 0 and near else None
            if after2 is not None and after2.printable:
                actions.append(f"untangled {after.self_intersections} crossing triangle pair(s) the level set left")
                v, after = v2, after2
        if after.printable:
            v, f, simplify, checked = simplify_checked(v, f, target_faces, genus=after.genus)
            if simplify.get("simplified"):
                actions.append(simplified_action(len(f), simplify))
            after = checked or after
        attempt += 1
        if after.printable or attempt == len(ladder):
            return v, f, actions, after, simplify


#: :func:`settle_onto_offset`: rounds of putting back the vertices around faces that settling
#: made cross, turn over or collapse.
SETTLE_ROUNDS = 8
#: :func:`settle_onto_offset`: a face settled to under this share of its area counts as collapsed,
#: and two vertices settled within this fraction of the diagonal of each other as welded.
SETTLE_SHRINK = 0.1
SETTLE_NEAR = 1e-5
#: :func:`settle_onto_offset` leaves a rebuild whose median vertex lies within this many times
#: the offset from the surface as it is (its grid was fine enough for the wall asked).
SETTLE_WORTH = 1.1


def settle_onto_offset(vertices: np.ndarray, faces: np.ndarray, surface_vertices: np.ndarray,
                       surface_faces: np.ndarray, offset: float) -> tuple[np.ndarray, int] | None:
    """A rebuild's vertices ``(V, 3)`` (faces ``(F, 3)``) moved back towards the surface it
    was rebuilt from (``surface_vertices (V', 3)``, ``surface_faces (F', 3)``): each one
    farther than ``offset`` from it slides along the line to its nearest surface point until
    it is ``offset`` away.

    A level set on a grid of cell ``h`` loses sheets thinner than about a cell, so a folded
    frame is rebuilt pushed out by half a cell at least, often more than the wall asked for:
    thin plates on a 2.9 mm grid came out 1.45 mm thicker a side where 0.5 was asked, and the
    frame with over twice its volume. Settling keeps the level set's triangles (so its
    topology, and the grid's fusing of near-coincident sheets) and puts its surface back at
    the asked offset. Where that makes faces cross, turn over (more than 90 degrees) or shrink
    under :data:`SETTLE_SHRINK` of their area, or brings two vertices within
    :data:`SETTLE_NEAR` of the diagonal of each other (a reader of the file would weld them),
    the vertices of those faces and of the faces around them keep the rebuild's positions, for
    up to :data:`SETTLE_ROUNDS` rounds.

    A rebuild whose median vertex is within :data:`SETTLE_WORTH` times ``offset`` of the
    surface is returned unmoved.

    Returns:
        ``(settled vertices, vertices moved)``, or ``None`` when faces still cross or turn
        over after the last round (the rebuild is then kept as it is).
    """
    from scipy.spatial import cKDTree

    from ..geometry.metrics import nearest_on_surface
    from .intersect import crossings_near, self_intersections

    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    dist, nearest = nearest_on_surface(v, surface_vertices, surface_faces)
    away = v - nearest
    if np.median(dist) <= SETTLE_WORTH * offset:  # the rebuild is at the offset already (a fine grid)
        return v, 0
    far = dist > offset * (1.0 + 1e-6)
    settled = v.copy()
    settled[far] = nearest[far] + away[far] * (offset / dist[far])[:, None]
    normals, areas = unit_normals(v, f), face_areas(v, f)
    near = SETTLE_NEAR * float(np.linalg.norm(np.ptp(v, axis=0)))
    reverted = None  # the faces whose corners the last round put back
    for rounds in range(SETTLE_ROUNDS + 1):
        turned = np.einsum("fd,fd->f", unit_normals(settled, f), normals) <= 0.0
        shrunk = face_areas(settled, f) < SETTLE_SHRINK * areas
        # every pair that crossed had its faces put back, so a crossing left involves one of them
        pairs = self_intersections(settled, f) if reverted is None else crossings_near(settled, f, reverted)
        bad = turned | shrunk
        bad[pairs.ravel()] = True
        # vertices brought within a rounding of each other weld in the file (a pinch's two
        # copies, or two sides of a crease meeting), which changes the solid's topology
        close = cKDTree(settled).query_pairs(near, output_type="ndarray")
        if len(close):
            # not pairs already so close in the rebuild (a pinch's copies), unless settling halved it
            was = norm3(v[close[:, 0]] - v[close[:, 1]])
            now = norm3(settled[close[:, 0]] - settled[close[:, 1]])
            close = close[(was >= near) | (now < 0.5 * was)]
        bad |= _touching(f, close.ravel(), len(v))
        if not bad.any():
            return settled, int(np.any(settled != v, axis=1).sum())
        if rounds < SETTLE_ROUNDS:
            # the bad faces' vertices and every face around them go back to the rebuild's positions
            ring = f[_touching(f, f[bad].ravel(), len(v))].ravel()
            settled[ring] = v[ring]
            reverted = np.flatnonzero(_touching(f, ring, len(v)))
    return None


def _touching(faces: np.ndarray, vertices: np.ndarray, n_vertices: int) -> np.ndarray:
    """``(F,) bool``: the faces with a corner among ``vertices`` (indices, repeats allowed)."""
    hit = np.zeros(n_vertices, dtype=bool)
    hit[vertices] = True
    return hit[faces].any(axis=1)


def _settle(v: np.ndarray, f: np.ndarray, v0: np.ndarray, f0: np.ndarray, offset: float,
            rec: RepairRecord) -> np.ndarray:
    """A printable rebuild ``v``, ``f`` of ``v0``, ``f0`` settled onto ``offset``
    (:func:`settle_onto_offset`) if that keeps it a printable solid of the same genus and
    bodies; ``rec`` says so. Otherwise ``v`` as it is."""
    out = settle_onto_offset(v, f, v0, f0, offset)
    if out is None or out[1] == 0:
        return v
    settled, moved = out
    # settle_onto_offset's last round found no crossing pair, so the check's search is left out
    check = replace(check_solid(settled, f, intersections=False), self_intersections=0)
    if not (check.printable and check.genus == rec.after.genus and check.bodies == rec.after.bodies):
        return v
    rec.actions.append(f"settled {moved} vertices back to {offset:.3g} from the surface (the grid had "
                       f"pushed it out further than the wall asked)")
    rec.after = check
    return settled


def place_repaired(vertices: np.ndarray, record: RepairRecord, size_mm: float,
                   faces: np.ndarray | None = None) -> np.ndarray:
    """Place a repaired mesh ``(V, 3)`` on the bed with its longest extent ``size_mm`` (a
    rebuild thickened by a wall grew past it) and scale ``record.after``'s volumes with it.

    With ``faces`` ``(F, 3)``, a printable mesh that placing moved is checked as its file
    will hold it (32-bit coordinates): sheets a rounding step apart can cross there (a
    gripper finger's rebuild, scaled from 98.98 to 100 mm: 4 pairs that `check` found in the
    written file), and such crossings are undone in place (``record`` says so) or, where
    they cannot be, make ``record.after`` unprintable."""
    from .export import place_on_bed

    v = np.asarray(vertices, dtype=np.float64)
    longest = float(np.ptp(v, axis=0).max()) if len(v) else 0.0
    if longest == 0:
        return v
    s = size_mm / longest
    if record.after is not None:
        record.after = replace(record.after, volume=record.after.volume * s ** 3,
                               min_body_volume=record.after.min_body_volume * s ** 3)
    placed = place_on_bed(v, size_mm)
    # moved: by more than the rounding of placing an already placed mesh again (which changes
    # about half of the frames that keep the source's triangles by a few ulps, and must not
    # cost each of them a crossing search)
    moved = len(v) and float(np.abs(placed - v).max()) > PLACED_TOLERANCE * size_mm
    if faces is None or record.after is None or not record.after.printable or not moved:
        return placed
    return _settled_as_written(placed, np.asarray(faces), record)


#: :func:`place_repaired`: moves under this fraction of ``size_mm`` are rounding, not placing.
PLACED_TOLERANCE = 1e-6


def _settled_as_written(v: np.ndarray, f: np.ndarray, record: RepairRecord) -> np.ndarray:
    """``v`` ``(V, 3)`` rounded to 32 bits as written, with the crossings rounding made undone."""
    from .intersect import self_intersections

    def stored(x: np.ndarray) -> np.ndarray:
        return x.astype(np.float32).astype(np.float64)

    pairs = self_intersections(stored(v), f)
    if len(pairs) == 0:
        return v
    mended, left, _ = _untangle_in_place(stored(v), f, pairs)
    if len(left) == 0 and len(self_intersections(stored(mended), f)) == 0:
        record.actions.append(f"untangled {len(pairs)} crossing triangle pair(s) that rounding to the "
                              f"file's 32-bit coordinates made")
        return mended
    record.after = replace(record.after, self_intersections=int(len(pairs)), crossing_pairs=pairs)
    return v


def weld_fins(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Weld coincident vertices, then remove collapsed faces and both faces of every
    duplicated pair (back-to-back "fins"), and let manifold3d rebuild the solid."""
    from ..geometry.clean import repeated_corners, weld
    from ..geometry.metrics import corner_set_keys

    v, f = weld(vertices, faces)
    ok = ~repeated_corners(f)
    _, inverse, counts = np.unique(corner_set_keys(f, len(v)), return_inverse=True, return_counts=True)
    ok &= counts[inverse.ravel()] == 1
    removed = int((~ok).sum())
    if removed == 0 and len(v) == len(vertices):
        return vertices, faces, 0
    m = solid_of(v, f[ok])
    if m is None:
        return vertices, faces, 0
    out = without_degenerates(m).to_mesh()
    return (np.asarray(out.vert_properties[:, :3], np.float64), np.asarray(out.tri_verts, np.int64), removed)
