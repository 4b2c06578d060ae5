"""``train``: learn the interpolation across a collection, so new pairs need no fitting.

Each iteration draws random (source, target) pairs from the training shapes and takes one
Adam step on the mean of their per-pair losses (the same loss as the per-pair fit). Shapes
are split once into training and held-out validation shapes; validation pairs are
blended zero-shot and scored by surface Chamfer.

Launched with ``torchrun --nproc_per_node N``, every rank draws different pairs and
gradients are averaged by ``DistributedDataParallel``; only rank 0 logs and writes files.
"""

from __future__ import annotations

import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from torch import nn

from ..config import FitConfig, train_fit_defaults
from ..errors import InputError, SculptError, UsageError
from ..geometry import load_mesh, normalize_frame, surface_chamfer
from ..geometry.io import folder_meshes
from ..model.checkpoint import load_checkpoint, save_checkpoint
from ..model.optim import Adam, RelativeGradClip
from .device import default_threads, reproducible_on, resolve_device, seed_everything
from .fit import PairData, ShapeData, build_model, cosine_lr, pair_loss


@dataclass
class TrainConfig:
    """How ``sculpt train`` learns across a collection."""

    fit: FitConfig = field(default_factory=train_fit_defaults)
    """Architecture, losses and batch sizes (as in a per-pair fit); ``fit.iterations`` is
    the number of training iterations and ``fit.lr`` the peak learning rate (cosine). The
    encoder sees coordinates x20 and the steps see the source's code too: on 600 shapes,
    2,000 iterations, held-out zero-shot Chamfer 0.0264 against 0.0383 for the first
    models' encoder (x1, target code only); see models/README.md."""

    pairs_per_iteration: int = 4
    """(source, target) pairs averaged in each step."""

    val_fraction: float = 0.1
    """Fraction of the shapes held out for validation (never trained on)."""

    val_pairs: int = 12
    """Held-out pairs blended zero-shot at each validation."""

    val_every: int = 250
    """Validate every this many iterations (and at the end)."""

    checkpoint_every: int = 500
    """Write the checkpoint every this many iterations (and at the end)."""

    align_boxes: bool = True
    """Stretch each source onto its target's box, as ``blend`` does (must match it)."""

    max_shapes: int = 100_000
    """Use at most this many shapes from the folder (sorted by name)."""

    def validate(self) -> "TrainConfig":
        self.fit.validate()
        if self.pairs_per_iteration < 1 or self.val_pairs < 0 or self.val_every < 1 or self.checkpoint_every < 1:
            raise UsageError("pairs, validation and checkpoint intervals must be positive")
        if not 0.0 <= self.val_fraction < 1.0:
            raise UsageError(f"val_fraction must be in [0, 1), got {self.val_fraction}")
        if self.fit.coverage_facing > 0:
            # the normals it reads are refreshed by a per-pair fit only; here they would stay the source's
            raise UsageError(f"coverage_facing {self.fit.coverage_facing}: facing-aware coverage is for per-pair "
                             "fits; training needs 0 (as train_fit_defaults() sets)")
        return self

    @staticmethod
    def from_dict(d: dict) -> "TrainConfig":
        d = dict(d)
        fit_d = dict(d.pop("fit"))
        fit_d.setdefault("activation", "silu")  # configs written before the fields existed
        fit_d.setdefault("encoder_points", 0)
        fit_d.setdefault("input_scale_last", 0.0)  # one factor for every step before the tenth session
        fit_d.setdefault("frame_area_share", 0.0)  # source-area draws only before the eleventh
        fit_d.setdefault("pace_weight", 0.0)  # no pacing term before the thirteenth
        fit_d.setdefault("coverage_from_all", False)  # coverage from the samples before the fourteenth
        fit_d.setdefault("coverage_facing", 0.0)  # plain nearest coverage before the fifteenth
        fit = FitConfig(**fit_d)
        return TrainConfig(fit=fit, **d)


@dataclass
class _Shape:
    path: str
    sha256: str
    vertices: np.ndarray  # (V, 3) normalised
    faces: np.ndarray


def _load_shapes(folder: Path, limit: int) -> tuple[list[_Shape], list[dict]]:
    """The first ``limit`` meshes of ``folder`` that load (in name order), and the files
    passed over, ``{"file", "error"}`` each: one unreadable download in a collection of
    hundreds no longer stops the training."""
    if not folder.is_dir():
        raise InputError(f"{folder}: not a folder of meshes")
    files = folder_meshes(folder)
    shapes, skipped = [], []
    for p in files:
        if len(shapes) == limit:
            break
        try:
            m = load_mesh(p)
        except SculptError as exc:
            skipped.append({"file": p.name, "error": str(exc)})
            continue
        v = normalize_frame(m.mesh.vertices).to_normalized(m.mesh.vertices)
        shapes.append(_Shape(p.name, m.sha256, v, np.asarray(m.mesh.faces, dtype=np.int64)))
    if len(shapes) < 3:
        unread = f" ({len(skipped)} more could not be read: {skipped[0]['error']})" if skipped else ""
        raise InputError(f"{folder}: training needs at least 3 meshes, found {len(shapes)}{unread}")
    return shapes, skipped


class _Batch(nn.Module):
    """Mean loss over a list of pairs: the module DDP wraps (its forward is the step)."""

    def __init__(self, flow: nn.Module):
        super().__init__()
        self.flow = flow

    def forward(self, pairs: list[PairData], config: FitConfig, rng: np.random.Generator):
        losses = [pair_loss(self.flow, p, config, rng) for p in pairs]
        return torch.stack([l[0] for l in losses]).mean(), torch.stack([l[1] for l in losses]).mean()


def _pair(shapes, data, i, j, config: TrainConfig) -> PairData:
    from .blend import box_stretch

    s, t = shapes[i], shapes[j]
    stretch = box_stretch(s.vertices, t.vertices) if config.align_boxes else np.ones(3)
    return PairData(data[i], data[j], stretch)


def validate_zero_shot(flow, shapes, pairs, config: TrainConfig, device, seed: int = 0) -> float | None:
    """Mean surface Chamfer of the final frame over ``pairs`` blended zero-shot."""
    from .blend import learned_frames_from_model

    if not pairs:
        return None
    scores = []
    for i, j in pairs:
        s, t = shapes[i], shapes[j]
        frames = learned_frames_from_model(flow, s.vertices, s.faces, t.vertices, t.faces, config.fit,
                                           align_boxes=config.align_boxes, device=device, seed=seed)
        scores.append(surface_chamfer(frames[-1], s.faces, t.vertices, t.faces, samples=3000,
                                      reference_samples=30_000, seed=seed)["chamfer"])
    return float(np.mean(scores))


def _dist():
    """``(rank, world_size)``; initialises torch.distributed under torchrun."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return 0, 1
    import torch.distributed as dist

    if not dist.is_initialized():
        dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
    return dist.get_rank(), world


def train(
    data_dir: str | os.PathLike,
    out: str | os.PathLike,
    config: TrainConfig | None = None,
    *,
    resume: bool = False,
    extend_to: int | None = None,
    progress: Callable[[int, int, dict], None] | None = None,
) -> dict:
    """Train on the meshes in ``data_dir``; write the checkpoint ``out`` and a loss curve.

    With ``resume`` the run continues from ``out`` with the checkpoint's own settings
    (``config`` is not used); ``extend_to`` raises its total iterations to that many (the
    cosine schedule is then recomputed for the new total, a warm restart).

    Returns a summary (iterations, seconds, final validation Chamfer, paths).
    """
    config = (config or TrainConfig()).validate()
    device = resolve_device(config.fit.device)
    with reproducible_on(device):
        return _train(data_dir, Path(out), config, device, resume, extend_to, progress)


def _train(data_dir, out: Path, config: TrainConfig, device, resume: bool, extend_to: int | None, progress) -> dict:
    """:func:`train` with its configuration validated, on ``device`` (its kernels made reproducible)."""
    rank, world = _dist()
    if device.type == "cuda" and world > 1:
        device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))
    torch.set_num_threads(config.fit.threads or default_threads(unset=4))
    shapes, skipped = _load_shapes(Path(data_dir), config.max_shapes)

    start_it, history, state = 0, {"iteration": [], "loss": [], "chamfer": [], "val": []}, None
    if resume and out.exists():
        state = load_checkpoint(out, map_location=device)
        config = TrainConfig.from_dict(state["config"]).validate()
        if extend_to is not None and extend_to > config.fit.iterations:
            config.fit.iterations = int(extend_to)
        start_it = int(state["iteration"])
        history = state["history"]

    rng_split = np.random.default_rng(config.fit.seed)
    order = rng_split.permutation(len(shapes))
    n_val = int(round(config.val_fraction * len(shapes))) if len(shapes) >= 6 else 0
    val_idx, train_idx = sorted(order[:n_val].tolist()), sorted(order[n_val:].tolist())
    val_pairs = []
    if len(val_idx) >= 2:
        for _ in range(config.val_pairs):
            i, j = rng_split.choice(val_idx, 2, replace=False)
            val_pairs.append((int(i), int(j)))

    seed_everything(config.fit.seed + 1000 * rank + start_it)
    rng = np.random.default_rng([config.fit.seed, rank, start_it])
    data_rng = np.random.default_rng(config.fit.seed + 7)
    data = {i: ShapeData(shapes[i].vertices, shapes[i].faces, config.fit, data_rng, device) for i in train_idx}
    flow = build_model(config.fit).to(device)
    if state is not None:
        flow.load_state_dict(state["model"])
    module: nn.Module = _Batch(flow)
    if world > 1:
        from torch.nn.parallel import DistributedDataParallel

        module = DistributedDataParallel(module, device_ids=[device.index] if device.type == "cuda" else None)
    opt = Adam(flow.parameters(), lr=config.fit.lr)
    clip = RelativeGradClip(config.fit.grad_clip)  # every rank sees the same averaged gradient
    if state is not None and "optimizer" in state:
        o = state["optimizer"]
        opt.step_count = int(o["step"])
        opt.exp_avg = [t.to(device) for t in o["exp_avg"]]
        opt.exp_avg_sq = [t.to(device) for t in o["exp_avg_sq"]]
        if o.get("clip_average") is not None:  # checkpoints from before the clip start it afresh
            clip.average = torch.tensor(float(o["clip_average"]), device=device)
            clip.clipped = int(o.get("clipped", 0))

    def payload(it: int, val: float | None) -> dict:
        return {
            "config": asdict(config),
            "model": {k: v.detach().cpu() for k, v in flow.state_dict().items()},
            "optimizer": {"step": opt.step_count, "exp_avg": [t.cpu() for t in opt.exp_avg],
                          "exp_avg_sq": [t.cpu() for t in opt.exp_avg_sq],
                          "clip_average": None if clip.average is None else float(clip.average),
                          "clipped": clip.clipped},
            "iteration": it,
            "history": history,
            "data": {"folder": str(data_dir), "files": [s.path for s in shapes],
                     "sha256": [s.sha256 for s in shapes], "train": train_idx, "val": val_idx,
                     "val_pairs": [list(p) for p in val_pairs], "skipped": skipped},
            "validation": {"zero_shot_chamfer": val, "pairs": len(val_pairs)},
            "world_size": world,
        }

    total = config.fit.iterations
    t0 = time.perf_counter()
    last_val = history["val"][-1][1] if history["val"] else None
    it = start_it
    for it in range(start_it + 1, total + 1):
        opt.lr = cosine_lr(config.fit, it, total)
        pairs = []
        for _ in range(config.pairs_per_iteration):
            i, j = rng.choice(train_idx, 2, replace=False)
            pairs.append(_pair(shapes, data, int(i), int(j), config))
        flow.train()
        loss, cd = module(pairs, config.fit, rng)
        opt.zero_grad()
        loss.backward()
        clip(opt.grads())
        opt.step()
        if rank == 0:
            history["iteration"].append(it)
            history["loss"].append(float(loss.detach()))
            history["chamfer"].append(float(cd.detach()))
        if rank == 0 and (it % config.val_every == 0 or it == total):
            flow.eval()
            last_val = validate_zero_shot(flow, shapes, val_pairs, config, device)
            if last_val is not None:
                history["val"].append([it, last_val])
        if rank == 0 and progress:
            progress(it, total, {"loss": float(loss.detach()), "val": last_val})
        if rank == 0 and (it % config.checkpoint_every == 0 or it == total):
            save_checkpoint(out, payload(it, last_val))
    seconds = time.perf_counter() - t0
    curve = None
    if rank == 0:
        if it == start_it:  # nothing to do (already trained that far)
            save_checkpoint(out, payload(it, last_val))
        curve = _plot_curve(history, out.with_suffix(".png"))
    return {"rank": rank, "checkpoint": str(out), "curve": str(curve) if curve else None, "iterations": it,
            "seconds": round(seconds, 2), "zero_shot_chamfer": last_val,
            "shapes": len(shapes), "train_shapes": len(train_idx), "val_shapes": len(val_idx),
            "skipped": skipped}


def _plot_curve(history: dict, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..geometry.io import write_atomic

    fig, ax = plt.subplots(figsize=(6, 3.6), dpi=100)
    its = history["iteration"]
    if its:
        loss = np.asarray(history["loss"])
        k = max(1, len(loss) // 50)
        smooth = np.convolve(loss, np.ones(k) / k, mode="valid")
        ax.plot(its[: len(smooth)], smooth, label="training loss (smoothed)")
    if history["val"]:
        v = np.asarray(history["val"], dtype=float)
        ax.plot(v[:, 0], v[:, 1], "o-", label="zero-shot Chamfer (held out)")
    ax.set_xlabel("iteration")
    ax.set_yscale("log")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    with write_atomic(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return path
