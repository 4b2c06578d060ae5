"""Per-pair fitting of the interpolation flow (the paper's method, for one pair).

The flow is a pointwise map of R^3, so it is trained on a fresh batch of area-uniform
source surface points each iteration and applied to every vertex only at the end: one
iteration costs the same for a 500-vertex and a 500,000-vertex source.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, NamedTuple

import numpy as np
import torch
from scipy.spatial import cKDTree

from ..config import FitConfig
from ..geometry.metrics import unique_edges
from ..geometry.sampling import (SurfaceSampler, draw_by_cdf, enclosed_volume, face_areas, surface_sides,
                                 uniform_in_triangle, unit_normals)
from ..losses import chamfer_distance, fold_area_loss, neighbourhood_loss, pace_loss, volume_loss
from ..model import InterpolationFlow
from ..model.optim import Adam, RelativeGradClip
from .device import fit_threads, reproducible_on, resolve_device, seed_everything

#: ``progress(iteration, max_iterations, loss)`` callback type.
ProgressFn = Callable[[int, int, float], None]


@dataclass
class FitResult:
    """A fitted flow and how the fit went.

    Attributes:
        model: the fitted network (on ``device``), in eval mode.
        code: ``(code_dim,)`` the target's code ``E(X_b)``.
        device: where the model lives.
        iterations: iterations run.
        seconds: wall time of the optimisation.
        history: loss per iteration (total, chamfer, neighbourhood).
        stopped_early: whether a plateau ended the fit before ``iterations``.
        apply_seconds: time spent applying the flow to every vertex (set by the caller).
        threads: CPU threads torch used (results are reproducible for one thread count).
        tries: with ``BlendConfig.tries`` above 1, each try's ``seed``, final ``chamfer`` and
            ``iterations`` (set by the caller); empty for a single fit.
        seed: the seed the frames came from (with tries, the chosen one's; set by the caller).
        target_sheets: the share of the target's surface (by area) found to be an open sheet
            and covered from both sides (``FitConfig.coverage_sheets``); ``None`` when the fit
            never asked (facing-aware coverage off, or the fit ended before it began).
        facing_fallback: facing-aware coverage pulled the fit apart (its plain Chamfer term
            ended higher than where it began), so the fit went on without it from there
            (``iterations`` counts that path; ``seconds`` both).
        clipped: iterations whose gradient was scaled down (``FitConfig.grad_clip``).
        refit: ``blend``'s record of a second fit with the volume term, made because this
            pair's first fit wrapped the target inside out (``BlendConfig.refit_volume_weight``;
            set by the caller, empty when there was none).
        far_refit: ``blend``'s record of a longer second fit, made because the first ended
            farther than the 0.01 bound from the target (``BlendConfig.far_refit``; set by the
            caller, empty when there was none).
        fold_retry: ``blend``'s record of fits with further seeds, made because this seed's
            middle frames folded (``BlendConfig.fold_retries``): each one's ``seed``,
            ``folded`` share and ``chamfer``, the first this seed's; empty when there were none.
    """

    model: InterpolationFlow
    code: torch.Tensor
    device: torch.device
    iterations: int
    seconds: float
    history: dict = field(default_factory=dict)
    stopped_early: bool = False
    apply_seconds: float = 0.0
    threads: int = 0
    tries: list = field(default_factory=list)
    seed: int | None = None
    target_sheets: float | None = None
    facing_fallback: bool = False
    clipped: int = 0
    refit: dict = field(default_factory=dict)
    far_refit: dict = field(default_factory=dict)
    fold_retry: list = field(default_factory=list)

    @torch.no_grad()
    def frames(self, vertices: np.ndarray) -> np.ndarray:
        """Every step's positions for ``vertices (V, 3)``: ``(T, V, 3) float64``."""
        pts = torch.as_tensor(np.asarray(vertices), dtype=torch.float32, device=self.device)
        return self.model.apply_chunked(pts, self.code).cpu().double().numpy()


def fit_flow(
    source_vertices: np.ndarray,
    source_faces: np.ndarray,
    target_vertices: np.ndarray,
    target_faces: np.ndarray,
    config: FitConfig,
    progress: ProgressFn | None = None,
    *,
    init: InterpolationFlow | None = None,
    source_stretch: np.ndarray | None = None,
) -> FitResult:
    """Fit E and h_1..h_T so the source surface flows onto the target surface.

    Both meshes must already be in the common normalised frame.

    Args:
        source_vertices: ``(V, 3)`` source positions; ``source_faces`` ``(F, 3)``.
        target_vertices: ``(V', 3)`` target positions; ``target_faces`` ``(F', 3)``.
        config: hyperparameters; see :class:`~sculpt_cli.config.FitConfig`.
        progress: called after every iteration.
        init: start from this network (e.g. a trained checkpoint) instead of the identity;
            its architecture must match ``config``.
        source_stretch: ``(3,)`` per-axis factors already applied to ``source_vertices``
            (``blend``'s box alignment), which the written frames undo step by step; see
            ``FitConfig.terms_in_written_frames``.

    Returns:
        The fitted model and its training record.
    """
    config.validate()
    device = resolve_device(config.device)
    previous_threads = torch.get_num_threads()
    threads = fit_threads(config.threads)
    torch.set_num_threads(threads)
    try:
        with reproducible_on(device):
            result = _fit(source_vertices, source_faces, target_vertices, target_faces, config, device, progress,
                          init, source_stretch)
        result.threads = threads
        return result
    finally:
        torch.set_num_threads(previous_threads)


def unstretch_factors(stretch: np.ndarray, steps: int) -> np.ndarray:
    """``(T + 1, 3)`` per-axis factors that take the states of a fit on a source stretched
    per axis by ``stretch (3,)`` (state 0 the stretched source, state t after step t) to the
    frames as written: state ``s`` undoes the fraction ``1 - s/T`` of the stretch, so state 0
    is the source itself and state T is left as it is."""
    return np.stack([np.asarray(stretch, dtype=np.float64) ** -(1.0 - k / steps) for k in range(steps + 1)])


class ShapeData:
    """Per-shape precomputation: a surface sampler, the edges, and a target sample pool.

    Args:
        vertices: ``(V, 3)`` in the common frame; ``faces`` ``(F, 3)``.
        config: the pool and encoder-subset sizes.
        rng: draws the pool and the encoder's fixed subset.
    """

    def __init__(self, vertices, faces, config: FitConfig, rng: np.random.Generator, device):
        self.sampler = SurfaceSampler(vertices, faces)
        self.edges = unique_edges(faces)
        self.faces = np.asarray(faces, dtype=np.int64)
        pool_faces, weights = self.sampler.barycentric(config.target_pool, rng)
        pool = self.sampler.points(pool_faces, weights)  # the same draws as sampler.sample
        #: ``(F, 3)`` unit face normals
        self.face_normals = unit_normals(self.sampler.vertices, self.faces)
        self._pool_faces, self._pool_np = pool_faces, pool
        self._sheets = config.coverage_sheets
        self._pool_normals: np.ndarray | None = None
        #: the share of the pool on sheets (see :attr:`pool_normals`); ``None`` until computed
        self.sheet_share: float | None = None
        # queried 512 times an iteration: 32-point leaves, unbalanced, measured 3 % faster a
        # fit iteration than scipy's defaults (the same exact nearest neighbours)
        self.pool_tree = cKDTree(pool, leafsize=32, balanced_tree=False, compact_nodes=False)
        self.v = torch.as_tensor(vertices, dtype=torch.float32, device=device)
        self.pool = torch.as_tensor(pool, dtype=torch.float32, device=device)
        self.encode_idx = torch.as_tensor(
            rng.choice(config.target_pool, min(config.encoder_point_count, config.target_pool),
                       replace=False),
            device=device)
        self.device = device

    @property
    def pool_normals(self) -> np.ndarray:
        """``(P, 3)`` the pool points' unit normals (their faces'), each turned to face out of
        the surface (:func:`~sculpt_cli.geometry.sampling.surface_sides`); on a sheet, where
        either side is outside, every other point's reversed, so that both sides are
        covered (with ``FitConfig.coverage_sheets``). Computed when first asked for."""
        if self._pool_normals is None:
            n = self.face_normals[self._pool_faces]
            if self._sheets:
                side = surface_sides(self.sampler.vertices, self.faces, self._pool_np, self._pool_faces,
                                     n).astype(np.float64)
                sheet = side == 0
                self.sheet_share = float(sheet.mean())
                side[sheet] = np.where(np.arange(len(side))[sheet] % 2 == 0, 1.0, -1.0)
                n = n * side[:, None]
            self._pool_normals = n
        return self._pool_normals


#: Frame-area draws (``FitConfig.frame_area_share``) follow every face of a source with at
#: most this many vertices; a larger source is followed on a panel of
#: :data:`FRAME_PANEL_FACES` faces drawn once by area, so an update's cost does not grow
#: with the source (vase_50k, 65,666 vertices: 11,159 corners mapped an update).
FRAME_ALL_VERTICES = 12_288
FRAME_PANEL_FACES = 4096


class _FramePanel:
    """Source faces whose area on the last step's surface is followed during a fit.

    ``faces`` ``(P,)`` indices into the source's faces, ``corners`` ``(K,)`` the vertices
    they use, ``local`` ``(P, 3)`` their corners as positions in ``corners``, and
    ``prior`` ``(P,)`` what a face's last-step area is divided by before drawing by it:
    1 when every face is followed, its source area when the panel was drawn by area (so
    the draws still go by last-step area).
    """

    def __init__(self, sampler: SurfaceSampler, rng: np.random.Generator):
        faces = sampler.faces
        if len(sampler.vertices) <= FRAME_ALL_VERTICES:
            self.faces = np.arange(len(faces))
            self.prior = np.ones(len(faces))
        else:
            self.faces, _ = sampler.barycentric(FRAME_PANEL_FACES, rng)
            self.prior = np.maximum(face_areas(sampler.vertices, faces[self.faces]), 1e-300)
        self.corners, inverse = np.unique(faces[self.faces], return_inverse=True)
        self.local = inverse.reshape(-1, 3)
        self._stand_in: np.ndarray | None = None
        self._sampler = sampler

    def stand_in(self) -> np.ndarray | None:
        """``(F,)`` for every source face the panel face nearest it on the source that faces
        the same way (nearest in (centroid, normal) space, a unit of normal difference
        counting as much as the source's diagonal: never the face across a thin wall), whose
        last-step normal it is given; ``None`` when every face is followed."""
        if len(self.faces) == len(self._sampler.faces):
            return None
        if self._stand_in is None:
            v, f = self._sampler.vertices, self._sampler.faces
            scale = float(np.linalg.norm(np.ptp(v, axis=0))) or 1.0
            key = np.hstack([v[f].mean(axis=1), scale * unit_normals(v, f)])
            self._stand_in = self.faces[cKDTree(key[self.faces]).query(key, workers=1)[1]]
        return self._stand_in


class PairData:
    """A (source, target) pair for :func:`pair_loss`; the source may be stretched per axis.

    Args:
        source, target: their :class:`ShapeData`.
        stretch: ``(3,)`` per-axis factors applied to the source (the fit frame).
        prestretch: ``(3,)`` factors the source's vertices already carry (``blend``'s box
            alignment). Frames are written with ``stretch * prestretch`` undone gradually
            (see :meth:`frame_scales`).
    """

    def __init__(self, source: ShapeData, target: ShapeData, stretch=None, prestretch=None):
        self.source, self.target = source, target
        self.device = source.device
        self.stretch_np = np.ones(3) if stretch is None else np.asarray(stretch, dtype=np.float64)
        self.stretch = torch.as_tensor(self.stretch_np, dtype=torch.float32, device=self.device)
        self.box_stretch = self.stretch_np * (1.0 if prestretch is None else np.asarray(prestretch, np.float64))
        self._frame_scales: dict[int, torch.Tensor | None] = {}
        self._volume_paths: dict[tuple, torch.Tensor | None] = {}
        self.edges = source.edges
        self.faces = source.faces
        self.pool, self.pool_tree = target.pool, target.pool_tree
        self._panel: _FramePanel | None = None
        self._frame_faces: np.ndarray | None = None  # what frame-area draws pick from, and
        self._frame_cdf: np.ndarray | None = None  # their cumulative probabilities
        self._frame_normals: np.ndarray | None = None  # see frame_normals

    @property
    def frame_normals(self) -> np.ndarray:
        """``(F, 3)`` the source faces' unit normals on the last step's surface, for
        ``coverage_facing``: the stretched source's until the first
        :meth:`update_frame_areas` (computed when first asked for, so that pairs built without
        the term, a training batch's every iteration among them, never pay for it)."""
        if self._frame_normals is None:
            self._frame_normals = unit_normals(self.source.sampler.vertices * self.stretch_np, self.faces)
        return self._frame_normals

    @classmethod
    def from_meshes(cls, sv, sf, tv, tf, config: FitConfig, rng, device, prestretch=None) -> "PairData":
        return cls(ShapeData(sv, sf, config, rng, device), ShapeData(tv, tf, config, rng, device),
                   prestretch=prestretch)

    def frame_scales(self, steps: int) -> torch.Tensor | None:
        """:func:`unstretch_factors` of this pair's box stretch as a ``(T + 1, 3)`` tensor
        (cached), or ``None`` without a stretch."""
        if steps not in self._frame_scales:
            self._frame_scales[steps] = None if np.allclose(self.box_stretch, 1.0) else torch.as_tensor(
                unstretch_factors(self.box_stretch, steps), dtype=torch.float32, device=self.device)
        return self._frame_scales[steps]

    def volume_path(self, steps: int, written: bool) -> torch.Tensor | None:
        """``(T + 1,)`` the volume frame t is expected to enclose, geometric from the source's
        (as the frames are written with ``written``, else as fitted) to the target's
        (cached); ``None`` unless both surfaces are closed and enclose positive volumes."""
        key = (steps, written)
        if key not in self._volume_paths:
            vs = enclosed_volume(self.source.sampler.vertices, self.faces)
            vt = enclosed_volume(self.target.sampler.vertices, self.target.faces)
            path = None
            if vs is not None and vt is not None and vs > 0 and vt > 0:
                vs *= float(np.prod(self.stretch_np))  # as fitted: sample_source's stretch too
                if written:
                    vs /= float(np.prod(self.box_stretch))
                path = torch.as_tensor([vs ** (1 - k / steps) * vt ** (k / steps) for k in range(steps + 1)],
                                       dtype=torch.float32, device=self.device)
            self._volume_paths[key] = path
        return self._volume_paths[key]

    def sample_source(self, n: int, rng: np.random.Generator, frame_share: float = 0.0) -> torch.Tensor:
        """``(n, 3)`` source samples (stretched), area-uniform on the source; after
        :meth:`update_frame_areas`, the last ``frame_share`` of them area-uniform on the
        last step's surface instead."""
        return self.sample_source_faces(n, rng, frame_share)[0]

    def sample_source_faces(self, n: int, rng: np.random.Generator,
                            frame_share: float = 0.0) -> tuple[torch.Tensor, np.ndarray]:
        """:meth:`sample_source` and the ``(n,)`` source faces the samples lie on."""
        sampler = self.source.sampler
        faces, weights = sampler.barycentric(n, rng)
        pts = sampler.points(faces, weights)  # the same draws as sampler.sample
        m = int(round(frame_share * n)) if self._frame_cdf is not None else 0
        if m:
            face = self._frame_faces[draw_by_cdf(self._frame_cdf, m, rng)]
            pts[n - m:] = sampler.points(face, uniform_in_triangle(m, rng))
            faces[n - m:] = face
        return torch.as_tensor(pts * self.stretch_np, dtype=torch.float32, device=self.device), faces

    @torch.no_grad()
    def update_frame_areas(self, model: InterpolationFlow, rng: np.random.Generator, areas: bool = True) -> None:
        """Measure the source faces' areas (for :meth:`sample_source`; not with ``areas``
        off) and normals (:attr:`frame_normals`) on the last step's surface: the flow applied
        without gradients to the followed faces' corners. A face the panel does not follow
        takes the normal of its :meth:`_FramePanel.stand_in`."""
        if self._panel is None:
            self._panel = _FramePanel(self.source.sampler, rng)
        panel = self._panel
        corners = self.source.v[torch.as_tensor(panel.corners, device=self.device)] * self.stretch
        last = model.apply_chunked(corners, self.code(model))[-1].cpu().double().numpy()
        normals = unit_normals(last, panel.local)
        stand_in = panel.stand_in()
        if stand_in is None:
            self._frame_normals = normals
        else:
            full = np.zeros((len(self.faces), 3))
            full[panel.faces] = normals
            self._frame_normals = full[stand_in]
        if not areas:
            return
        weight = face_areas(last, panel.local) / panel.prior
        total = float(weight.sum())
        if not (total > 0 and np.isfinite(total)):  # a collapsed or broken state: source draws only
            self._frame_cdf = None
            return
        self._frame_faces = panel.faces
        self._frame_cdf = np.cumsum(weight) / total
        self._frame_cdf[-1] = 1.0

    def frame_state(self) -> tuple:
        """What :meth:`update_frame_areas` has measured so far (and the panel it measures
        on), for :meth:`set_frame_state` to put back."""
        return self._panel, self._frame_faces, self._frame_cdf, self._frame_normals

    def set_frame_state(self, state: tuple) -> None:
        self._panel, self._frame_faces, self._frame_cdf, self._frame_normals = state

    def source_vertices(self, idx: torch.Tensor) -> torch.Tensor:
        return self.source.v[idx] * self.stretch

    def encode_points(self) -> torch.Tensor:
        """``(M, 3)`` the fixed target subset the encoder sees."""
        return self.target.pool[self.target.encode_idx]

    def encode_source_points(self) -> torch.Tensor:
        """``(M, 3)`` the fixed source subset, stretched as the steps see the source."""
        return self.source.pool[self.source.encode_idx] * self.stretch

    def code(self, model: InterpolationFlow) -> torch.Tensor:
        """The steps' code for this pair (``E(X_b)``, and ``E(X_a)`` if the model uses it)."""
        if model.encode_source:
            return model.encode(self.encode_points(), self.encode_source_points())
        return model.encode(self.encode_points())


class LossTerms(NamedTuple):
    """One evaluation of the fitting loss (:func:`pair_loss`), scalar tensors."""

    loss: torch.Tensor
    """the weighted sum, with gradients"""
    chamfer: torch.Tensor
    """the Chamfer term as the loss has it"""
    neighbourhood: torch.Tensor
    """the neighbourhood term (0 when off)"""
    fold: torch.Tensor
    """the weighted sum of the folding, area and volume terms (0 when all are off)"""
    chamfer_plain: torch.Tensor
    """the Chamfer term with every target point paired with its nearest (no gradients; the
    term itself without ``facing``)"""


@dataclass
class Batch:
    """One iteration's draw (see :func:`draw_batch`).

    Attributes:
        points: ``(N, 3)`` the points mapped through the steps: ``k`` area-uniform source
            samples, then the ends of ``ne`` edges (first ends, then second ends), then the
            ``3 nf`` corners of the followed faces.
        sel: ``(target_points,)`` indices into the target pool for the coverage half.
        sample_faces: ``(k,)`` the source faces the samples lie on.
    """

    points: torch.Tensor
    sel: torch.Tensor
    k: int
    ne: int
    nf: int
    face_edges: bool
    sample_faces: np.ndarray | None = None


def draw_batch(data: PairData, config: FitConfig, rng: np.random.Generator) -> Batch:
    """The random part of an iteration; it does not depend on the network."""
    device = data.device
    use_faces = (config.fold_weight > 0 or config.area_weight > 0) and len(data.faces) > 0
    nf = config.batch_faces if use_faces else 0
    face_edges = bool(nf) and config.edges_from_faces and config.neighbourhood_weight > 0
    k = config.batch_points
    ne = 0 if face_edges or config.neighbourhood_weight == 0 else min(config.batch_edges, len(data.edges))
    pts, sample_faces = data.sample_source_faces(k, rng, config.frame_area_share)
    sel = torch.as_tensor(rng.choice(config.target_pool, config.target_points, replace=False), device=device)
    parts = [pts]
    if ne:
        e = torch.as_tensor(data.edges[rng.integers(0, len(data.edges), ne)], device=device)
        parts += [data.source_vertices(e[:, 0]), data.source_vertices(e[:, 1])]
    if nf:
        f = torch.as_tensor(data.faces[rng.integers(0, len(data.faces), nf)], device=device)
        parts.append(data.source_vertices(f.reshape(-1)))
    return Batch(torch.cat(parts) if len(parts) > 1 else pts, sel, k, ne, nf, face_edges, sample_faces)


def pair_loss(model: InterpolationFlow, data: PairData, config: FitConfig, rng: np.random.Generator,
              facing: bool = False):
    """One stochastic evaluation of the training loss on a pair, a :class:`LossTerms`; with
    ``facing``, the coverage half pairs by ``config.coverage_facing`` (see :func:`batch_loss`).
    """
    b = draw_batch(data, config, rng)
    return batch_loss(b, model.trajectory(b.points, data.code(model)), data, config, facing)


def batch_loss(b: Batch, traj: list[torch.Tensor], data: PairData, config: FitConfig, facing: bool = False):
    """The loss of a drawn batch given its positions after every step, ``traj``: ``T``
    tensors ``(N, 3)``, a :class:`LossTerms`. With ``facing`` (and
    ``config.coverage_facing`` above 0) a target point whose nearest mapped point faces away
    is paired by position and normal, the mapped points' normals those of
    :attr:`PairData.frame_normals` (samples) and of the followed faces in ``traj``."""
    device = data.device
    batch, k, ne, nf = b.points, b.k, b.ne, b.nf
    out = traj[-1]
    facing_args = {}
    if facing and config.coverage_facing > 0:
        facing_args = {"facing_weight": config.coverage_facing,
                       "cover_normals": data.target.pool_normals[b.sel.cpu().numpy()],
                       "among_normals": _mapped_normals(b, out, data) if config.coverage_from_all
                       else data.frame_normals[b.sample_faces]}
    if config.chamfer_target == "pool":
        cd, plain = chamfer_distance(out[:k], data.pool, target_tree=data.pool_tree, form=config.chamfer_form,
                                     coverage_weight=config.coverage_weight, coverage_subset=b.sel,
                                     coverage_pred=out if config.coverage_from_all else None, with_plain=True,
                                     **facing_args)
    else:
        target = data.pool[b.sel]
        cd, plain = chamfer_distance(out[:k], target, target_tree=cKDTree(target.detach().cpu().numpy()),
                                     form=config.chamfer_form, coverage_weight=config.coverage_weight,
                                     with_plain=True, **facing_args)
    e1 = k + 2 * ne
    scales = data.frame_scales(len(traj)) if config.terms_in_written_frames else None
    def states(sl: slice) -> torch.Tensor:
        """``(T + 1, n, 3)`` the batch points ``sl`` at the source and after every step, as
        the frames are written when ``scales`` is set."""
        out = torch.stack([batch[sl]] + [p[sl] for p in traj])
        return out * scales[:, None, :] if scales is not None else out

    corners = states(slice(e1, None)).reshape(len(traj) + 1, nf, 3, 3) if nf else None
    if b.face_edges:
        # edges (0,1), (1,2), (2,0) of every followed face: (T + 1, 3 nf, 3) per end
        ends_i = corners.reshape(len(traj) + 1, 3 * nf, 3)
        ends_j = corners[:, :, [1, 2, 0]].reshape(len(traj) + 1, 3 * nf, 3)
        nb = _edge_term(config, ends_i, ends_j)
    elif ne:
        ends = states(slice(k, e1))  # (T + 1, 2 ne, 3)
        nb = _edge_term(config, ends[:, :ne], ends[:, ne:])
    else:
        nb = torch.zeros((), device=device)
    loss = config.chamfer_weight * cd + config.neighbourhood_weight * nb
    if nf:
        fold, area = fold_area_loss(corners, margin=config.fold_margin, area_factor=config.area_factor)
        fa = config.fold_weight * fold + config.area_weight * area
        path = data.volume_path(len(traj), config.terms_in_written_frames) if config.volume_weight > 0 else None
        if path is not None:
            fa = fa + config.volume_weight * volume_loss(corners, len(data.faces), path, config.volume_floor)
        loss = loss + fa
    else:
        fa = torch.zeros((), device=device)
    if config.pace_weight > 0:
        loss = loss + config.pace_weight * pace_loss(states(slice(0, k)))
    return LossTerms(loss, cd, nb, fa, plain)


def _mapped_normals(b: Batch, out: torch.Tensor, data: PairData) -> np.ndarray:
    """``(N, 3)`` unit normals on the last step's surface of every point of batch ``b``,
    whose positions there are ``out (N, 3)``: a sample its face's (as of the last
    :meth:`PairData.update_frame_areas`), a followed face's corner that face's, computed from
    ``out`` itself; an edge end NaN (unknown)."""
    normals = np.full((len(out), 3), np.nan)
    normals[:b.k] = data.frame_normals[b.sample_faces]
    if b.nf:
        e1 = b.k + 2 * b.ne
        corners = out[e1:e1 + 3 * b.nf].detach().cpu().double().numpy()
        normals[e1:e1 + 3 * b.nf] = np.repeat(unit_normals(corners, np.arange(3 * b.nf).reshape(-1, 3)), 3, axis=0)
    return normals


def _edge_term(config: FitConfig, ends_i: torch.Tensor, ends_j: torch.Tensor) -> torch.Tensor:
    """The neighbourhood term on edges whose ends are ``(T + 1, E, 3)`` (source, then each step)."""
    if config.neighbourhood_on == "every_step":
        return neighbourhood_loss(ends_i[:-1], ends_j[:-1], ends_i[1:], ends_j[1:])
    return neighbourhood_loss(ends_i[0], ends_j[0], ends_i[-1], ends_j[-1])


def empty_history() -> dict[str, list[float]]:
    """The per-iteration loss record of a fit, before its first iteration."""
    return {"loss": [], "chamfer": [], "chamfer_plain": [], "neighbourhood": [], "fold": []}


def cosine_lr(config: FitConfig, it: int, total: int) -> float:
    """The learning rate of iteration ``it`` (1-based) of ``total`` under ``config``."""
    frac = (it - 1) / max(total - 1, 1)
    return config.lr * (config.lr_floor + (1 - config.lr_floor) * 0.5 * (1 + math.cos(math.pi * frac)))


def build_model(config: FitConfig) -> InterpolationFlow:
    """A fresh (identity) flow with ``config``'s architecture."""
    return InterpolationFlow(config.steps, config.code_dim, config.hidden, config.layers, config.input_scale,
                             config.activation, encode_source=config.encode_source,
                             encoder_width=config.encoder_width, encoder_layers=config.encoder_layers,
                             encoder_input_scale=config.encoder_input_scale,
                             input_scale_last=config.input_scale_last)


#: A fit whose plain Chamfer term (every target point paired with its nearest) ends this many
#: times above where it stood when facing-aware coverage began has been pulled apart by it,
#: and is refitted from there without it (see :func:`_fit`).
FACING_FALLBACK_RISE = 1.05


class _Snapshot:
    """Everything a fit carries from one iteration to the next, as it stood after iteration
    ``it``: the network, the optimizer's moments and rate, the gradient clip's average, the
    random generator, the last step's measured areas and normals (and the panel they are
    measured on), and the plateau tracking ``plateau``; restored, the fit goes on as if the
    iterations since had not run."""

    def __init__(self, it: int, model: InterpolationFlow, opt: Adam, clip: RelativeGradClip, data: PairData,
                 rng: np.random.Generator, plateau: tuple):
        self.it, self.plateau = it, plateau
        self.clip = clip.state()
        self.params = {k: v.detach().clone() for k, v in model.state_dict().items()}
        self.moments = [m.clone() for m in opt.exp_avg], [v.clone() for v in opt.exp_avg_sq]
        self.step_count, self.lr = opt.step_count, opt.lr
        self.rng = rng.bit_generator.state
        self.frame = data.frame_state()

    def restore(self, model: InterpolationFlow, opt: Adam, clip: RelativeGradClip, data: PairData,
                rng: np.random.Generator) -> tuple:
        """Put ``model``, ``opt``, ``clip``, ``data`` and ``rng`` back as they were; the plateau
        tracking."""
        clip.set_state(self.clip)
        model.load_state_dict(self.params)  # in place: the flat optimizer's views stay valid
        for mine, saved in zip(opt.exp_avg + opt.exp_avg_sq, self.moments[0] + self.moments[1]):
            mine.copy_(saved)
        opt.step_count, opt.lr = self.step_count, self.lr
        rng.bit_generator.state = self.rng
        data.set_frame_state(self.frame)
        return self.plateau


def _pulled_apart(plain: list[float], since: int, window: int = 25) -> bool:
    """Whether the plain Chamfer term's last ``window`` iterations average over
    :data:`FACING_FALLBACK_RISE` times its ``window`` before iteration ``since``."""
    if since < window or len(plain) < since + window:
        return False
    return float(np.mean(plain[-window:])) > FACING_FALLBACK_RISE * float(np.mean(plain[since - window:since]))


def _fit(sv, sf, tv, tf, config: FitConfig, device, progress, init=None, source_stretch=None) -> FitResult:
    rng = seed_everything(config.seed)
    data = PairData.from_meshes(sv, sf, tv, tf, config, rng, device, prestretch=source_stretch)
    model = (init if init is not None else build_model(config)).to(device)
    opt = Adam(model.parameters(), lr=config.lr, flat=True)
    clip = RelativeGradClip(config.grad_clip)
    history = empty_history()
    smoothed, best, since_best, plateaus = None, float("inf"), 0, 0
    use_facing = config.coverage_facing > 0
    snapshot: _Snapshot | None = None
    fell_back = False
    total, done = config.iterations, 0  # the progress bar's length and position

    start = time.perf_counter()
    it = 0
    stopped_early = False
    model.train()
    while it < config.iterations:
        it += 1
        if config.lr_schedule == "cosine":
            opt.lr = cosine_lr(config, it, config.iterations)
        facing = use_facing and not fell_back and it > config.coverage_facing_start
        if facing and snapshot is None:
            snapshot = _Snapshot(it - 1, model, opt, clip, data, rng, (smoothed, best, since_best, plateaus))
        if it > 1 and (it - 1) % config.frame_area_every == 0:
            areas = config.frame_area_share > 0 and it > config.frame_area_start
            if areas or facing:
                data.update_frame_areas(model, rng, areas=areas)
            if areas:
                # the loss is measured on other samples from here on: its plateau is judged afresh
                smoothed, best, since_best = None, float("inf"), 0
        terms = pair_loss(model, data, config, rng, facing)
        opt.zero_grad()
        terms.loss.backward()
        clip(opt.grads())
        opt.step()

        value = float(terms.loss.detach())
        history["loss"].append(value)
        history["chamfer"].append(float(terms.chamfer.detach()))
        history["chamfer_plain"].append(float(terms.chamfer_plain))
        history["neighbourhood"].append(float(terms.neighbourhood.detach()))
        history["fold"].append(float(terms.fold.detach()))
        done += 1
        if progress is not None:
            progress(done, total, value)
        smoothed = value if smoothed is None else 0.9 * smoothed + 0.1 * value
        if smoothed < 0.99 * best:
            best, since_best = smoothed, 0
        else:
            since_best += 1
        end = it == config.iterations
        if since_best >= config.patience:
            plateaus += 1
            since_best = 0
            if config.lr_schedule == "cosine" or plateaus >= config.max_plateaus:
                end = True
            else:
                opt.lr *= 0.5
        if end and snapshot is not None and not fell_back \
                and _pulled_apart(history["chamfer_plain"], snapshot.it):
            # the facing rule pulled the fit apart (a target's inside reached only through a
            # narrow opening): go on from where it began as if it had been off
            smoothed, best, since_best, plateaus = snapshot.restore(model, opt, clip, data, rng)
            for values in history.values():
                del values[snapshot.it:]
            fell_back, it = True, snapshot.it
            total = done + config.iterations - it
            continue
        if end:
            stopped_early = it < config.iterations
            break
    seconds = time.perf_counter() - start
    model.eval()
    with torch.no_grad():
        code = data.code(model)
    return FitResult(model, code, device, it if config.iterations else 0, seconds, history, stopped_early,
                     target_sheets=data.target.sheet_share, facing_fallback=fell_back, clipped=clip.clipped)
