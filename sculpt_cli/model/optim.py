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
    """

    def __init__(self, params: Iterable[torch.Tensor], lr: float = 1e-3,
                 betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8):
        self.params = [p for p in params if p.requires_grad]
        self.lr = lr
        self.beta1, self.beta2 = betas
        self.eps = eps
        self.step_count = 0
        self.exp_avg = [torch.zeros_like(p) for p in self.params]
        self.exp_avg_sq = [torch.zeros_like(p) for p in self.params]

    def zero_grad(self) -> None:
        """Drop the gradients of every parameter."""
        for p in self.params:
            p.grad = None

    @torch.no_grad()
    def step(self) -> None:
        """Apply one update from the current ``.grad`` of each parameter."""
        pairs = [(i, p) for i, p in enumerate(self.params) if p.grad is not None]
        if not pairs:
            return
        self.step_count += 1
        idx = [i for i, _ in pairs]
        params = [p for _, p in pairs]
        grads = [p.grad for p in params]
        m = [self.exp_avg[i] for i in idx]
        v = [self.exp_avg_sq[i] for i in idx]
        torch._foreach_lerp_(m, grads, 1.0 - self.beta1)
        torch._foreach_mul_(v, self.beta2)
        torch._foreach_addcmul_(v, grads, grads, value=1.0 - self.beta2)
        bias1 = 1.0 - self.beta1 ** self.step_count
        bias2 = 1.0 - self.beta2 ** self.step_count
        denom = torch._foreach_sqrt(v)
        torch._foreach_div_(denom, math.sqrt(bias2))
        torch._foreach_add_(denom, self.eps)
        torch._foreach_addcdiv_(params, m, denom, value=-self.lr / bias1)
