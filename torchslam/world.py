"""The simulated world: a square arena with uniformly scattered point landmarks (Kollar & Roy Sec. V).

All samplers are batched and take an explicit ``torch.Generator`` so that runs are reproducible and
common random numbers are the caller's choice. Coordinates are in ``[0, size]^2`` [m].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from .types import Landmarks, Pose


def _uniform(
    shape: tuple[int, ...],
    low: float,
    high: float,
    generator: torch.Generator | None,
    dtype: torch.dtype,
    device: torch.device | str | None,
) -> Tensor:
    u = torch.rand(shape, generator=generator, dtype=dtype, device=device)
    return low + (high - low) * u


def sample_landmarks(
    batch: int,
    num_landmarks: int,
    size: float,
    *,
    generator: torch.Generator | None = None,
    dtype: torch.dtype = torch.float64,
    device: torch.device | str | None = None,
) -> Landmarks:
    """Landmarks uniform over the ``size x size`` world.

    Returns:
        ``(B, L, 2)`` [m].
    """
    return _uniform((batch, num_landmarks, 2), 0.0, size, generator, dtype, device)


def landmark_prior(size: float) -> tuple[float, float]:
    """Prior of one landmark of the ``size x size`` world before it is seen: the moments of the uniform
    distribution :func:`sample_landmarks` draws from, per axis.

    .. math::

        x_j, y_j \\sim U(0, s): \\quad c = E[x_j] = s / 2, \\quad v = \\mathrm{Var}[x_j] = s^2 / 12

    so an unseen landmark's slot of the paper's state xi has mean ``(c, c)`` and covariance ``v I``
    (trace ``2 s^2 / 12``). For the paper's 35 m world: ``c = 17.5`` m, ``v = 102.08`` m^2.

    Returns:
        ``(c [m], v [m^2])``.
    """
    if not (math.isfinite(size) and size > 0):
        raise ValueError(f"size: must be finite and > 0, got {size}")
    return 0.5 * size, size * size / 12.0


def sample_poses(
    batch: int,
    size: float,
    *,
    margin: float = 0.0,
    generator: torch.Generator | None = None,
    dtype: torch.dtype = torch.float64,
    device: torch.device | str | None = None,
) -> Pose:
    """Robot poses: position uniform over ``[margin, size - margin]^2``, heading uniform in ``[-pi, pi)``.

    Returns:
        ``(B, 3)`` [m, m, rad].
    """
    if not 0.0 <= margin < 0.5 * size:
        raise ValueError(f"margin: must be in [0, size/2) = [0, {0.5 * size}), got {margin}")
    xy = _uniform((batch, 2), margin, size - margin, generator, dtype, device)
    th = _uniform((batch, 1), -math.pi, math.pi, generator, dtype, device)
    return torch.cat((xy, th), dim=-1)


def check_travel_range(
    min_dist: float, max_dist: float, size: float, names: tuple[str, str] = ("min_dist", "max_dist")
) -> None:
    """Raise ``ValueError`` unless every point of the world has a reachable next waypoint.

    From the centre the farthest point of the world is ``size / sqrt(2)`` away, so ``min_dist`` must be
    below that; ``max_dist >= min_dist >= 0`` and ``max_dist > 0`` are required as well. ``names`` are
    the field names the messages use (e.g. the config keys).
    """
    lo, hi = names
    if not (math.isfinite(min_dist) and min_dist >= 0):
        raise ValueError(f"{lo}: must be finite and >= 0, got {min_dist}")
    if not (math.isfinite(max_dist) and max_dist >= min_dist and max_dist > 0):
        raise ValueError(f"{hi}: must be finite, > 0 and >= {lo}={min_dist}, got {max_dist}")
    if min_dist >= size / math.sqrt(2.0):
        raise ValueError(
            f"{lo}: {min_dist} m cannot fit a {size} x {size} m world (must be < {size / math.sqrt(2):.3f})"
        )


@dataclass(frozen=True)
class WorldSettings:
    """The world PSDP trains in and the trials are drawn from (plain values; validated on construction).

    Attributes:
        size: side of the square world [m].
        num_landmarks: point landmarks, uniform over the world [-].
        min_travel, max_travel: distance range of the next waypoint from the current one [m]
            (:func:`check_travel_range`).
        start_margin: sampled start positions keep this distance from the walls [m].
    """

    size: float = 35.0  # [m]
    num_landmarks: int = 10  # [-]
    min_travel: float = 7.0  # [m]
    max_travel: float = 15.0  # [m]
    start_margin: float = 2.0  # [m]

    def __post_init__(self) -> None:
        if not (math.isfinite(self.size) and self.size > 0):
            raise ValueError(f"size: must be finite and > 0, got {self.size}")
        if not (isinstance(self.num_landmarks, int) and self.num_landmarks >= 0):
            raise ValueError(f"num_landmarks: must be an integer >= 0, got {self.num_landmarks!r}")
        check_travel_range(self.min_travel, self.max_travel, self.size, ("min_travel", "max_travel"))
        if not 0.0 <= self.start_margin < 0.5 * self.size:
            raise ValueError(
                f"start_margin: must be in [0, size/2) = [0, {0.5 * self.size}), got {self.start_margin}"
            )


def sample_next_waypoint(
    current: Tensor,
    min_dist: float,
    max_dist: float,
    size: float,
    *,
    generator: torch.Generator | None = None,
    max_rounds: int = 200,
) -> Tensor:
    """Next waypoint uniform (by area) over the annulus ``min_dist <= |w - current| <= max_dist``,
    restricted to the world (rejection sampling, vectorised).

    Args:
        current: ``(B, 2)`` current waypoint or robot position [m].

    Returns:
        ``(B, 2)`` [m].
    """
    check_travel_range(min_dist, max_dist, size)
    B = current.shape[0]
    out = current.clone()
    todo = torch.ones(B, dtype=torch.bool, device=current.device)
    for _ in range(max_rounds):
        # draw for every element (keeps the generator stream independent of which elements are done)
        r = torch.sqrt(_uniform((B,), min_dist**2, max_dist**2, generator, current.dtype, current.device))
        a = _uniform((B,), -math.pi, math.pi, generator, current.dtype, current.device)
        cand = current + r[:, None] * torch.stack((torch.cos(a), torch.sin(a)), -1)
        ok = todo & (cand >= 0).all(-1) & (cand <= size).all(-1)
        out = torch.where(ok[:, None], cand, out)
        todo = todo & ~ok
        if not bool(todo.any()):
            return out
    raise RuntimeError(
        f"sample_next_waypoint: {int(todo.sum())} waypoints not placed after {max_rounds} rounds"
    )


def sample_waypoints(
    start: Tensor,
    num_waypoints: int,
    min_dist: float,
    max_dist: float,
    size: float,
    *,
    generator: torch.Generator | None = None,
) -> Tensor:
    """Ordered waypoint sequences, each uniformly within the travel range of the previous one.

    Args:
        start: ``(B, 2)`` start positions [m].

    Returns:
        ``(B, N, 2)`` [m].
    """
    pts, cur = [], start
    for _ in range(num_waypoints):
        cur = sample_next_waypoint(cur, min_dist, max_dist, size, generator=generator)
        pts.append(cur)
    if not pts:
        return start.new_zeros(start.shape[0], 0, 2)
    return torch.stack(pts, dim=1)
