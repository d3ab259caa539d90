"""Controllers that turn a leg (robot -> goal) into odometry commands ``u = (d_trans, d_theta)``.

Both act on the *estimated* pose (the filter mean), as in Kollar & Roy Sec. IV-B, and share one small
interface: ``start(est_pose, goal, action) -> state``, ``step(state, est_pose) -> (control, state)``,
``done(state, est_pose) -> (B,) bool``. Every field of a state is batch-first ``(B, ...)``: the
simulator gathers subsets of legs from it (active-set compaction in :meth:`Simulator.leg`).

* :class:`SplineTracker`: a P-D loop on the heading error towards the spline point a look-ahead
  distance ``d`` away from the robot; approximately fixed translational speed (reduced
  by ``max(cos e, min_speed_fraction)`` when the heading error ``e`` is large, so the robot never orbits
  a goal inside its turning circle); turn rate bounded by ``max_turn_rate``.
* :class:`HandController`: the paper's distance-optimal baseline: point turn towards the goal at the
  maximum turn rate, then a straight drive (pure translation commands) to the goal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import torch
from torch import Tensor

from .geometry import sqrt_bound, wrap_angle
from .spline import spline_coefficients, spline_eval
from .types import Pose

HAND_TURNS = ("rate", "single")  # ControllerParams.hand_turn
_SQRT_DTYPES = (torch.float32, torch.float64)  # dtypes whose sqrt bounds :func:`sqrt_bound` computes


@dataclass(frozen=True)
class ControllerParams:
    """Tracking parameters the paper leaves open (values and reasons in docs/model.md)."""

    speed: float = 0.5  # [m/s] nominal translational speed
    dt: float = 0.5  # [s] control period
    max_turn_rate: float = 1.0  # [rad/s]
    lookahead: float = 1.0  # [m] look-ahead distance d along the spline
    kp: float = 1.5  # [1/s] proportional gain on the heading error
    kd: float = 0.1  # [-] derivative gain on the heading error
    goal_tolerance: float = 0.3  # [m] a leg ends when the estimate is this close to the goal
    min_speed_fraction: float = 0.1  # [-] speed floor as a fraction of `speed` at large heading error
    path_samples: int = 101  # samples of t in [0, 1] used to track the spline
    carrot_window: int = 32  # samples searched for the carrot each step, from the previous one on
    hand_turn: str = "rate"  # hand point turn: "rate" (at max_turn_rate) or "single" (one odometry command)

    def __post_init__(self) -> None:
        for name in ("speed", "dt", "max_turn_rate", "lookahead", "goal_tolerance"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be finite and > 0, got {v}")
        for name in ("kp", "kd"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: must be finite and >= 0, got {v}")
        if not 0.0 < self.min_speed_fraction <= 1.0:
            raise ValueError(f"min_speed_fraction: must be in (0, 1], got {self.min_speed_fraction}")
        if self.carrot_window < 2:
            raise ValueError(f"carrot_window: must be >= 2, got {self.carrot_window}")
        if self.path_samples < 2:
            raise ValueError(f"path_samples: must be >= 2, got {self.path_samples}")
        if self.hand_turn not in HAND_TURNS:
            raise ValueError(
                f"hand_turn: must be one of {', '.join(map(repr, HAND_TURNS))}, got {self.hand_turn!r}"
            )

    @property
    def step_length(self) -> float:
        """Nominal translation per control step [m]."""
        return self.speed * self.dt

    @property
    def max_turn_step(self) -> float:
        """Largest rotation per control step [rad]."""
        return self.max_turn_rate * self.dt

    @property
    def hand_turn_step(self) -> float:
        """Largest rotation per control step of the hand controller's point turn [rad]: ``max_turn_step``,
        or ``inf`` for ``hand_turn="single"`` (the whole turn is one odometry command)."""
        return math.inf if self.hand_turn == "single" else self.max_turn_step


class TrackerState(NamedTuple):
    """State of :class:`SplineTracker` for a batch of legs.

    Attributes:
        path: ``(B, N, 2)`` spline samples at uniform ``t``; ``path[:, -1]`` is the goal.
        target_index: ``(B,)`` long, index of the sample the look-ahead point was last taken from
            (monotone: the robot never aims backwards along the spline).
        prev_error: ``(B,)`` heading error of the previous step [rad].
        first: ``(B,)`` bool, no step taken yet (no derivative kick).
        goal: ``(B, 2)``.
    """

    path: Tensor
    target_index: Tensor
    prev_error: Tensor
    first: Tensor
    goal: Tensor


class SplineTracker:
    """P-D look-ahead tracker of a cubic spline leg (Kollar & Roy Sec. IV-B).

    The look-ahead point is the first point of the spline, at or after the previous one, that lies a
    distance ``d = lookahead`` from the estimated position (pure-pursuit "carrot", linearly interpolated
    between spline samples so that it is differentiable in the spline and the pose); when no such point
    remains it is the goal. Because the carrot is never closer than ``d`` until the end of the leg, the
    robot cannot orbit a look-ahead point inside its turning circle; spline features smaller than ``d``
    (tight hooks) are cut, as a real look-ahead tracker would.
    """

    def __init__(
        self, params: ControllerParams = ControllerParams(), smooth_saturation: bool = False
    ) -> None:
        self.params = params
        # tanh instead of clamp on the turn rate: only for gradient training (torchslam.gradient), where
        # a saturated clamp passes no gradient; the simulator's own tracker always clamps
        self.smooth_saturation = bool(smooth_saturation)

    def start(self, est_pose: Pose, goal: Tensor, action: Tensor) -> TrackerState:
        """Build the leg spline from the estimated pose to ``goal`` with ``action (B, 3)``."""
        p = self.params
        coeffs = spline_coefficients(start=est_pose[:, :2], heading=est_pose[:, 2], goal=goal, action=action)
        t = torch.linspace(0.0, 1.0, p.path_samples, dtype=est_pose.dtype, device=est_pose.device)
        B = est_pose.shape[0]
        return TrackerState(
            spline_eval(coeffs, t),
            torch.zeros(B, dtype=torch.long, device=est_pose.device),
            est_pose.new_zeros(B),
            torch.ones(B, dtype=torch.bool, device=est_pose.device),
            goal,
        )

    def target(self, state: TrackerState, est_pose: Pose) -> tuple[Tensor, Tensor]:
        """Look-ahead sample index ``(B,)`` and look-ahead point ``(B, 2)``.

        Only the ``carrot_window`` samples from the previous index on are searched; when none of them is
        ``d`` away the window's last sample is the carrot (the search moves on from there next step).
        The window is a row of one strided ``unfold`` view of the path and the distance test compares
        squared distances with :func:`~torchslam.geometry.sqrt_bound` (no ``sqrt`` over the window): the
        same index and point, bit for bit, as gathering the window and comparing ``sqrt`` distances.
        """
        p = self.params
        path, ti = state.path, state.target_index
        B, N = path.shape[:2]
        W = min(N, p.carrot_window)
        rows = torch.arange(B, device=path.device)
        pos = est_pose[:, :2]
        # 1. the window: samples ti .. ti + W - 1 (the goal repeated past the end). One strided view of
        #    every length-W window, (B, N - W + 1, 2, W); a window that would run past the end starts at
        #    N - W instead and its samples before ti are masked.
        start = ti.clamp_max(N - W)
        win = path.detach().unfold(1, W, 1)[rows, start]  # (B, 2, W); the search is discrete: no graph
        dx, dy = win[:, 0] - pos[:, :1].detach(), win[:, 1] - pos[:, 1:].detach()
        # 2. first sample at least d away: ``sqrt(max(q, 1e-18)) >= d`` as a bound on q (no sqrt); the
        #    window's last sample is forced "far" so that the first maximum also covers "none is far"
        c = sqrt_bound(p.lookahead, path.dtype, upper=False) if path.dtype in _SQRT_DTYPES else None
        if c is None:
            far = (dx * dx + dy * dy).clamp_min(1e-18).sqrt() >= p.lookahead
        elif float(torch.tensor(1e-18, dtype=path.dtype)) >= c:
            far = torch.ones_like(dx, dtype=torch.bool)
        else:
            far = dx * dx + dy * dy >= c
        far &= torch.arange(W, device=path.device) >= (ti - start)[:, None]
        far[:, -1] = True
        hi = start + far.to(torch.uint8).max(-1).indices  # first maximum (faster than argmax on CPU)
        # 3. interpolate between the samples either side of distance d
        lo = (hi - 1).clamp_min(0)
        p_hi, p_lo = path[rows, hi], path[rows, lo]
        d_hi = (p_hi - pos).square().sum(-1).clamp_min(1e-18).sqrt()
        d_lo = (p_lo - pos).square().sum(-1).clamp_min(1e-18).sqrt()
        w = ((p.lookahead - d_lo) / (d_hi - d_lo).clamp_min(1e-12)).clamp(0.0, 1.0)
        w = torch.where(hi > lo, w, torch.ones_like(w))[:, None]
        return hi, p_lo + w * (p_hi - p_lo)

    def step(self, state: TrackerState, est_pose: Pose) -> tuple[Tensor, TrackerState]:
        """One control step: ``(B, 2)`` command and the new state."""
        p = self.params
        index, target = self.target(state, est_pose)
        delta = target - est_pose[:, :2]
        err = wrap_angle(torch.atan2(delta[:, 1], delta[:, 0]) - est_pose[:, 2])
        prev = torch.where(state.first, err, state.prev_error)
        omega = p.kp * err + p.kd * wrap_angle(err - prev) / p.dt
        if self.smooth_saturation:  # w_max tanh(w / w_max): slope 1 at 0, never flat
            omega = p.max_turn_rate * torch.tanh(omega / p.max_turn_rate)
        else:
            omega = omega.clamp(-p.max_turn_rate, p.max_turn_rate)
        v = p.speed * torch.cos(err).clamp(p.min_speed_fraction, 1.0)
        control = torch.stack((v * p.dt, omega * p.dt), dim=-1)
        return control, state._replace(
            target_index=index, prev_error=err, first=torch.zeros_like(state.first)
        )

    def done(self, state: TrackerState, est_pose: Pose) -> Tensor:
        """``(B,)`` bool: the estimated position is within ``goal_tolerance`` of the goal."""
        return (state.goal - est_pose[:, :2]).square().sum(-1) < self.params.goal_tolerance**2


class HandState(NamedTuple):
    """State of :class:`HandController`: ``goal (B, 2)`` and ``turning (B,)`` bool (phase 1)."""

    goal: Tensor
    turning: Tensor


class HandController:
    """Distance-optimal baseline: turn in place at the maximum rate to face the goal, then drive straight.

    Phase 1 commands pure rotations ``(0, clamp(e, +-hand_turn_step))`` until the (estimated) bearing
    error is closed; phase 2 commands pure translations ``(min(step_length, along), 0)`` where ``along``
    is the estimated remaining distance along the heading. The leg ends when the estimate is within
    ``goal_tolerance`` of the goal or no distance remains along the heading.
    """

    def __init__(self, params: ControllerParams = ControllerParams()) -> None:
        self.params = params

    def start(self, est_pose: Pose, goal: Tensor, action: Tensor | None = None) -> HandState:
        B = est_pose.shape[0]
        return HandState(goal, torch.ones(B, dtype=torch.bool, device=est_pose.device))

    def _geometry(self, state: HandState, est_pose: Pose) -> tuple[Tensor, Tensor]:
        delta = state.goal - est_pose[:, :2]
        th = est_pose[:, 2]
        err = wrap_angle(torch.atan2(delta[:, 1], delta[:, 0]) - th)
        along = delta[:, 0] * torch.cos(th) + delta[:, 1] * torch.sin(th)
        return err, along

    def step(self, state: HandState, est_pose: Pose) -> tuple[Tensor, HandState]:
        p = self.params
        err, along = self._geometry(state, est_pose)
        turn = err.clamp(-p.hand_turn_step, p.hand_turn_step)
        drive = torch.minimum(along.clamp_min(0.0), torch.full_like(along, p.step_length))
        zero = torch.zeros_like(err)
        control = torch.where(
            state.turning[:, None], torch.stack((zero, turn), -1), torch.stack((drive, zero), -1)
        )
        turning = state.turning & (err.abs() > p.hand_turn_step)
        return control, state._replace(turning=turning)

    def done(self, state: HandState, est_pose: Pose) -> Tensor:
        err, along = self._geometry(state, est_pose)
        close = (state.goal - est_pose[:, :2]).square().sum(-1) < self.params.goal_tolerance**2
        return close | (~state.turning & (along <= 1e-6))
