"""``blend``: two meshes in, T printable in-between sculptures and a report out.

Placement of the outputs: both meshes are centred on their bounding boxes and scaled to
unit diagonal (the common frame). With ``align_boxes`` the fit additionally stretches the
source per axis so both boxes coincide, and frame t undoes the fraction ``1 - t/T`` of that
stretch (geometrically), so frame 0 would be the source's proportions and frame T the
target's. Every written part is then scaled so its longest extent is ``--size`` mm, centred
on x = y = 0 and resting on z = 0.
"""

from __future__ import annotations

import json
import os
import platform
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from ..config import BlendConfig
from ..errors import InputError, UsageError
from ..geometry import load_mesh, normalize_frame, surface_chamfer
from ..geometry.io import STDIN, StagedFiles, check_input_path, check_writable_dir
from ..geometry.metrics import SurfaceReference, folded_share, frame_distortions
from ..printable import check_solid, make_printable, place_on_bed
from ..printable.export import mesh_bytes
from ..printable.repair import place_repaired
from .device import fit_threads, resolve_device, usable_cores
from .fit import FitResult, empty_history, fit_flow, unstretch_factors
from .naive import naive_frames, naive_pairing

#: ``progress(stage, done, total, info)``: stage is ``load``, ``fit``, ``frames``, ``export``.
ProgressFn = Callable[[str, int, int, dict], None]


@dataclass
class BlendResult:
    """What :func:`blend` wrote.

    Attributes:
        out_dir: the output folder.
        files: the frame files, in order (frame 1 .. T).
        report_path: ``out_dir/blend.json``.
        report: the same report as a dict.
    """

    out_dir: Path
    files: list[Path]
    report_path: Path
    report: dict = field(default_factory=dict)

    @property
    def unprintable(self) -> list[str]:
        """The names of the frames written that are not printable solids (the CLI exits 1)."""
        return [f["file"] for f in self.report["frames"] if not f["check"]["printable"]]


def _installed(name: str) -> str:
    """The installed distribution's version (manifold3d has no ``__version__``)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(name)
    except PackageNotFoundError:
        return "unknown"


def _versions() -> dict:
    import scipy
    import torch
    import trimesh

    from .. import __version__

    return {
        "sculpt": __version__,
        "python": platform.python_version(),
        "torch": torch.__version__,
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "trimesh": trimesh.__version__,
        "manifold3d": _installed("manifold3d"),
        "fast_simplification": _installed("fast-simplification"),
    }


def box_stretch(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Per-axis factors ``(3,)`` taking the source's box extents to the target's.

    Axes where either shape is flat are left alone; factors are kept within [1/8, 8].
    """
    es, et = np.ptp(source, axis=0), np.ptp(target, axis=0)
    big = max(es.max(), et.max())
    ok = (es > 1e-3 * big) & (et > 1e-3 * big)
    s = np.where(ok, et / np.where(ok, es, 1.0), 1.0)
    return np.clip(s, 1 / 8, 8)


#: A last frame enclosing under this fraction of the target's volume (both surfaces closed)
#: covers the target with part of its surface inside out (see :func:`fitted_frames`).
INSIDE_OUT_VOLUME = 0.1

#: The refit of an inside-out fit is written only if its last frame's Chamfer distance is at
#: most this many times the first fit's, or within :data:`CLOSE_ENOUGH`: a source with a hole
#: (a washer) made into a ball encloses more but fits the ball worse (0.0064 -> 0.0137 on the
#: quick estimate), while mug -> ball at seed 1 (0.0032 -> 0.0060) is a ball refitted, 2 % of
#: one before.
REFIT_CHAMFER_RISE = 1.5


def enclosed_share(frame: np.ndarray, faces: np.ndarray, target: np.ndarray, target_faces: np.ndarray) -> float | None:
    """The volume ``frame (V, 3)`` encloses with the source's ``faces (F, 3)`` over the volume
    the target encloses (signed: a surface turned inside out counts against itself); ``None``
    unless both are closed and the target encloses a positive volume."""
    from ..geometry.sampling import enclosed_volume

    mine, theirs = enclosed_volume(frame, faces), enclosed_volume(target, target_faces)
    return None if mine is None or theirs is None or not theirs > 0 else mine / theirs


def frame_metrics(source: np.ndarray, frames: np.ndarray, faces: np.ndarray) -> dict:
    """Per-frame distortion of ``frames (T, V, 3)`` relative to ``source (V, 3)``.

    ``flipped``: faces reversed since the previous frame; ``area_10x``: faces whose area
    share changed over 10x since the source; ``edge_distortion``: mean ``|l/l0 - 1|``;
    ``progress``: a frame's mean vertex distance from the source over the last frame's, and
    ``max_progress_lag`` its largest difference from ``t/T`` (0 for an even pace, and where
    nothing moves).
    The ``*_intermediate`` maxima leave out the last frame, which must take the target's
    shape (a thin chair leg that becomes a wide wing has to grow).
    """
    flipped, area, dist = frame_distortions(source, frames, faces)
    total = float(np.linalg.norm(frames[-1] - source, axis=1).mean()) if len(frames) else 0.0
    even = [(t + 1) / len(frames) for t in range(len(frames))]
    progress = [float(np.linalg.norm(f - source, axis=1).mean()) / total for f in frames] if total > 0 else even
    lag = max((abs(p - e) for p, e in zip(progress, even)), default=0.0)
    return {
        "progress": [round(x, 4) for x in progress],
        "max_progress_lag": round(lag, 4),
        "flipped": [round(x, 6) for x in flipped],
        "area_10x": [round(x, 6) for x in area],
        "edge_distortion": [round(x, 6) for x in dist],
        "max_flipped": round(max(flipped), 6),
        "max_area_10x": round(max(area), 6),
        "max_flipped_intermediate": round(max(flipped[:-1], default=0.0), 6),
        "max_area_10x_intermediate": round(max(area[:-1], default=0.0), 6),
    }


#: Samples each way, and reference samples, of the Chamfer distance that picks the best of
#: ``BlendConfig.tries`` fits: a quarter of the report's and its reference's, enough to rank
#: fits that differ by more than the estimator's noise (about 0.001), in 0.03-0.05 s a try.
TRY_SAMPLES, TRY_REFERENCE_SAMPLES = 4_000, 50_000


class _Relay:
    """One progress bar over several fits: a fit's ``(i, n, loss)`` shown after the ``start``
    iterations the fits before it reported, its total grown by ``more`` (fits still to come).
    ``last`` is how far this fit got by its own count (more than its history after a facing
    fallback); ``fn`` is the callback to hand a fit (``None`` without a bar)."""

    def __init__(self, progress, start: int = 0, more: int = 0):
        self.progress, self.start, self.more, self.last = progress, start, more, 0
        self.fn = None if progress is None else self

    def __call__(self, i: int, n: int, loss: float) -> None:
        self.last = i
        self.progress(self.start + i, self.start + n + self.more, loss)

    @property
    def end(self) -> int:
        """Iterations shown once this fit is done: where the next fit's bar starts."""
        return self.start + self.last


def learned_frames(sv: np.ndarray, faces: np.ndarray, tv: np.ndarray, target_faces: np.ndarray,
                   config: BlendConfig, progress=None, report_reference=None):
    """The frames of a per-pair fit (or of a trained model): ``(frames (T, V, 3), fit, stretch (3,))``.

    :func:`_learned` fits (the best of ``config.tries``, a far fit fitted again longer); where
    a middle frame then folds (:func:`folded_share` at least :data:`FOLDED_BOUND`), up to
    ``config.fold_retries`` more seeds are fitted the same way and the least folded of them
    kept (see :func:`_fold_retry`). ``report_reference``: a function returning the report's
    :class:`SurfaceReference` of the target (``seed=config.fit.seed + 1``) where the caller
    builds it anyway, so that a far fit's second look at it is not built again."""
    frames, fit, stretch, shown = _learned(sv, faces, tv, target_faces, config, progress, report_reference)
    return _fold_retry(sv, faces, tv, target_faces, config, frames, fit, stretch, progress, shown)


#: A middle frame with this share of its faces turned over since the previous frame, or grown
#: or shrunk tenfold since the source, folds (the blend issue's bound for intermediate frames).
FOLDED_BOUND = 0.01


def _fold_retry(sv, faces, tv, target_faces, config: BlendConfig, frames, fit: FitResult, stretch, progress,
                shown: int):
    """Where a middle frame of the chosen fit folds (:func:`folded_share` at least
    :data:`FOLDED_BOUND`), fit again from the next seed (after those ``tries`` used; with
    ``tries``, each retry is that many tries from its first seed), up to
    ``config.fold_retries`` times until one does not fold, and keep the least folded fit whose
    quick Chamfer distance is within :data:`CLOSE_ENOUGH` or :data:`REFIT_CHAMFER_RISE` times
    the first's. ``fit.fold_retry`` records each fit's seed, folded share and distance; the
    kept fit's ``seconds`` count them all. A cube made into the vase folds its middle frames
    at seed 0 (3.5 % of frame 5's faces turned over, the frames overshooting the vase and
    coming back) and not at seeds 1 and 2."""
    if config.fold_retries <= 0 or config.model or len(frames) < 2:
        return frames, fit, stretch
    worst = folded_share(sv, frames, faces)
    if worst < FOLDED_BOUND:
        return frames, fit, stretch
    reference = _quick_reference(tv, target_faces, config.fit.seed)
    chamfer = _quick_chamfer(frames[-1], faces, tv, target_faces, reference, config.fit.seed)
    fits = [{"seed": fit.seed, "folded": round(worst, 6), "chamfer": round(chamfer, 6)}]
    best, seconds, first = (worst, frames, fit, stretch), fit.seconds, chamfer
    for k in range(1, config.fold_retries + 1):
        # the next seeds no fit has used: with tries, each retry is as many tries from there
        cfg = replace(config, fit=replace(config.fit, seed=config.fit.seed + k * config.tries))
        f2, fit2, s2, reported = _learned(sv, faces, tv, target_faces, cfg, _Relay(progress, shown).fn)
        shown += reported
        folded, chamfer2 = folded_share(sv, f2, faces), _quick_chamfer(f2[-1], faces, tv, target_faces, reference,
                                                                        config.fit.seed)
        fits.append({"seed": fit2.seed, "folded": round(folded, 6), "chamfer": round(chamfer2, 6)})
        seconds += fit2.seconds
        if folded < best[0] and (chamfer2 <= CLOSE_ENOUGH or chamfer2 <= REFIT_CHAMFER_RISE * first):
            best = (folded, f2, fit2, s2)
        if best[0] < FOLDED_BOUND:
            break
    _, frames, fit, stretch = best
    fit.fold_retry, fit.seconds = fits, seconds
    return frames, fit, stretch


def _learned(sv: np.ndarray, faces: np.ndarray, tv: np.ndarray, target_faces: np.ndarray,
             config: BlendConfig, progress=None, report_reference=None):
    """:func:`fitted_frames`, or with ``config.tries`` above 1 the best of that many fits
    (seeds ``config.fit.seed`` onwards): the one whose last frame is closest to the target.
    ``fit.tries`` then lists every try's seed and Chamfer distance; the returned ``fit`` is the
    chosen one's, its ``seconds`` the time of all tries.

    A per-pair fit (or the best try) whose last frame ends over :data:`CLOSE_ENOUGH` from the
    target is fitted once more with ``config.far_refit`` times the iterations, and the closer
    of the two kept (see :func:`_far_refit`). Returns ``(frames, fit, stretch, iterations
    reported to progress)``."""
    if config.tries <= 1:
        bar = _Relay(progress)  # a fallback or a volume refit reports more than --iterations
        frames, fit, stretch = fitted_frames(sv, faces, tv, target_faces, config, bar.fn)
        fit.seed = config.fit.seed
        return _far_refit(sv, faces, tv, target_faces, config, frames, fit, stretch, progress, bar.end,
                          report_reference=report_reference)
    reference = _quick_reference(tv, target_faces, config.fit.seed)
    best, tries, seconds = None, [], 0.0
    done = 0  # iterations the tries before this one reported
    for k in range(config.tries):
        cfg = replace(config, fit=replace(config.fit, seed=config.fit.seed + k), tries=1)
        # one bar over every try; a try's own total grows if it goes back or fits again
        each = _Relay(progress, done, more=(config.tries - k - 1) * config.fit.iterations)
        frames, fit, stretch = fitted_frames(sv, faces, tv, target_faces, cfg, each.fn)
        done = each.end
        chamfer = _quick_chamfer(frames[-1], faces, tv, target_faces, reference, config.fit.seed)
        tries.append({"seed": cfg.fit.seed, "chamfer": round(float(chamfer), 6), "iterations": fit.iterations})
        seconds += fit.seconds
        if best is None or chamfer < best[0]:
            best = (chamfer, frames, fit, stretch)
            fit.seed = cfg.fit.seed
    chamfer, frames, fit, stretch = best
    fit.tries, fit.seconds = tries, seconds
    return _far_refit(sv, faces, tv, target_faces, config, frames, fit, stretch, progress, done,
                      reference=reference, chamfer=chamfer, report_reference=report_reference)


def _far_refit(sv, faces, tv, target_faces, config: BlendConfig, frames, fit: FitResult, stretch, progress,
               done: int, reference=None, chamfer: float | None = None, report_reference=None):
    """Where the chosen fit's last frame ends over :data:`CLOSE_ENOUGH` from the target, fit
    once more from scratch with the same seed and terms for ``config.far_refit`` times the
    iterations, and keep whichever ends closer (a refit that would newly cover the target
    inside out is not kept). How far a fit ended is measured as ``blend.json``'s
    ``final_chamfer`` is (:func:`_report_chamfer`), where the quick estimate of ``--tries``
    (``chamfer``, on a sparser reference, reading 0.0005-0.001 higher) puts it over the bound:
    a fit the report would show within it is not fitted again. ``done``: iterations the
    progress bar has shown; the refit's run on from there. ``fit.far_refit`` records both
    distances (the report's measure; the quick one of the first as ``chamfer_quick``);
    ``fit.seconds`` both fits; ``report_reference``: as for :func:`learned_frames`. Returns
    ``(frames, fit, stretch, iterations reported to progress in all)``."""
    if config.far_refit < 2 or config.model:
        return frames, fit, stretch, done
    if reference is None:
        reference = _quick_reference(tv, target_faces, config.fit.seed)
    if chamfer is None:
        chamfer = _quick_chamfer(frames[-1], faces, tv, target_faces, reference, config.fit.seed)
    if chamfer <= CLOSE_ENOUGH:
        return frames, fit, stretch, done
    target = report_reference() if report_reference is not None else \
        SurfaceReference(tv, target_faces, seed=config.fit.seed + 1)  # the report's
    measured = _report_chamfer(frames[-1], faces, tv, target_faces, config.fit.seed, target)
    if measured <= CLOSE_ENOUGH:
        return frames, fit, stretch, done
    volume = config.refit_volume_weight if fit.refit.get("kept") else config.fit.volume_weight
    cfg = replace(config.fit, seed=fit.seed, volume_weight=volume,
                  iterations=config.far_refit * config.fit.iterations)
    bar = _Relay(progress, done)
    again = fit_flow(sv * stretch, faces, tv, target_faces, cfg, progress=bar.fn, source_stretch=stretch)
    refitted = _written_frames(again, sv, stretch)
    chamfer_again = _report_chamfer(refitted[-1], faces, tv, target_faces, config.fit.seed, target)
    kept = chamfer_again < measured
    if kept:  # not where the first fit enclosed the target and the longer one wraps it in layers
        share_again = enclosed_share(refitted[-1], faces, tv, target_faces)
        if share_again is not None and share_again < INSIDE_OUT_VOLUME:
            kept = share_again >= enclosed_share(frames[-1], faces, tv, target_faces)
    record = {"kept": bool(kept), "chamfer": round(float(measured), 6), "chamfer_refit": round(float(chamfer_again), 6),
              "chamfer_quick": round(float(chamfer), 6), "iterations": cfg.iterations,
              "iterations_run": again.iterations, "factor": config.far_refit, "iterations_first": fit.iterations}
    if kept:
        again.tries, again.seed, again.refit = fit.tries, fit.seed, fit.refit
        chosen, frames = again, refitted
    else:
        chosen = fit
    chosen.far_refit = record
    chosen.seconds, chosen.apply_seconds = fit.seconds + again.seconds, fit.apply_seconds + again.apply_seconds
    return frames, chosen, stretch, bar.end


def _report_chamfer(frame: np.ndarray, faces: np.ndarray, target: np.ndarray, target_faces: np.ndarray, seed: int,
                    reference: SurfaceReference) -> float:
    """The Chamfer distance of a last frame ``(V, 3)`` to the target as ``blend.json``'s
    ``metrics.learned.final_chamfer`` gives it (the same samples: ``reference`` is
    ``SurfaceReference(target, target_faces, seed=seed + 1)``)."""
    return float(surface_chamfer(frame, faces, target, target_faces, seed=seed, target=reference)["chamfer"])


def _quick_reference(target: np.ndarray, target_faces: np.ndarray, seed: int):
    """The target's samples for :func:`_quick_chamfer` (built once for several fits)."""
    return SurfaceReference(target, target_faces, samples=TRY_SAMPLES, reference_samples=TRY_REFERENCE_SAMPLES,
                            seed=seed + 4)  # surface_chamfer(seed=s) pairs with seed s + 1


def _quick_chamfer(frame: np.ndarray, faces: np.ndarray, target: np.ndarray, target_faces: np.ndarray,
                   reference, seed: int) -> float:
    """The Chamfer distance of a last frame ``(V, 3)`` to the target on :data:`TRY_SAMPLES`,
    enough to rank fits."""
    return float(surface_chamfer(frame, faces, target, target_faces, samples=TRY_SAMPLES,
                                 reference_samples=TRY_REFERENCE_SAMPLES, seed=seed + 3, target=reference)["chamfer"])


def fitted_frames(sv: np.ndarray, faces: np.ndarray, tv: np.ndarray, target_faces: np.ndarray,
                  config: BlendConfig, progress=None):
    """Fit the flow on normalised meshes (or use a trained model) and return every frame.

    Args:
        sv: ``(V, 3)`` source vertices in the common frame; ``faces (F, 3)``.
        tv: ``(V', 3)`` target vertices in the common frame; ``target_faces (F', 3)``.
        config: with ``config.model`` set, the checkpoint's network is used zero-shot, or
            fine-tuned for ``config.refine`` iterations.

    A per-pair fit whose last frame encloses under :data:`INSIDE_OUT_VOLUME` of the target's
    volume (both surfaces closed) is fitted once more with the volume term at
    ``config.refit_volume_weight``, and that fit kept if its last frame encloses over twice
    as much and its Chamfer distance is at most :data:`REFIT_CHAMFER_RISE` times the first's
    (or within :data:`CLOSE_ENOUGH`);
    ``fit.refit`` then records both shares and distances and which was kept, ``fit.seconds``
    both fits.

    Returns:
        ``(frames (T, V, 3) float64, fit, stretch (3,))``; ``fit.apply_seconds`` is the time
        spent applying the flow to all vertices.
    """
    stretch = box_stretch(sv, tv) if config.align_boxes else np.ones(3)
    steps = config.fit.steps
    bar = _Relay(progress)  # the first fit's reports: more than its history if it fell back

    if config.model:
        flow, fit_cfg = load_model(config.model, steps)
        if config.refine > 0:
            cfg = replace(fit_cfg, iterations=config.refine, seed=config.fit.seed, device=config.fit.device,
                          threads=config.fit.threads, lr=min(config.fit.lr, fit_cfg.lr), patience=10**9)
            fit = fit_flow(sv * stretch, faces, tv, target_faces, cfg, progress=progress, init=flow,
                           source_stretch=stretch)
        else:
            t = time.perf_counter()
            frames = learned_frames_from_model(flow, sv, faces, tv, target_faces, fit_cfg,
                                               align_boxes=config.align_boxes, device=config.fit.device,
                                               seed=config.fit.seed)
            fit = FitResult(flow, torch.zeros(0), resolve_device(config.fit.device), 0, 0.0,
                            empty_history())
            fit.apply_seconds = time.perf_counter() - t
            return frames, fit, stretch
    else:
        fit = fit_flow(sv * stretch, faces, tv, target_faces, config.fit, progress=bar.fn,
                       source_stretch=stretch)
    frames = _written_frames(fit, sv, stretch)
    share = enclosed_share(frames[-1], faces, tv, target_faces) \
        if config.refit_volume_weight > 0 and not config.model and config.fit.volume_weight == 0 else None
    if share is None or share >= INSIDE_OUT_VOLUME:
        return frames, fit, stretch
    # the last frame covers the target in layers, part of it inside out: fit again with the
    # volume term, and keep that fit if its last frame encloses over twice as much and is
    # about as close
    relay = _Relay(progress, bar.end).fn
    cfg = replace(config.fit, volume_weight=config.refit_volume_weight)
    again = fit_flow(sv * stretch, faces, tv, target_faces, cfg, progress=relay, source_stretch=stretch)
    refitted = _written_frames(again, sv, stretch)
    share_again = enclosed_share(refitted[-1], faces, tv, target_faces)
    reference = _quick_reference(tv, target_faces, config.fit.seed)
    chamfer, chamfer_again = (_quick_chamfer(f[-1], faces, tv, target_faces, reference, config.fit.seed)
                              for f in (frames, refitted))
    # a mend (not the noise between two fits both wrapped) that keeps the target's shape
    kept = share_again > 2 * max(share, 0.01) and (chamfer_again <= REFIT_CHAMFER_RISE * chamfer
                                                   or chamfer_again <= CLOSE_ENOUGH)
    chosen, frames = (again, refitted) if kept else (fit, frames)
    chosen.refit = {"kept": bool(kept), "volume_share": round(share, 4), "volume_share_refit": round(share_again, 4),
                    "chamfer": round(chamfer, 6), "chamfer_refit": round(chamfer_again, 6),
                    "volume_weight": config.refit_volume_weight}
    chosen.seconds, chosen.apply_seconds = fit.seconds + again.seconds, fit.apply_seconds + again.apply_seconds
    return frames, chosen, stretch


def _written_frames(fit: FitResult, sv: np.ndarray, stretch: np.ndarray) -> np.ndarray:
    """``(T, V, 3)`` the frames of ``fit`` for the source ``sv (V, 3)``, fitted stretched by
    ``stretch (3,)``, as written (frame t undoing ``1 - t/T`` of the stretch); sets
    ``fit.apply_seconds``."""
    t = time.perf_counter()
    raw = fit.frames(sv * stretch)  # (T, V, 3) in the fit frame
    fit.apply_seconds = time.perf_counter() - t
    return raw * _undo(stretch, len(raw))[:, None, :]


def _undo(stretch: np.ndarray, steps: int) -> np.ndarray:
    """``(T, 3)`` per-frame factors undoing the fraction ``1 - t/T`` of the box stretch."""
    return unstretch_factors(stretch, steps)[1:]


def load_model(path, steps: int):
    """``(flow, fit_config)`` from a checkpoint; ``steps`` must equal its T."""
    from ..model.checkpoint import load_checkpoint
    from .fit import build_model
    from .train import TrainConfig

    ckpt = load_checkpoint(path)
    cfg = TrainConfig.from_dict(ckpt["config"]).fit
    if steps != cfg.steps:
        raise UsageError(f"--steps {steps} does not match the model's T = {cfg.steps} ({path}); "
                         f"use --steps {cfg.steps} or train a model with --steps {steps}")
    flow = build_model(cfg)
    try:
        flow.load_state_dict(ckpt["model"])
    except RuntimeError as exc:
        raise InputError(f"{path}: weights do not fit the architecture in its config ({str(exc)[:80]})") from exc
    return flow.eval(), cfg


@torch.no_grad()
def learned_frames_from_model(flow, sv, faces, tv, target_faces, fit_cfg, *, align_boxes: bool = True,
                              device: str = "cpu", seed: int = 0) -> np.ndarray:
    """Zero-shot frames ``(T, V, 3)``: encode the target, apply the trained steps."""
    from ..geometry.sampling import SurfaceSampler

    dev = resolve_device(device) if isinstance(device, str) else device
    flow = flow.to(dev).eval()
    stretch = box_stretch(sv, tv) if align_boxes else np.ones(3)
    rng = np.random.default_rng(seed)
    n = fit_cfg.encoder_point_count
    target = SurfaceSampler(tv, target_faces).sample(n, rng)
    source = None
    if flow.encode_source:  # the box-aligned source, as in training
        source = torch.as_tensor(SurfaceSampler(sv, faces).sample(n, rng) * stretch,
                                 dtype=torch.float32, device=dev)
    code = flow.encode(torch.as_tensor(target, dtype=torch.float32, device=dev), source)
    pts = torch.as_tensor(sv * stretch, dtype=torch.float32, device=dev)
    raw = flow.apply_chunked(pts, code).cpu().double().numpy()
    return raw * _undo(stretch, fit_cfg.steps)[:, None, :]


def blend(
    source: str | os.PathLike,
    target: str | os.PathLike,
    out_dir: str | os.PathLike,
    config: BlendConfig | None = None,
    *,
    progress: ProgressFn | None = None,
) -> BlendResult:
    """Fit the learned interpolation from ``source`` to ``target`` and write every frame.

    Args:
        source: mesh whose vertices flow and whose faces every frame reuses.
        target: mesh the last frame should match.
        out_dir: folder for ``frame_01.stl`` .. ``frame_TT.stl`` and ``blend.json``;
            created if needed.
        config: hyperparameters (defaults if omitted); validated here.
        progress: optional callback, see :data:`ProgressFn`.

    Returns:
        The files written and the report.

    Raises:
        SculptError: unusable inputs, options or output folder; nothing is written then.
    """
    config = (config or BlendConfig()).validate()
    out_dir = Path(out_dir)
    created = not out_dir.exists()
    try:
        with StagedFiles() as staging:  # the frames and blend.json appear together, or none
            return _blend(source, target, out_dir, config, progress, staging)
    except BaseException:
        # a failed run leaves no empty folder behind (files are only ever renamed into place)
        if created and out_dir.is_dir() and not any(out_dir.iterdir()):
            out_dir.rmdir()
        raise


def _target_jobs(pool: ThreadPoolExecutor, sv, faces, tv, target_faces, config: BlendConfig) -> tuple:
    """Submit the target's side of the report: its Chamfer reference (which the baseline's
    job waits for), its check and the naive baseline's metrics (``None`` without
    ``config.baseline``); their futures."""
    target = pool.submit(SurfaceReference, tv, target_faces, seed=config.fit.seed + 1)
    check = pool.submit(check_solid, tv, target_faces, intersections=False)
    baseline = pool.submit(_timed, _naive_metrics, sv, faces, tv, target_faces, config, target) \
        if config.baseline else None
    return target, check, baseline


def _fit_leaves_a_core(config: BlendConfig) -> bool:
    """Whether the fit leaves a CPU core to other work: a CUDA fit, or a CPU fit on fewer
    torch threads than there are usable cores."""
    if config.fit.device != "cpu" and resolve_device(config.fit.device).type != "cpu":
        return True
    return fit_threads(config.fit.threads) < usable_cores()


def export_workers(requested: int = 0) -> int:
    """Threads for writing frames: ``requested``, or one per usable CPU core (at most 8)."""
    return requested or max(1, min(8, usable_cores()))


def _timed(fn, *args):
    t = time.perf_counter()
    out = fn(*args)
    return out, time.perf_counter() - t


def _learned_metrics(sv, frames, faces, tv, target_faces, config: BlendConfig, target_job) -> dict:
    learned = frame_metrics(sv, frames, faces)
    learned["final_chamfer"] = surface_chamfer(frames[-1], faces, tv, target_faces, seed=config.fit.seed,
                                               target=target_job.result())
    return learned


def _naive_metrics(sv, faces, tv, target_faces, config: BlendConfig, target_job) -> dict:
    partners = naive_pairing(sv, tv, target_faces, seed=config.fit.seed)
    nf = naive_frames(sv, partners, config.fit.steps)
    baseline = frame_metrics(sv, nf, faces)
    baseline["final_chamfer"] = surface_chamfer(nf[-1], faces, tv, target_faces, seed=config.fit.seed,
                                                target=target_job.result())
    baseline["pairing"] = "nearest"
    return baseline


def topology_notes(source, target) -> list[str]:
    """What the source's surface cannot become, from the :class:`~sculpt_cli.printable.SolidCheck`
    of the source as fitted and of the target: every frame is the source's own surface
    moved, so holes through the target that the source lacks are spanned by sheets in the
    last frame, and a source's holes the target lacks stay, squeezed. Empty when either is
    not a closed solid (its genus says nothing then) or both agree."""
    if not (source.watertight and target.watertight):
        return []
    notes = []
    if target.genus > source.genus:
        notes.append(f"the target has {target.genus} hole(s) through it and the source {source.genus}: every "
                     "frame is the source's surface moved, so the last one spans the target's extra hole(s) with "
                     "a sheet (a source with as many holes fits closer)")
    elif target.genus < source.genus:
        notes.append(f"the source has {source.genus} hole(s) through it and the target {target.genus}: every "
                     "frame keeps them, so the last one squeezes them shut rather than closing them")
    if target.bodies > source.bodies:
        notes.append(f"the target is {target.bodies} separate parts and the source {source.bodies}: every frame "
                     f"stays {source.bodies}, joined where the target's parts are apart")
    return notes


def sheet_notes(share: float | None) -> list[str]:
    """What a fit that found ``share`` of the target to be an open sheet
    (:attr:`FitResult.target_sheets`) makes of it; empty when none was."""
    if not share:
        return []
    return [f"{100 * share:.0f} % of the target is an open sheet (a surface with nothing behind it: a relief, a "
            "scan of one side, a bowl with no thickness): every frame is a closed solid, so the last one covers it "
            "from both sides as a thin double layer"]


def fold_notes(fits: list, seed: int | None) -> list[str]:
    """What fits with further seeds (``fit.fold_retry``), made because the first seed's middle
    frames folded, did, in words; ``seed`` is the written fit's."""
    if not fits:
        return []
    first, written = fits[0], next((f for f in fits if f["seed"] == seed), fits[0])
    tried = ", ".join(f"seed {f['seed']} {100 * f['folded']:.1f} %" for f in fits[1:])
    said = (f"a middle frame of the fit at seed {first['seed']} folded ({100 * first['folded']:.1f} % of its faces "
            f"turned over or changed tenfold in area); fitted again at {tried}: ")
    said += (f"seed {seed}'s is the one written" if written is not first else "the first is written")
    if written["folded"] >= FOLDED_BOUND:
        said += " and still folds (--fold-weight 0.3 folds less, at some cost in closeness)"
    return [said + " (--fold-retries 0 skips the further fits)"]


def far_refit_notes(record: dict) -> list[str]:
    """What a longer second fit of a far one (``fit.far_refit``) did, in words."""
    if not record:
        return []
    said = (f"the first fit's last frame ended {record['chamfer']:.4f} from the target (over the "
            f"{CLOSE_ENOUGH} bound); a second fit with {record['factor']}x the iterations "
            f"({record['iterations']}) reached {record['chamfer_refit']:.4f}")
    return [said + (", and is the one written" if record["kept"] else "; the first is written")
            + " (--far-refit 0 skips the second fit)"]


def refit_notes(refit: dict) -> list[str]:
    """What a second fit with the volume term (``fit.refit``) did, in words."""
    if not refit:
        return []
    first, again = 100 * refit["volume_share"], 100 * refit["volume_share_refit"]
    said = (f"the first fit's last frame enclosed {first:.0f} % of the target's volume, covering it in layers "
            f"partly inside out; a second fit made to keep each frame's volume enclosed {again:.0f} %")
    return [said + (", and is the one written" if refit["kept"] else "; the first is written")
            + " (--refit-volume-weight 0 skips the second fit)"]


#: :func:`closeness_notes`: a last frame under this Chamfer (over the target's diagonal, the
#: blend issue's bound) is close to the target whatever the baseline reads.
CLOSE_ENOUGH = 0.01


def closeness_notes(learned: dict | None, naive: dict | None, tries: int) -> list[str]:
    """A note where the learned blend's last frame is no closer to the target than the naive
    baseline's and not within :data:`CLOSE_ENOUGH` of it (``metrics`` ``final_chamfer`` dicts;
    empty otherwise or without a baseline): a fit that settled badly, which another seed may
    not repeat (Sponza's 154 crossing pieces -> Suzanne read 0.0137 against the baseline's
    0.0127 at seed 0, and 0.0090 at seed 1)."""
    if not learned or not naive:
        return []
    ours, theirs = learned["chamfer"], naive["chamfer"]
    if ours < theirs or ours <= CLOSE_ENOUGH:
        return []
    more = f"--tries {max(4, 2 * tries)}" if tries > 1 else "--tries 4"
    return [f"the last frame is no closer to the target than straight-line interpolation's (Chamfer {ours:.4f} "
            f"against {theirs:.4f}): this fit settled badly; {more} fits that many seeds and keeps the closest, "
            f"or try another --seed"]


def _frame_sizes(frames: np.ndarray, size_mm: float, same_scale: bool) -> list[float]:
    """Each frame's longest extent in mm, frames ``(T, V, 3)``: ``size_mm`` for every one, or
    with ``same_scale`` the sizes one common factor gives (the largest frame ``size_mm``)."""
    if not same_scale:
        return [float(size_mm)] * len(frames)
    longest = np.array([float(np.ptp(f, axis=0).max()) for f in frames])
    return [float(size_mm * x / longest.max()) for x in longest]


def _export_frame(frame: np.ndarray, faces: np.ndarray, path: Path, step: int, config: BlendConfig,
                  size_mm: float, staging: StagedFiles, keep_up_to: int = 0):
    """Repair, simplify and stage one frame ``(V, 3)`` with its longest extent ``size_mm`` as
    ``path``; ``(path, report record)``. ``keep_up_to``: see :func:`make_printable`."""
    t = time.perf_counter()
    v_mm = place_on_bed(frame, size_mm)
    budget = min(config.export.faces, max(2 * len(faces), 10_000))
    v_out, f_out, rec = make_printable(v_mm, faces, budget, thicken=config.export.min_wall_mm / 2,
                                       thicken_cells=0.5, keep_up_to=keep_up_to, settle=True)
    v_out = place_repaired(v_out, rec, size_mm, f_out)  # a thickened rebuild grew by its wall
    path = staging.write_bytes(path, mesh_bytes(v_out, f_out, config.export.format))
    return path, {
        "file": path.name,
        "step": step,
        "size_mm": round(size_mm, 3),
        "faces": int(len(f_out)),
        "volume_mm3": round(rec.after.volume, 3),
        "source_faces_kept": not any(a.startswith("remeshed") for a in rec.actions),
        "repair": rec.actions,
        "check_before_repair": rec.before.as_dict(),
        "check": rec.after.as_dict(),
        "seconds": round(time.perf_counter() - t, 3),
    }


#: A source is split (:func:`refined_source`) only where at least this share of its area lies
#: in triangles with an edge over ``long_edges`` times the even mesh's. Measured at 1.5 times,
#: all 12 benchmark pairs and 27 downloaded blends split against none: the sources with most of
#: their area in such triangles (CAD exports, decimated print files: mini_body 0.73, the frog
#: 0.82, Sponza 0.52, the cow 0.54, the duck 0.66) came out closer or in one fit instead of two
#: (mini_body -> spot 0.0095 in 51 s -> 0.0081 in 19 s, Sponza -> Suzanne 0.0087 -> 0.0072 with 6
#: frames of 8 keeping their triangles instead of 2); the examples' fairly even meshes (the
#: airplane 0.27, the chair 0.39) only changed seed to seed, their frames crossing themselves
#: more (21 of 96 before repair against 15; the README pair's last frame rebuilt). The share
#: sits between the two groups.
LONG_EDGE_SHARE = 0.45


def long_edge_share(vertices: np.ndarray, faces: np.ndarray, min_faces: int, long_edges: float) -> float:
    """The share of the surface ``vertices (V, 3)``, ``faces (F, 3)`` in triangles with an edge
    longer than ``long_edges`` times that of an even ``min_faces``-triangle mesh of its area."""
    from ..geometry._arrays import norm3
    from ..geometry.sampling import face_areas

    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    areas = face_areas(v, f)
    total = float(areas.sum())
    if not total > 0:
        return 0.0
    even = np.sqrt(total / (min_faces * np.sqrt(3) / 4))
    longest = norm3((v[f] - v[f[:, [1, 2, 0]]]).reshape(-1, 3)).reshape(-1, 3).max(axis=1)
    return float(areas[longest > long_edges * even].sum() / total)


def refined_source(vertices: np.ndarray, faces: np.ndarray, min_faces: int, long_edges: float
                   ) -> tuple[np.ndarray, np.ndarray, dict | None]:
    """The source ``vertices (V, 3)``, ``faces (F, 3)`` as blend fits it: with fewer than
    ``min_faces`` triangles, refined to about that many; else, where at least
    :data:`LONG_EDGE_SHARE` of its area lies in triangles with edges over ``long_edges`` times
    the edge of an even ``min_faces``-triangle mesh of its area, those edges split (see
    :attr:`BlendConfig.long_edges`); new vertices lie on its own surface either way.

    Returns:
        ``(vertices (V', 3), faces (F', 3), record)``, ``record`` ``None`` where nothing was
        split, else ``from_faces``, ``to_faces``, ``edge_length`` (and ``long_edges``).
    """
    from ..printable import refine_to_faces

    n0 = len(faces)
    if 0 < n0 < min_faces:
        vertices, faces, edge = refine_to_faces(vertices, faces, min_faces)
        return vertices, faces, {"from_faces": int(n0), "to_faces": int(len(faces)), "edge_length": round(edge, 6)}
    if n0 and min_faces > 0 and long_edges > 0 and long_edge_share(vertices, faces, min_faces, long_edges) \
            >= LONG_EDGE_SHARE:
        v, f, edge = refine_to_faces(vertices, faces, min_faces, longer_than=long_edges)
        if edge > 0:
            return v, f, {"from_faces": int(n0), "to_faces": int(len(f)), "edge_length": round(edge, 6),
                          "long_edges": float(long_edges)}
    return vertices, faces, None


def _blend(source, target, out_dir: Path, config: BlendConfig, progress, staging: StagedFiles) -> BlendResult:
    notify = progress or (lambda *a: None)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    check_input_path(source)
    check_input_path(target)
    if str(source) == str(target) == STDIN:
        raise UsageError("standard input (-) can feed only one of the two meshes")
    out_dir = check_writable_dir(out_dir)
    steps = config.fit.steps
    ext = config.export.format
    names = [f"frame_{t:0{max(2, len(str(steps)))}d}.{ext}" for t in range(1, steps + 1)]
    if not config.export.force:
        existing = [n for n in names + ["blend.json"] if (out_dir / n).exists()]
        if existing:
            from ..errors import OutputError

            raise OutputError(f"{out_dir / existing[0]}: already exists; pass --force to overwrite")

    notify("load", 0, 2, {})
    src = load_mesh(source, max_faces=config.max_faces)
    tgt = load_mesh(target, max_faces=config.max_faces)
    src_vertices, src_faces = np.asarray(src.mesh.vertices), np.asarray(src.mesh.faces, dtype=np.int64)
    src_check = check_solid(src_vertices, src_faces, intersections="if_closed")
    source_rebuilt = None
    fitted_check = src_check  # of the source as fitted: the frames' topology
    unsimplified = 0  # frames keeping the source's triangles are not simplified up to this many
    if not src_check.printable:
        # rebuilt once, before fitting, so every frame inherits clean connectivity
        budget = min(config.export.faces, max(len(src_faces), 20_000))
        v_in, f_in = src_vertices, src_faces
        src_vertices, src_faces, rec = make_printable(v_in, f_in, budget, before=src_check)
        if rec.after.status == "NoVolume" and config.export.min_wall_mm > 0:
            # a sheet with nothing inside (a flat panel, a relief's single surface): a wall of
            # --min-wall at the frames' size, in the source's own units
            mm = config.export.size_mm / float(np.ptp(v_in, axis=0).max())
            src_vertices, src_faces, rec = make_printable(v_in, f_in, budget, before=src_check,
                                                          thicken=config.export.min_wall_mm / 2 / mm)
        source_rebuilt = rec.as_dict()
        fitted_check = rec.after
        if len(src_faces) > budget:  # no simplification of it kept a solid under the budget
            unsimplified = len(src_faces)
        if not rec.after.printable:
            raise InputError(f"{src.label}: not a closed solid and could not be rebuilt as one "
                             f"({rec.after.status}); a flat sheet or open surface encloses no volume"
                             + ("" if config.export.min_wall_mm > 0 else " (a --min-wall above 0 gives it one)"))
    src_vertices, src_faces, source_refined = refined_source(src_vertices, src_faces, config.min_source_faces,
                                                             config.long_edges)
    notify("load", 2, 2, {})
    timings["load"] = time.perf_counter() - t0

    faces = src_faces
    sv = normalize_frame(src_vertices).to_normalized(src_vertices)
    tv = normalize_frame(tgt.mesh.vertices).to_normalized(tgt.mesh.vertices)

    pool = ThreadPoolExecutor(max_workers=export_workers(config.export.workers))
    early = _fit_leaves_a_core(config)
    try:
        if early:
            target_job, target_check_job, baseline_job = _target_jobs(pool, sv, faces, tv, tgt.mesh.faces, config)
        t1 = time.perf_counter()
        frames, fit, stretch = learned_frames(
            sv, faces, tv, tgt.mesh.faces, config,
            progress=lambda i, n, loss: notify("fit", i, n, {"loss": loss}),
            report_reference=target_job.result if early else None)
        timings["fit"] = time.perf_counter() - t1 - fit.apply_seconds
    except BaseException:
        pool.shutdown(wait=True, cancel_futures=True)
        raise

    # Frames are repaired and written on a thread pool alongside the report's metrics, the
    # longest jobs first so that no long one is left running alone at the end: the last
    # frame (the most deformed, most often rebuilt), the target's Chamfer reference (shared
    # by both metrics jobs; submitted before them, so a worker is already building it when
    # they wait for it), the baseline, the learned metrics, then frames T-1 .. 1. On the
    # README's pair this took the export from 1.6 s to 0.8-1.1 s. Where the fit leaves a core
    # free (one torch thread, the default), the target's jobs (reference, check, baseline:
    # 0.31 s on the README pair) run during the fit instead: they slow a one-thread fit by
    # 12-17 % while they run (the GIL), and took the export's median from 0.90 to 0.73 s
    # over six runs; beside a two-thread fit on two cores they slowed it by more than they take.
    t4 = time.perf_counter()
    try:
        last = steps - 1
        sizes = _frame_sizes(frames, config.export.size_mm, config.export.same_scale)
        jobs = {last: pool.submit(_export_frame, frames[last], faces, out_dir / names[last], steps, config,
                                  sizes[last], staging, unsimplified)}
        if not early:
            target_job, target_check_job, baseline_job = _target_jobs(pool, sv, faces, tv, tgt.mesh.faces, config)
        learned_job = pool.submit(_timed, _learned_metrics, sv, frames, faces, tv, tgt.mesh.faces, config,
                                  target_job)
        for t in reversed(range(last)):
            jobs[t] = pool.submit(_export_frame, frames[t], faces, out_dir / names[t], t + 1, config, sizes[t],
                                  staging, unsimplified)
        files, frame_records = [], []
        notify("export", 0, steps, {})
        for t in range(steps):
            path, record = jobs[t].result()
            files.append(path)
            frame_records.append(record)
            notify("export", t + 1, steps, {})
        learned, timings["frames"] = learned_job.result()
        timings["frames"] += fit.apply_seconds
        baseline = None
        if baseline_job is not None:
            baseline, timings["baseline"] = baseline_job.result()
        notes = topology_notes(fitted_check, target_check_job.result()) + sheet_notes(fit.target_sheets)
        notes += closeness_notes(learned.get("final_chamfer"), (baseline or {}).get("final_chamfer"), config.tries)
        if fit.facing_fallback:
            notes.append(f"facing-aware coverage (--coverage-facing) pulled this fit apart, as it can where a "
                         f"target's inside is reached only through a narrow opening, so the fit went back to "
                         f"iteration {config.fit.coverage_facing_start} and on without it (--coverage-facing 0 "
                         f"saves the first attempt's time)")
        notes += refit_notes(fit.refit) + far_refit_notes(fit.far_refit) + fold_notes(fit.fold_retry, fit.seed)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)  # on an error or Ctrl-C: no new frames
    timings["export"] = time.perf_counter() - t4
    timings["total"] = time.perf_counter() - t0

    report = {
        "sculpt": "blend",
        "inputs": {"source": src.summary(), "target": tgt.summary(),
                   "source_check": src_check.as_dict(), "source_rebuilt": source_rebuilt,
                   "source_refined": source_refined},
        "config": config.as_dict(),
        "seed": config.fit.seed,
        "device": str(fit.device),
        "versions": _versions(),
        "fit": {"iterations": fit.iterations, "seconds": round(fit.seconds, 3),
                "seed": fit.seed,
                "tries": fit.tries,
                "stopped_early": fit.stopped_early, "threads": fit.threads,
                "facing_fallback": fit.facing_fallback,
                "clipped_iterations": fit.clipped,
                "final_loss": fit.history["loss"][-1] if fit.history["loss"] else None,
                "box_stretch": [round(float(s), 6) for s in stretch],
                "inside_out_refit": fit.refit or None,
                "far_refit": fit.far_refit or None,
                "fold_retry": fit.fold_retry or None},
        "frames": frame_records,
        "metrics": {"learned": learned, "naive": baseline},
        "notes": notes,
        "timings_s": {k: round(v, 3) for k, v in timings.items()},
    }
    report_path = staging.write_bytes(out_dir / "blend.json", (json.dumps(report, indent=2) + "\n").encode())
    staging.commit()
    return BlendResult(out_dir, files, report_path, report)
