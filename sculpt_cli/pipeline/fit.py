"""Per-pair fitting of the interpolation flow (the paper's method, for one pair).

The flow is a pointwise map of R^3, so it is trained on a fresh batch of area-uniform
source surface points each iteration and applied to every vertex only at the end: one
iteration costs the same for a 500-vertex and a 500,000-vertex source.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import torch
from scipy.spatial import cKDTree

from ..config import FitConfig
from ..geometry.metrics import unique_edges
from ..geometry.sampling import SurfaceSampler
from ..losses import chamfer_distance, neighbourhood_loss
from ..model import InterpolationFlow
from ..model.optim import Adam
from .device import resolve_device, seed_everything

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
    """

    model: InterpolationFlow
    code: torch.Tensor
    device: torch.device
    iterations: int
    seconds: float
    history: dict = field(default_factory=dict)
    stopped_early: bool = False
    apply_seconds: float = 0.0

    @torch.no_grad()
    def frames(self, vertices: np.ndarray) -> np.ndarray:
        """Every step's positions for ``vertices (V, 3)``: ``(T, V, 3) float64``."""
        pts = torch.as_tensor(np.asarray(vertices), dtype=torch.float32, device=self.device)
        return self.model.apply_chunked(pts, self.code).double().cpu().numpy()


def fit_flow(
    source_vertices: np.ndarray,
    source_faces: np.ndarray,
    target_vertices: np.ndarray,
    target_faces: np.ndarray,
    config: FitConfig,
    progress: ProgressFn | None = None,
) -> FitResult:
    """Fit E and h_1..h_T so the source surface flows onto the target surface.

    Both meshes must already be in the common normalised frame.

    Args:
        source_vertices: ``(V, 3)`` source positions; ``source_faces`` ``(F, 3)``.
        target_vertices: ``(V', 3)`` target positions; ``target_faces`` ``(F', 3)``.
        config: hyperparameters; see :class:`~sculpt_cli.config.FitConfig`.
        progress: called after every iteration.

    Returns:
        The fitted model and its training record.
    """
    config.validate()
    device = resolve_device(config.device)
    previous_threads = torch.get_num_threads()
    import os

    torch.set_num_threads(config.threads or min(4, os.cpu_count() or 1))
    try:
        return _fit(source_vertices, source_faces, target_vertices, target_faces, config, device, progress)
    finally:
        torch.set_num_threads(previous_threads)


def _fit(sv, sf, tv, tf, config: FitConfig, device, progress) -> FitResult:
    rng = seed_everything(config.seed)
    src_sampler = SurfaceSampler(sv, sf)
    target_pool = SurfaceSampler(tv, tf).sample(config.target_pool, rng)
    edges = unique_edges(sf)
    sv_t = torch.as_tensor(sv, dtype=torch.float32, device=device)
    pool_t = torch.as_tensor(target_pool, dtype=torch.float32, device=device)
    pool_tree = cKDTree(target_pool)

    model = InterpolationFlow(config.steps, config.code_dim, config.hidden, config.layers,
                              config.input_scale).to(device)
    opt = Adam(model.parameters(), lr=config.lr)
    k, ne = config.batch_points, min(config.batch_edges, len(edges))
    history: dict[str, list[float]] = {"loss": [], "chamfer": [], "neighbourhood": []}
    smoothed, best, since_best, plateaus = None, float("inf"), 0, 0
    encode_idx = torch.as_tensor(rng.choice(config.target_pool, config.target_points, replace=False), device=device)

    start = time.perf_counter()
    it = 0
    stopped_early = False
    model.train()
    import math

    for it in range(1, config.iterations + 1):
        if config.lr_schedule == "cosine":
            frac = (it - 1) / max(config.iterations - 1, 1)
            opt.lr = config.lr * (config.lr_floor + (1 - config.lr_floor) * 0.5 * (1 + math.cos(math.pi * frac)))
        pts = torch.as_tensor(src_sampler.sample(k, rng), dtype=torch.float32, device=device)
        sel = torch.as_tensor(rng.choice(config.target_pool, config.target_points, replace=False), device=device)
        code = model.encode(pool_t[encode_idx])
        if ne:
            e = torch.as_tensor(edges[rng.integers(0, len(edges), ne)], device=device)
            batch = torch.cat([pts, sv_t[e[:, 0]], sv_t[e[:, 1]]])
        else:
            batch = pts
        traj = model.trajectory(batch, code)
        out = traj[-1]
        cd = chamfer_distance(out[:k], pool_t, target_tree=pool_tree, form=config.chamfer_form,
                              coverage_weight=config.coverage_weight, coverage_subset=sel)
        if ne and config.neighbourhood_on == "every_step":
            ends = torch.stack([batch[k:]] + [p[k:] for p in traj])  # (T + 1, 2 ne, 3)
            a, b = ends[:-1], ends[1:]
            nb = neighbourhood_loss(a[:, :ne], a[:, ne:], b[:, :ne], b[:, ne:])
        elif ne:
            nb = neighbourhood_loss(batch[k:k + ne], batch[k + ne:], out[k:k + ne], out[k + ne:])
        else:
            nb = torch.zeros((), device=device)
        loss = config.chamfer_weight * cd + config.neighbourhood_weight * nb
        opt.zero_grad()
        loss.backward()
        opt.step()

        value = float(loss.detach())
        history["loss"].append(value)
        history["chamfer"].append(float(cd.detach()))
        history["neighbourhood"].append(float(nb.detach()))
        if progress is not None:
            progress(it, config.iterations, value)
        smoothed = value if smoothed is None else 0.9 * smoothed + 0.1 * value
        if smoothed < 0.99 * best:
            best, since_best = smoothed, 0
        else:
            since_best += 1
        if since_best >= config.patience:
            plateaus += 1
            since_best = 0
            if config.lr_schedule == "cosine" or plateaus >= config.max_plateaus:
                stopped_early = it < config.iterations
                break
            opt.lr *= 0.5
    seconds = time.perf_counter() - start
    model.eval()
    with torch.no_grad():
        code = model.encode(pool_t[encode_idx])
    return FitResult(model, code, device, it if config.iterations else 0, seconds, history, stopped_early)
