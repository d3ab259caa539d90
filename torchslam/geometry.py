"""Small geometric helpers shared by the models: angle wrapping, planar rotations, and the squared-distance
thresholds that reproduce a rounded ``sqrt`` comparison."""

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
