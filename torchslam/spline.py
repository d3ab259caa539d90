"""Cubic spline actions of Kollar & Roy, eqs. (2)-(4).

One leg is the cubic ``p(t) = a t^3 + b t^2 + c t + d``, ``t in [0, 1]`` (eqs. 2-3), fixed by the
Hermite conditions

.. math::

    p(0) = p_0,\\quad p(1) = p_g,\\quad p'(0) = s_0 D (\\cos\\theta, \\sin\\theta),\\quad
    p'(1) = s_1 D (\\cos\\phi, \\sin\\phi),\\quad \\phi = \\beta + \\alpha,

where ``D = |p_g - p_0|`` and ``beta`` the bearing of the goal from the start. The start tangent is
along the robot heading (eq. 4; ``s_0 > 0`` so it points forward). The three free parameters, the
*action*, are relative to the start-goal geometry so that one action set serves every state:

* ``s_0``: start tangent magnitude / D (dimensionless),
* ``alpha``: arrival heading relative to the start-goal bearing [rad],
* ``s_1``: end tangent magnitude / D (dimensionless).

Solving the four conditions gives::

    d = p_0,   c = m_0,   b = 3 (p_g - p_0) - 2 m_0 - m_1,   a = 2 (p_0 - p_g) + m_0 + m_1
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

ACTION_DIM = 3  # (s_0, alpha, s_1)


def spline_coefficients(*, start: Tensor, heading: Tensor, goal: Tensor, action: Tensor) -> Tensor:
    """Coefficients of the leg spline.

    Args:
        start: ``(B, 2)`` start position [m].
        heading: ``(B,)`` robot heading [rad].
        goal: ``(B, 2)`` goal position [m].
        action: ``(B, 3)`` (s_0, alpha [rad], s_1).

    Returns:
        ``(B, 4, 2)`` rows ``a, b, c, d`` of eqs. (2)-(3).
    """
    delta = goal - start
    dist = delta.square().sum(-1).clamp_min(1e-18).sqrt()  # D [m]
    beta = torch.atan2(delta[:, 1], delta[:, 0])
    s0, alpha, s1 = action.unbind(-1)
    m0 = (s0 * dist)[:, None] * torch.stack((torch.cos(heading), torch.sin(heading)), -1)
    phi = beta + alpha
    m1 = (s1 * dist)[:, None] * torch.stack((torch.cos(phi), torch.sin(phi)), -1)
    a = 2.0 * (start - goal) + m0 + m1
    b = 3.0 * (goal - start) - 2.0 * m0 - m1
    return torch.stack((a, b, m0, start), dim=1)


def spline_eval(coeffs: Tensor, t: Tensor) -> Tensor:
    """Evaluate the spline.

    Args:
        coeffs: ``(B, 4, 2)``.
        t: ``(N,)`` or ``(B, N)`` parameters in ``[0, 1]``.

    Returns:
        ``(B, N, 2)`` points [m].
    """
    if t.dim() == 1:
        t = t.expand(coeffs.shape[0], -1)
    t = t[..., None]
    a, b, c, d = (coeffs[:, i, None, :] for i in range(4))
    return ((a * t + b) * t + c) * t + d


def spline_derivative(coeffs: Tensor, t: Tensor) -> Tensor:
    """``(B, N, 2)`` derivative ``dp/dt`` at ``t`` (``(N,)`` or ``(B, N)``)."""
    if t.dim() == 1:
        t = t.expand(coeffs.shape[0], -1)
    t = t[..., None]
    a, b, c = (coeffs[:, i, None, :] for i in range(3))
    return (3.0 * a * t + 2.0 * b) * t + c


@dataclass(frozen=True)
class ActionRanges:
    """Ranges the action set is sampled from (the paper does not state them; see docs/model.md)."""

    start_scale: tuple[float, float] = (0.05, 1.5)  # s_0, fraction of D
    arrival_angle: tuple[float, float] = (-0.5 * math.pi, 0.5 * math.pi)  # alpha [rad]
    end_scale: tuple[float, float] = (0.05, 1.5)  # s_1, fraction of D

    def __post_init__(self) -> None:
        for name in ("start_scale", "arrival_angle", "end_scale"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise ValueError(f"{name}: need finite low <= high, got ({lo}, {hi})")
        for name in ("start_scale", "end_scale"):
            if getattr(self, name)[0] <= 0:
                raise ValueError(f"{name}: low must be > 0, got {getattr(self, name)[0]}")


def sample_action_set(
    num_actions: int,
    ranges: ActionRanges = ActionRanges(),
    *,
    seed: int = 0,
    dtype: torch.dtype = torch.float64,
    device: torch.device | str | None = None,
) -> Tensor:
    """A fixed action set, uniform over the ranges, deterministic for ``seed``.

    Returns:
        ``(A, 3)`` actions (s_0, alpha, s_1).
    """
    if num_actions < 1:
        raise ValueError(f"num_actions: must be >= 1, got {num_actions}")
    g = torch.Generator().manual_seed(int(seed))
    u = torch.rand(num_actions, ACTION_DIM, generator=g, dtype=torch.float64)
    lo = torch.tensor(
        [ranges.start_scale[0], ranges.arrival_angle[0], ranges.end_scale[0]], dtype=torch.float64
    )
    hi = torch.tensor(
        [ranges.start_scale[1], ranges.arrival_angle[1], ranges.end_scale[1]], dtype=torch.float64
    )
    return (lo + (hi - lo) * u).to(dtype=dtype, device=device)
