"""Legs driven by continuous actors from a given leg on, with common random numbers across copies.

:func:`advance` takes a batch of states through its first legs with the actors (each state its own
noise); :func:`continuation_returns` runs ``M`` copies of every state from a leg to the end of the
horizon, copy ``m`` starting with its own first action and following the actors after it, all copies of
a state on the same noise and new waypoints, so that two copies differ by their first action alone. The
zeroth-order estimator of :mod:`torchslam.gradient` perturbs that first action; the multi-step bound of
:mod:`torchslam.bounds` (:func:`~torchslam.bounds.actor_multistep_values`) values a whole action set.
Nothing here carries a graph.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from torch import Tensor

from .mdp import StartStates, corridor_penalty, shift_waypoints, uncertainty, waypoint_features
from .noise import GroupedNoise, derive_seed
from .rollout import Simulator
from .types import Belief
from .world import WorldSettings


def advance(
    sim: Simulator,
    actors: Sequence[Callable[[Tensor], Tensor]],
    states: StartStates,
    legs: int,
    *,
    noise_seed: int,
    world: WorldSettings,
) -> StartStates:
    """Where ``actors[0..legs-1]`` take ``states`` after ``legs`` legs (no graph): each state its own
    noise ``(noise_seed, "leg", j)`` and new waypoints ``(noise_seed, "waypoints", j)``, the streams of
    :func:`episode_return` for the same seed."""
    B = states.true_pose.shape[0]
    groups = torch.arange(B, device=states.true_pose.device)
    shift = {"min_travel": world.min_travel, "max_travel": world.max_travel, "size": world.size}
    true_pose, belief, wps = states.true_pose, states.belief, states.waypoints
    with torch.no_grad():
        for j in range(legs):
            res = sim.leg(
                true_pose=true_pose,
                belief=belief,
                landmarks=states.landmarks,
                goal=wps[:, 0],
                action=actors[j](waypoint_features(belief.pose, wps)),
                noise=GroupedNoise.independent(B, derive_seed(noise_seed, "leg", j), device=groups.device),
            )
            true_pose, belief = res.true_pose, res.belief
            gen = torch.Generator().manual_seed(derive_seed(noise_seed, "waypoints", j))
            wps = shift_waypoints(wps, groups, groups, generator=gen, **shift)
    return StartStates(true_pose, belief, states.landmarks, wps)


def continuation_returns(
    sim: Simulator,
    actors: Sequence[Callable[[Tensor], Tensor]],
    states: StartStates,
    leg: int,
    first: Tensor,
    *,
    noise_seed: int,
    world: WorldSettings,
    metric: str = "trace",
    corridor: tuple[float | None, float, float | None] = (None, 0.0, None),
) -> tuple[Tensor, Tensor, int]:
    """The return of legs ``leg..T`` of ``M`` copies of every state, copy ``m`` starting with action
    ``first[:, m]`` and following ``actors[leg..T-1]`` after it (no graph).

    The copies of one state share every noise draw (``(noise_seed, "zo-leg", j)``) and every new
    waypoint (``(noise_seed, "zo-waypoints", j)``) of legs ``j = leg-1..T-1`` (0-based): common random
    numbers, so that two copies differ by their first action alone.

    Args:
        states: ``B`` states standing at leg ``leg`` (``T - leg + 1`` waypoints ahead of them, as
            :func:`advance` leaves them, the list of length ``T``).
        first: ``(B, M, 3)`` first actions.
        corridor: ``(width, penalty, _)``: the exact penalty of every leg (PSDP's).

    Returns:
        ``((B, M) returns, (B, M) corridor penalties, capped legs)``.
    """
    B, M = first.shape[:2]
    T = len(actors)
    dev = states.true_pose.device
    idx = torch.arange(B, device=dev).repeat_interleave(M)
    reps = torch.arange(B, device=dev) * M
    shift = {"min_travel": world.min_travel, "max_travel": world.max_travel, "size": world.size}
    width_c, penalty_c, _ = corridor
    true_pose, belief = states.true_pose[idx], Belief(*(x[idx] for x in states.belief))
    landmarks, wps = states.landmarks[idx], states.waypoints[idx]
    u0 = uncertainty(belief, metric)
    penalty = torch.zeros_like(u0)
    capped = 0
    with torch.no_grad():
        for j in range(leg - 1, T):
            action = (
                first.reshape(B * M, 3) if j == leg - 1 else actors[j](waypoint_features(belief.pose, wps))
            )
            res = sim.leg(
                true_pose=true_pose,
                belief=belief,
                landmarks=landmarks,
                goal=wps[:, 0],
                action=action,
                noise=GroupedNoise(
                    idx, torch.Generator().manual_seed(derive_seed(noise_seed, "zo-leg", j)), B
                ),
            )
            penalty = penalty + corridor_penalty(res.max_line_distance, width_c, penalty_c, None)
            capped += int((~res.reached).sum())
            true_pose, belief = res.true_pose, res.belief
            if j < T - 1:
                gen = torch.Generator().manual_seed(derive_seed(noise_seed, "zo-waypoints", j))
                wps = shift_waypoints(wps, idx, reps, generator=gen, **shift)
    ret = u0 - uncertainty(belief, metric) - penalty
    return ret.reshape(B, M), penalty.reshape(B, M), capped
