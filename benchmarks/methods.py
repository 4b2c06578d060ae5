"""The methods the benchmark runs side by side. Each returns frames ``(T, V, 3)`` in the
common normalised frame (source vertices moving onto the target)."""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial import cKDTree

from sculpt_cli.config import BlendConfig, FitConfig
from sculpt_cli.geometry.metrics import unique_edges
from sculpt_cli.geometry.sampling import SurfaceSampler, sample_surface
from sculpt_cli.losses import chamfer_distance
from sculpt_cli.model.optim import Adam
from sculpt_cli.pipeline.blend import learned_frames
from sculpt_cli.pipeline.naive import ASSIGNMENT_LIMIT, naive_frames, naive_pairing


def sculpt(sv, sf, tv, tf, steps, seed=0, model=None, refine=0, far_refit=BlendConfig.far_refit, **overrides):
    """The per-pair fit (FitConfig ``overrides``), or with ``model`` a checkpoint zero-shot
    (``refine`` 0) or fine-tuned ``refine`` iterations; ``far_refit`` as ``blend``'s (0: one
    fit, whatever its distance)."""
    cfg = BlendConfig(fit=FitConfig(steps=steps, seed=seed, **overrides), model=model, refine=refine,
                      far_refit=far_refit)
    frames, fit, _ = learned_frames(sv, sf, tv, tf, cfg)
    return frames, {"iterations": fit.iterations, "facing_fallback": fit.facing_fallback}


def naive_nearest(sv, sf, tv, tf, steps, seed=0):
    return naive_frames(sv, naive_pairing(sv, tv, tf, method="nearest", seed=seed), steps), {}


def naive_assignment(sv, sf, tv, tf, steps, seed=0):
    """Optimal one-to-one pairing; above the limit, on a vertex subsample whose offsets the
    other vertices copy from their nearest subsampled vertex."""
    n = len(sv)
    if n <= ASSIGNMENT_LIMIT:
        return naive_frames(sv, naive_pairing(sv, tv, tf, method="assignment", seed=seed), steps), {}
    rng = np.random.default_rng(seed)
    sub = rng.choice(n, ASSIGNMENT_LIMIT, replace=False)
    partners_sub = naive_pairing(sv[sub], tv, tf, method="assignment", seed=seed)
    nearest = cKDTree(sv[sub]).query(sv)[1]
    partners = sv + (partners_sub - sv[sub])[nearest]
    return naive_frames(sv, partners, steps), {"subsample": ASSIGNMENT_LIMIT}


def nricp(sv, sf, tv, tf, steps, seed=0):
    """trimesh's non-rigid ICP (Amberg et al. 2007), then straight lines to its result."""
    import trimesh

    src = trimesh.Trimesh(sv, sf, process=False)
    target_points = sample_surface(tv, tf, 20_000, seed)
    final = trimesh.registration.nricp_amberg(src, target_points, use_faces=False)
    return naive_frames(sv, np.asarray(final), steps), {}


def _uniform_laplacian(edges: np.ndarray, n: int) -> torch.Tensor:
    i = torch.as_tensor(np.concatenate([edges[:, 0], edges[:, 1]]))
    j = torch.as_tensor(np.concatenate([edges[:, 1], edges[:, 0]]))
    deg = torch.bincount(i, minlength=n).double().clamp_min(1)
    w = 1.0 / deg[i]
    return torch.sparse_coo_tensor(torch.stack([i, j]), w, (n, n)).coalesce()


def offsets(sv, sf, tv, tf, steps, seed=0, iterations=500):
    """Per-vertex offsets optimised on Chamfer + edge length + uniform Laplacian: the
    well-known mesh-deformation tutorial recipe (weights 1, 1, 0.1; 5000 samples per
    iteration), then straight lines from the source to the result."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    edges = unique_edges(sf)
    v0 = torch.as_tensor(sv, dtype=torch.float32)
    faces_t = torch.as_tensor(sf)
    edges_t = torch.as_tensor(edges)
    lap = _uniform_laplacian(edges, len(sv)).float()
    target = sample_surface(tv, tf, 20_000, seed)
    target_t = torch.as_tensor(target, dtype=torch.float32)
    tree = cKDTree(target)
    delta = torch.zeros_like(v0, requires_grad=True)
    opt = Adam([delta], lr=1e-2)
    sampler = SurfaceSampler(sv, sf)
    for _ in range(iterations):
        v = v0 + delta
        face, w = sampler.barycentric(5000, rng)
        tri = v[faces_t[torch.as_tensor(face)]]
        pts = (torch.as_tensor(w, dtype=torch.float32)[:, :, None] * tri).sum(1)
        sel = rng.choice(len(target), 5000, replace=False)
        cd = chamfer_distance(pts, target_t[torch.as_tensor(sel)], target_tree=cKDTree(target[sel]), form="squared")
        e = (v[edges_t[:, 0]] - v[edges_t[:, 1]]).pow(2).sum(-1).mean()
        lp = (torch.sparse.mm(lap, v) - v).norm(dim=1).mean()
        loss = cd + 1.0 * e + 0.1 * lp
        opt.zero_grad()
        loss.backward()
        opt.step()
    del tree
    final = (v0 + delta).detach().double().numpy()
    return naive_frames(sv, final, steps), {"iterations": iterations}


METHODS = {
    "sculpt": sculpt,
    "naive-nearest": naive_nearest,
    "naive-assignment": naive_assignment,
    "nricp-amberg": nricp,
    "offsets-500": offsets,
}
