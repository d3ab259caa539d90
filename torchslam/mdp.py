"""The exploration MDP of Kollar & Roy Sec. IV.

State
    The estimated robot pose and the ordered list of the next ``K`` waypoints the planner has handed
    over. The policy sees them as robot-frame polar coordinates (the paper's footnote 1): for every
    waypoint its range [m] and bearing [rad] from the estimated pose, ``features (B, 2K)`` ordered
    ``[r_1, b_1, r_2, b_2, ...]``.
Transition
    After a leg to waypoint 1 the list shifts by one and a new waypoint is drawn uniformly (by area)
    within ``[min_travel, max_travel]`` of the last one, inside the world (Sec. IV-C).
Reward
    ``r = u_before - u_after`` with ``u`` the trace (or determinant) of the pose covariance (Sec. IV-D).
    The return of legs ``t..T`` telescopes to ``u_t - u_{T+1}``. Optionally (the corridor of Sec. IV-D,
    described there and not used in the paper's experiments) a leg that leaves the corridor around its
    start-goal line costs a large penalty (:func:`corridor_penalty`).

Start states (PSDP's proposal distribution, "sampled uniformly over the size of the world")
    Robot position uniform over the world less a margin, heading uniform; the ``K`` waypoints chained by
    the transition rule from the robot position; landmarks uniform. The EKF belief is *fresh*: mean at
    the sampled pose, covariance ``diag(filter.initial_pose_std)^2`` on the pose and no landmark mapped
    yet; the true pose is drawn from that belief, so the filter is consistent from the start.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import Tensor

from .ekf import initial_belief
from .geometry import wrap_angle
from .types import Belief, Landmarks, Pose
from .world import WorldSettings, sample_landmarks, sample_next_waypoint, sample_poses, sample_waypoints

METRICS = ("trace", "det")  # the uncertainty u of the reward (Sec. IV-D)


class StartStates(NamedTuple):
    """A batch of sampled MDP states with their hidden world.

    Attributes:
        true_pose: ``(B, 3)``.
        belief: fresh EKF belief with ``L`` slots.
        landmarks: ``(B, L, 2)`` true landmarks.
        waypoints: ``(B, K, 2)``.
    """

    true_pose: Pose
    belief: Belief
    landmarks: Landmarks
    waypoints: Tensor

    def index(self, idx: Tensor) -> StartStates:
        """Select (or repeat) batch elements."""
        return StartStates(
            self.true_pose[idx],
            Belief(*(x[idx] for x in self.belief)),
            self.landmarks[idx],
            self.waypoints[idx],
        )

    def to(self, device: torch.device | str | None = None, dtype: torch.dtype | None = None) -> StartStates:
        """The states with every floating tensor cast to ``dtype`` and every tensor moved to ``device``
        (``None``: unchanged); the belief's ``initialized`` mask stays bool."""

        def f(x: Tensor) -> Tensor:
            return x.to(device=device, dtype=dtype) if x.is_floating_point() else x.to(device=device)

        return StartStates(
            f(self.true_pose), Belief(*(f(x) for x in self.belief)), f(self.landmarks), f(self.waypoints)
        )


def waypoint_features(pose: Pose, waypoints: Tensor) -> Tensor:
    """Robot-frame polar coordinates of the waypoints.

    Args:
        pose: ``(B, 3)`` estimated pose.
        waypoints: ``(B, K, 2)``.

    Returns:
        ``(B, 2K)`` ``[r_1, b_1, ..., r_K, b_K]`` (range [m], bearing in ``(-pi, pi]`` [rad]).
    """
    d = waypoints - pose[:, None, :2]
    r = d.square().sum(-1).sqrt()
    b = wrap_angle(torch.atan2(d[..., 1], d[..., 0]) - pose[:, None, 2])
    return torch.stack((r, b), dim=-1).flatten(1)


def sample_start_states(
    n: int,
    *,
    num_waypoints: int,
    world: WorldSettings,
    pose_cov: Tensor,
    generator: torch.Generator,
    dtype: torch.dtype = torch.float64,
) -> StartStates:
    """``n`` states from the proposal distribution in ``world`` (module docstring)."""
    w = world
    est = sample_poses(n, w.size, margin=w.start_margin, generator=generator, dtype=dtype)
    wps = sample_waypoints(est[:, :2], num_waypoints, w.min_travel, w.max_travel, w.size, generator=generator)
    lms = sample_landmarks(n, w.num_landmarks, w.size, generator=generator, dtype=dtype)
    P0 = pose_cov.to(dtype)
    chol = torch.linalg.cholesky(P0 + 1e-300 * torch.eye(3, dtype=dtype)) if P0.abs().sum() > 0 else P0
    eps = torch.randn(n, 3, generator=generator, dtype=dtype)
    true = est + eps @ chol.mT
    true = torch.cat((true[:, :2], wrap_angle(true[:, 2:])), dim=-1)
    return StartStates(true, initial_belief(est, P0, w.num_landmarks), lms, wps)


def shift_waypoints(
    waypoints: Tensor,
    groups: Tensor,
    representatives: Tensor,
    *,
    min_travel: float,
    max_travel: float,
    size: float,
    generator: torch.Generator,
) -> Tensor:
    """The transition of the waypoint list, with one new waypoint per group (common random numbers).

    Args:
        waypoints: ``(B, K, 2)``.
        groups: ``(B,)`` group of every element (elements of a group share their waypoint list).
        representatives: ``(G,)`` one element index per group.

    Returns:
        ``(B, K, 2)``: ``waypoints[:, 1:]`` followed by the new waypoint.
    """
    new = sample_next_waypoint(
        waypoints[representatives, -1], min_travel, max_travel, size, generator=generator
    )
    return torch.cat((waypoints[:, 1:], new[groups][:, None]), dim=1)


def uncertainty(belief: Belief, metric: str) -> Tensor:
    """``(B,)`` trace or determinant of the pose covariance (the paper's ``u``)."""
    P = belief.pose_cov
    if metric == "trace":
        return torch.diagonal(P, dim1=-2, dim2=-1).sum(-1)
    if metric == "det":
        return torch.linalg.det(P)
    raise ValueError(f"metric: must be one of {METRICS}, got {metric!r}")


def check_corridor(width: float | None, penalty: float) -> None:
    """Refuse a corridor ``width`` that is not ``> 0`` (``None``: no corridor) or a ``penalty`` that is not
    finite and ``>= 0``, in one line naming the setting (the checks of every learner's settings)."""
    if width is not None and not width > 0:
        raise ValueError(f"corridor_width: must be > 0 (or null: no corridor), got {width}")
    if not (math.isfinite(penalty) and penalty >= 0):
        raise ValueError(f"corridor_penalty: must be finite and >= 0, got {penalty}")


def corridor_penalty(
    max_line_distance: Tensor, width: float | None, penalty: float, softness: float | None = None
) -> Tensor:
    """``(B,)`` penalty of legs that leave the corridor around their start-goal line (Sec. IV-D).

    The corridor is the set of points within ``width / 2`` of the straight segment from the leg's start to
    its goal (the paper's ``w`` is that half-width); a leg whose true position ever lies farther, its
    ``max_line_distance`` ``d`` (:class:`~torchslam.rollout.LegResult`) above ``h = width / 2``, costs

    .. math::

        c = P \\, \\mathbb{1}[d > h]                                   \\quad \\text{(exact: PSDP, evaluation)}

        c_\\tau = P \\big(\\sigma((d - h) / \\tau) + \\operatorname{relu}(d - h) / 1\\,\\mathrm{m}\\big)
                                                                       \\quad \\text{(smooth: gradient training)}

    The smooth form (``softness = tau > 0`` [m]) replaces the step by a sigmoid of width ``tau`` and adds a
    slope of ``P`` per metre outside, so that the gradient does not vanish far from the boundary.

    Args:
        max_line_distance: ``(B,)`` [m].
        width: corridor width [m]; ``None`` or ``inf``: no corridor (the penalty is exactly 0).
        penalty: ``P`` [reward units].
        softness: ``tau`` [m], or ``None`` for the exact step.
    """
    if width is None or width == float("inf"):
        return torch.zeros_like(max_line_distance)
    excess = max_line_distance - 0.5 * width
    if softness is None:
        return penalty * (excess > 0).to(max_line_distance.dtype)
    return penalty * (torch.sigmoid(excess / softness) + excess.clamp_min(0.0))
