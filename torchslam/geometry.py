"""Small geometric helpers shared by the models: angle wrapping, planar rotations, the distance of a point
from a segment, and the squared-distance thresholds that reproduce a rounded ``sqrt`` comparison."""

from __future__ import annotations

import functools
import math

import torch
from torch import Tensor


def wrap_angle(angle: Tensor) -> Tensor:
    """Wrap angles to ``(-pi, pi]`` smoothly: ``atan2(sin a, cos a)`` has derivative 1 everywhere.

    Args:
        angle: any shape [rad].

    Returns:
        Same shape [rad].
    """
    return torch.atan2(torch.sin(angle), torch.cos(angle))


def segment_distance(point: Tensor, start: Tensor, end: Tensor) -> Tensor:
    """Distance of points from the segments ``start -> end``.

    .. math::

        d = |p - a - \\lambda (b - a)|, \\quad \\lambda = \\operatorname{clamp}\\Big(
        \\frac{(p - a) \\cdot (b - a)}{|b - a|^2}, 0, 1\\Big)

    Args:
        point, start, end: ``(..., 2)`` [m], broadcast together.

    Returns:
        ``(...)`` [m]; differentiable wherever ``d > 0`` (``sqrt`` clamped at ``1e-18``).
    """
    ab, ap = end - start, point - start
    lam = ((ap * ab).sum(-1) / ab.square().sum(-1).clamp_min(1e-18)).clamp(0.0, 1.0)
    return (ap - lam[..., None] * ab).square().sum(-1).clamp_min(1e-18).sqrt()


@functools.lru_cache(maxsize=256)
def sqrt_bound(value: float, dtype: torch.dtype, *, upper: bool) -> float:
    """Bound ``c`` on ``q`` that reproduces a comparison of the rounded ``sqrt(q)`` with ``value``.

    With ``v = value`` rounded to ``dtype`` and ``fl`` the (correctly rounded, monotone) ``sqrt`` of
    ``dtype``: ``upper=True`` gives the largest ``c`` with ``fl(sqrt(c)) <= v``, so that
    ``fl(sqrt(q)) <= v  <=>  q <= c``; ``upper=False`` the smallest ``c`` with ``fl(sqrt(c)) >= v``, so that
    ``fl(sqrt(q)) >= v  <=>  q >= c``. Squared ranges compared with ``c`` therefore select exactly what the
    ranges compared with ``value`` select (``value**2`` alone can differ at the boundary by a rounding).
    Computed once per ``(value, dtype)`` (a few ``nextafter`` steps from ``v * v``).
    """
    if not math.isfinite(value):
        return value
    v = torch.tensor(value, dtype=dtype)
    x = v * v
    inf = torch.tensor(math.inf, dtype=dtype)
    if upper:
        while bool(x.sqrt() > v):
            x = torch.nextafter(x, -inf)
        while bool((nx := torch.nextafter(x, inf)).sqrt() <= v):
            x = nx
    else:
        while bool(x.sqrt() < v):
            x = torch.nextafter(x, inf)
        while bool((nx := torch.nextafter(x, -inf)).sqrt() >= v):
            x = nx
    return float(x)
