"""T learned steps ``p_{t+1} = p_t + h_t(p_t, z)`` applied to every point independently."""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from .deepsets import DeepSetsEncoder, activation, mlp

#: The function each activation module applies.
_FUNCTIONS = {nn.SiLU: F.silu, nn.Tanh: torch.tanh}


class StepMLP(nn.Module):
    """One step network ``h_t(p, z) -> (N, 3)`` displacement: an MLP on ``[p, z]``.

    The first layer is split into a point part and a code part (``W [p; z] + b = W_p p +
    (W_z z + b)``), and ``W_z z + b`` is one bias vector computed once per call instead of a
    term added at every point: the same function as an MLP on the concatenation, at a
    fraction of the cost. The coordinate factor ``input_scale`` multiplies ``W_p`` (a
    ``(hidden, 3)`` product) rather than every point. The last layer starts at zero, so an
    untrained flow is the identity map and fitting starts from the source. ``forward``
    calls the layers' functions directly instead of each submodule (the same operations,
    without module-call overhead). Measured on the README pair's fit (2 threads, medians of
    six 120-iteration fits): 11.3 ms an iteration with the code added per point and the
    points scaled, 10.4 ms like this.
    """

    def __init__(self, code_dim: int, hidden: int, layers: int = 2, input_scale: float = 1.0,
                 act: str = "silu"):
        super().__init__()
        self.input_scale = input_scale
        self.point_in = nn.Linear(3, hidden)
        self.code_in = nn.Linear(code_dim, hidden, bias=False)
        self.act = activation(act)
        self.body = mlp([hidden] * layers + [3], act=act)
        last = self.body[-1]
        nn.init.zeros_(last.weight)
        nn.init.zeros_(last.bias)
        # the body's linear layers, once: slicing an nn.Sequential builds a new module on every
        # call (0.17 s of a 400-iteration fit's 4 s under cProfile; the same frames bit for bit)
        self._linears = tuple(m for m in self.body if isinstance(m, nn.Linear))

    def forward(self, points: torch.Tensor, code: torch.Tensor) -> torch.Tensor:
        """``points (N, 3)``, ``code (code_dim,)`` to a displacement ``(N, 3)``."""
        act = _FUNCTIONS.get(type(self.act), self.act)
        bias = torch.addmv(self.point_in.bias, self.code_in.weight, code)
        h = act(F.linear(points, self.point_in.weight * self.input_scale, bias))
        *hidden, out = self._linears  # Linear, act, Linear, act, ..., Linear
        for layer in hidden:
            h = act(F.linear(h, layer.weight, layer.bias))
        return F.linear(h, out.weight, out.bias)


def step_scales(first: float, last: float, steps: int) -> list[float]:
    """Each step network's coordinate factor: ``first`` for all when ``last`` is 0, otherwise
    a geometric run from ``first`` (step 1) to ``last`` (step T)."""
    if last <= 0 or steps == 1:
        return [float(first)] * steps
    return [float(first * (last / first) ** (t / (steps - 1))) for t in range(steps)]


class InterpolationFlow(nn.Module):
    """The whole model: encoder ``E`` and ``T`` step networks ``h_1 .. h_T``.

    Args:
        steps: T, the number of learned steps (= frames written).
        code_dim: size of ``E``'s code.
        hidden: width of every MLP.
        layers: hidden layers of each step MLP.
        input_scale: factor on point coordinates before each step MLP's first layer.
        input_scale_last: if > 0, the last step's factor; the steps' factors then run
            geometrically from ``input_scale`` (first step) to it.
        act: activation of every MLP (``silu`` or ``tanh``).
        encode_source: also condition every step on ``E(X_a)``, the source's code (the
            same encoder), so the steps are ``h_t(p, [E(X_b), E(X_a)])``. Not in the paper,
            whose steps see only the target's code; see ``FitConfig.encode_source``.
        encoder_width, encoder_layers, encoder_input_scale: the encoder's width (0: ``hidden``),
            per-point layers and coordinate factor (see :class:`DeepSetsEncoder`).
    """

    def __init__(self, steps: int = 8, code_dim: int = 64, hidden: int = 64, layers: int = 2,
                 input_scale: float = 1.0, act: str = "silu", encode_source: bool = False,
                 encoder_width: int = 0, encoder_layers: int = 2, encoder_input_scale: float = 1.0,
                 input_scale_last: float = 0.0):
        super().__init__()
        self.steps = steps
        self.encode_source = encode_source
        self.encoder = DeepSetsEncoder(hidden=encoder_width or hidden, code_dim=code_dim, act=act,
                                       layers=encoder_layers, input_scale=encoder_input_scale)
        step_code = 2 * code_dim if encode_source else code_dim
        self.step_nets = nn.ModuleList(
            StepMLP(step_code, hidden, layers, scale, act)
            for scale in step_scales(input_scale, input_scale_last, steps)
        )

    def encode(self, target: torch.Tensor, source: torch.Tensor | None = None) -> torch.Tensor:
        """``target (M, 3)`` to the steps' code: ``(code_dim,)``, or ``(2 code_dim,)`` with
        ``encode_source``, which then needs the (box-aligned) ``source (M', 3)`` samples."""
        z = self.encoder(target)
        if not self.encode_source:
            return z
        if source is None:
            raise ValueError("this flow encodes the source too: pass source points to encode()")
        return torch.cat([z, self.encoder(source)], dim=-1)

    def trajectory(self, points: torch.Tensor, code: torch.Tensor) -> list[torch.Tensor]:
        """Positions after each step: a list of ``T`` tensors ``(N, 3)``."""
        out = []
        p = points
        for h in self.step_nets:
            p = p + h(p, code)
            out.append(p)
        return out

    def forward(self, points: torch.Tensor, code: torch.Tensor) -> torch.Tensor:
        """Positions after the last step, ``(N, 3)``."""
        return self.trajectory(points, code)[-1]

    @torch.no_grad()
    def apply_chunked(
        self, points: torch.Tensor, code: torch.Tensor, chunk: int = 65_536
    ) -> torch.Tensor:
        """All frames for many points at once, without autograd: ``(T, N, 3)``.

        Points are processed ``chunk`` at a time so memory stays bounded for large meshes.
        """
        frames = torch.empty((self.steps, points.shape[0], 3), dtype=points.dtype, device=points.device)
        for start in range(0, points.shape[0], chunk):
            sl = slice(start, start + chunk)
            for t, p in enumerate(self.trajectory(points[sl], code)):
                frames[t, sl] = p
        return frames
