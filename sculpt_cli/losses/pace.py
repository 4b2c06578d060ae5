"""The pacing term: each intermediate frame an even share of the way from the source.

For a point with source position ``p_0`` and positions ``p_1 .. p_T`` after each step, let
``r_t = |p_t - p_0|`` (how far frame t has taken it) and ``R = r_T`` (how far it goes in
all). With ``R`` held constant (no gradient: the term shapes the way, not where it ends):

    L = mean_{t < T, i} ( r_t - (t / T) R )^2 / mean_i R^2

0 when every point has covered ``t / T`` of its final distance by frame t. Dividing by the
mean squared final distance makes it independent of scale and of how far the shapes are
apart. Not in the paper, whose intermediate frames are wherever the steps happen to put
them: per-pair fits put most of the change into the last steps (the README pair's frame 4
had gone 30 % of the way, frame 7 80 %).
"""

from __future__ import annotations

import torch


def pace_loss(states: torch.Tensor) -> torch.Tensor:
    """Scale-free squared lag of the frames behind an even pace.

    Args:
        states: ``(T + 1, N, 3)`` positions of ``N`` points: the source, then after each step.

    Returns:
        A scalar tensor (0 for one step).
    """
    steps = states.shape[0] - 1
    if steps < 2:
        return states.sum() * 0.0
    r = ((states[1:] - states[:1]).pow(2).sum(-1) + 1e-24).sqrt()  # (T, N)
    final = r[-1].detach()
    share = torch.arange(1, steps, device=states.device, dtype=states.dtype)[:, None] / steps
    return (r[:-1] - share * final).pow(2).mean() / final.pow(2).mean().clamp_min(1e-30)
