"""Deep Sets encoder E(X): one code vector for an unordered point set (Zaheer et al. 2017)."""

from __future__ import annotations

import torch
from torch import nn


#: Activation functions by name (``FitConfig.activation`` says which is used and why).
ACTIVATIONS = {"tanh": nn.Tanh, "silu": nn.SiLU}


def activation(name: str) -> nn.Module:
    """An activation module by name (see :data:`ACTIVATIONS`)."""
    try:
        return ACTIVATIONS[name]()
    except KeyError:
        raise ValueError(f"unknown activation {name!r}; expected one of {sorted(ACTIVATIONS)}") from None


def mlp(sizes: list[int], *, final_activation: bool = False, act: str = "silu") -> nn.Sequential:
    """A plain MLP with ``act`` activations between the ``Linear`` layers of ``sizes``."""
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2 or final_activation:
            layers.append(activation(act))
    return nn.Sequential(*layers)


class DeepSetsEncoder(nn.Module):
    """``E(X) = rho(pool_i phi(x_i))`` with ``pool`` = concatenated mean and max.

    Both pools are symmetric, so the code does not depend on the order of the points.

    Args:
        hidden: width of ``phi`` and ``rho``.
        code_dim: size of the code ``z``.
        act: activation name (see :data:`ACTIVATIONS`).
        layers: ``Linear`` layers of the per-point ``phi``.
        input_scale: factor on the coordinates entering ``phi`` (as ``StepMLP``'s).
    """

    def __init__(self, hidden: int = 64, code_dim: int = 64, act: str = "silu", layers: int = 2,
                 input_scale: float = 1.0):
        super().__init__()
        self.input_scale = input_scale
        self.phi = mlp([3] + [hidden] * layers, final_activation=True, act=act)
        self.rho = mlp([2 * hidden, hidden, code_dim], act=act)
        self.code_dim = code_dim

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        """``points (M, 3)`` or ``(B, M, 3)`` to a code ``(code_dim,)`` or ``(B, code_dim)``."""
        h = self.phi(points * self.input_scale)
        pooled = torch.cat([h.mean(dim=-2), h.amax(dim=-2)], dim=-1)
        return self.rho(pooled)
