"""A minimal Adam, numerically the same as ``torch.optim.Adam`` with default options.

Why not ``torch.optim.Adam``: constructing any ``torch.optim`` optimizer imports
``torch._dynamo``, which costs about 1.6 s on the 2-core machines sculpt targets, a third
of the whole time budget of a small blend. This class does the same update with
``torch._foreach`` kernels and imports nothing (see ``tests/test_model.py`` for the
equality check against ``torch.optim.Adam``).
"""

from __future__ import annotations

import math
from typing import Iterable

import torch


class Adam:
    """Adam (Kingma & Ba 2015) without weight decay or amsgrad.

    Args:
        params: tensors with ``requires_grad``.
        lr: step size; may be changed between steps through :attr:`lr`.
        betas: decay rates of the first and second moment estimates.
        eps: added to the denominator for stability.
        flat: move every parameter (and its gradient) into one contiguous buffer, so that a
            step is 7 kernel launches instead of 7 per parameter tensor: about 0.1 ms instead
            of 1 ms for the 64 tensors of the default flow on 2 CPU cores. The parameters
            become views of that buffer, and every parameter is updated every step (a
            parameter that got no gradient is updated with a zero gradient, as
            ``torch.optim.Adam`` does with ``zero_grad(set_to_none=False)``). Leave it off
            where something else manages the gradients (``DistributedDataParallel``).
    """

    def __init__(self, params: Iterable[torch.Tensor], lr: float = 1e-3,
                 betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8, flat: bool = False):
        self.params = [p for p in params if p.requires_grad]
        self.lr = lr
        self.beta1, self.beta2 = betas
        self.eps = eps
        self.step_count = 0
        self._flat = _flatten(self.params) if flat and self.params else None
        if self._flat is not None:
            values = self._flat[0]
            self.exp_avg, self.exp_avg_sq = [torch.zeros_like(values)], [torch.zeros_like(values)]
        else:
            self.exp_avg = [torch.zeros_like(p) for p in self.params]
            self.exp_avg_sq = [torch.zeros_like(p) for p in self.params]

    def grads(self) -> list[torch.Tensor]:
        """The gradients :meth:`step` will apply (with ``flat``, the one flat buffer)."""
        if self._flat is not None:
            return [self._flat[1]]
        return [p.grad for p in self.params if p.grad is not None]

    def zero_grad(self) -> None:
        """Drop (or, with ``flat``, zero) the gradients of every parameter."""
        if self._flat is not None:
            self._flat[1].zero_()
            return
        for p in self.params:
            p.grad = None

    @torch.no_grad()
    def step(self) -> None:
        """Apply one update from the current ``.grad`` of each parameter."""
        if self._flat is not None:
            self.step_count += 1
            self._update([self._flat[0]], [self._flat[1]], self.exp_avg, self.exp_avg_sq)
            return
        pairs = [(i, p) for i, p in enumerate(self.params) if p.grad is not None]
        if not pairs:
            return
        self.step_count += 1
        idx = [i for i, _ in pairs]
        params = [p for _, p in pairs]
        grads = [p.grad for p in params]
        self._update(params, grads, [self.exp_avg[i] for i in idx], [self.exp_avg_sq[i] for i in idx])

    def _update(self, params, grads, m, v) -> None:
        torch._foreach_lerp_(m, grads, 1.0 - self.beta1)
        torch._foreach_mul_(v, self.beta2)
        torch._foreach_addcmul_(v, grads, grads, value=1.0 - self.beta2)
        bias1 = 1.0 - self.beta1 ** self.step_count
        bias2 = 1.0 - self.beta2 ** self.step_count
        denom = torch._foreach_sqrt(v)
        torch._foreach_div_(denom, math.sqrt(bias2))
        torch._foreach_add_(denom, self.eps)
        torch._foreach_addcdiv_(params, m, denom, value=-self.lr / bias1)


class RelativeGradClip:
    """Scale each update's gradient down to at most ``ratio`` times the running average of
    its norm (one norm over every parameter).

    The first call only starts the average; from the second on, a gradient whose norm is
    over ``ratio`` times the average is scaled to exactly that, and the average then takes
    the norm as clipped (``average <- decay * average + (1 - decay) * norm``). A gradient
    under the bound is left bit for bit as it was. Why: a stochastic batch now and then
    gives a gradient tens of times the usual one (one that follows a face stretched across
    a thin part's axis), and Adam, whose second moment has not seen it, moves every weight
    several learning rates at once; see ``FitConfig.grad_clip`` for what that did.

    The average stays a tensor on the gradients' device; :attr:`clipped` counts the updates
    scaled down (reading one flag back to the host, as the fit's loss record already does
    every iteration). 77 us a call for the default flow's 86k weights on one CPU thread, 31 ms
    of a 400-iteration fit; the same rule in Python floats, touching the gradients only when it
    clips, took 39 us, but its average (float64, not float32) moves the clipped fits' draws
    (needle -> ball 0.0018 -> 0.0017), and every measured figure is of this one.
    """

    def __init__(self, ratio: float, decay: float = 0.9):
        self.ratio, self.decay = float(ratio), float(decay)
        self.average: torch.Tensor | None = None
        self.clipped = 0

    @torch.no_grad()
    def __call__(self, grads: list[torch.Tensor]) -> None:
        """Clip ``grads`` (the tensors an optimizer is about to apply) in place."""
        if self.ratio <= 0 or not grads:
            return
        norm = torch.linalg.vector_norm(torch.stack(torch._foreach_norm(grads))) if len(grads) > 1 \
            else torch.linalg.vector_norm(grads[0])
        if self.average is None:
            self.average = norm
            return
        bound = self.ratio * self.average
        started = bound > 0  # an average of 0 (gradients that were all zero) starts afresh
        over = (norm > bound) & started  # False for a NaN norm: such a gradient shows itself
        torch._foreach_mul_(grads, torch.where(over, bound / norm, torch.ones_like(norm)))
        self.clipped += int(over)
        self.average = torch.where(started, self.decay * self.average + (1.0 - self.decay) * torch.minimum(norm, bound),
                                   norm)

    def state(self) -> tuple:
        """What a restore needs (see :meth:`set_state`)."""
        return (None if self.average is None else self.average.clone()), self.clipped

    def set_state(self, state: tuple) -> None:
        self.average, self.clipped = state


def _flatten(params: list[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor] | None:
    """Re-seat ``params`` and their gradients as views of two flat buffers; ``None`` (and
    nothing changed) when they do not share one dtype and device."""
    if len({(p.dtype, p.device) for p in params}) != 1:
        return None
    n = sum(p.numel() for p in params)
    values = torch.empty(n, dtype=params[0].dtype, device=params[0].device)
    grads = torch.zeros_like(values)
    offset = 0
    with torch.no_grad():
        for p in params:
            k = p.numel()
            values[offset:offset + k].copy_(p.reshape(-1))
            if p.grad is not None:
                grads[offset:offset + k].copy_(p.grad.reshape(-1))
            p.data = values[offset:offset + k].view_as(p)
            p.grad = grads[offset:offset + k].view_as(p)
            offset += k
    return values, grads
