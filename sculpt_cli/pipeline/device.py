"""Choosing the torch device and threads, and seeding every random source.

torch is imported inside the functions that need it, so that :func:`usable_cores` costs
nothing in processes that never fit (``sculpt batch``'s parent, ``sculpt check``).
"""

from __future__ import annotations

import os
import random
from contextlib import contextmanager
from typing import TYPE_CHECKING

import numpy as np

from ..errors import UsageError

if TYPE_CHECKING:
    import torch


def usable_cores() -> int:
    """CPU cores this process may run on (its affinity mask where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def default_threads(unset: int = 1) -> int:
    """torch threads for a fit when none are asked for: ``OMP_NUM_THREADS`` where it is set
    to a positive number, otherwise ``unset`` (``sculpt train``'s long runs pass 4, as
    before), never more than the usable cores.

    A fit is a chain of small matrix products: on the project's 2-core machines, alone, the
    benchmark's 12 fits took 3-4 % longer on one thread than on two (two interleaved runs),
    but while other work kept the cores busy two threads spun waiting for each other
    (libgomp's default wait policy): 138-218 ms an iteration against 22-33 ms on one thread
    (12 ms on an idle machine). One thread also gives the same files on machines with
    different core counts.
    """
    try:
        asked = int(os.environ.get("OMP_NUM_THREADS", "").split(",")[0])
    except ValueError:
        asked = 0
    return max(1, min(asked if asked > 0 else unset, usable_cores()))


def fit_threads(requested: int) -> int:
    """The torch threads a fit runs on: ``requested`` (``FitConfig.threads``), or for 0
    :func:`default_threads`."""
    return requested or default_threads()


def resolve_device(name: str) -> "torch.device":
    """``cpu``, ``cuda``, ``cuda:N``, ``mps`` or ``auto`` to a usable :class:`torch.device`."""
    import torch

    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        dev = torch.device(name)
    except (RuntimeError, ValueError) as exc:
        raise UsageError(f"--device {name!r}: not a torch device name") from exc
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise UsageError(f"--device {name}: CUDA is not available on this machine; use --device cpu")
    if dev.type == "cuda" and dev.index is not None and dev.index >= torch.cuda.device_count():
        raise UsageError(f"--device {name}: only {torch.cuda.device_count()} CUDA device(s) present")
    if dev.type == "mps" and not torch.backends.mps.is_available():
        raise UsageError(f"--device {name}: MPS is not available on this machine")
    return dev


@contextmanager
def reproducible_on(device: "torch.device"):
    """Within the block, a fit on ``device`` gives the same numbers at every run: on CUDA,
    torch's deterministic algorithms (the gathers' backward adds its duplicates in a fixed
    order instead of by atomics) and cuBLAS's fixed workspace (``CUBLAS_WORKSPACE_CONFIG``,
    set where unset, as torch's reproducibility notes ask); an operation without a
    deterministic kernel warns instead of failing. Nothing changes on the CPU, whose kernels
    are deterministic for a given thread count already (and whose files must stay the same
    bits)."""
    import torch

    if device.type != "cuda":
        yield
        return
    os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
    before = torch.are_deterministic_algorithms_enabled(), torch.is_deterministic_algorithms_warn_only_enabled()
    torch.use_deterministic_algorithms(True, warn_only=True)
    try:
        yield
    finally:
        torch.use_deterministic_algorithms(before[0], warn_only=before[1])


def seed_everything(seed: int) -> np.random.Generator:
    """Seed Python, numpy and torch (all devices); return a numpy generator for sampling."""
    import torch

    random.seed(seed)
    np.random.seed(seed % (2**32))
    torch.manual_seed(seed)
    return np.random.default_rng(seed)
