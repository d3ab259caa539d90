"""Multi-leg episodes for a batch of trials, learned policy or hand controller, with common random
numbers: the same landmarks, waypoints and per-leg noise stream whichever controller drives.

A trial holds ``N`` legs and the waypoint list ``(B, N + K - 1, 2)`` so that the policy always knows the
next ``K`` waypoints (``K`` = the policy's horizon, the length of its feature vector). Which ``pi_t``
drives leg ``n`` (0-based) is :func:`policy_step`: ``pi_{n+1}`` while ``n < T`` (a true ``T``-step
policy on ``N <= T`` legs), and for ``N > T`` the *iterated* policy: ``"restart"`` runs
``pi_1..pi_T`` again from the start, ``"receding"`` keeps using ``pi_1`` with the window sliding on.
"""

from __future__ import annotations

from torch import Tensor

from .noise import GroupedNoise, derive_seed
from .policy import Policy
from .rollout import LegResult, Simulator
from .types import Belief, Landmarks, Pose


def policy_step(n: int, horizon: int, mode: str = "receding") -> int:
    """1-based ``t`` of the classifier that drives 0-based leg ``n`` (module docstring)."""
    if n < horizon:
        return n + 1
    if mode == "receding":
        return 1
    if mode == "restart":
        return n % horizon + 1
    raise ValueError(f"iterate: must be 'receding' or 'restart', got {mode!r}")


def run_episodes(
    sim: Simulator,
    policy: Policy | None,
    *,
    true_pose: Pose,
    belief: Belief,
    landmarks: Landmarks,
    waypoints: Tensor,
    num_legs: int,
    window: int,
    noise_seed: int,
    iterate: str = "receding",
    record: bool = False,
) -> list[LegResult]:
    """Drive ``num_legs`` legs for the batch.

    Args:
        policy: learned policy, or ``None`` for the hand controller.
        waypoints: ``(B, num_legs + window - 1, 2)``.
        window: ``K`` waypoints the policy sees (its horizon).
        noise_seed: leg ``n`` draws from ``GroupedNoise`` seeded by ``(noise_seed, n)``.
    """
    need = num_legs + window - 1
    if waypoints.shape[1] < need:
        raise ValueError(
            f"waypoints: need {need} per trial for {num_legs} legs and window {window}, got {waypoints.shape[1]}"
        )
    B = true_pose.shape[0]
    out = []
    for n in range(num_legs):
        wps = waypoints[:, n : n + window]
        action = None
        if policy is not None:
            action = policy.decide(policy_step(n, policy.horizon, iterate), belief, wps)
        noise = GroupedNoise.independent(B, derive_seed(noise_seed, "leg", n), device=true_pose.device)
        res = sim.leg(
            true_pose=true_pose,
            belief=belief,
            landmarks=landmarks,
            goal=wps[:, 0],
            action=action,
            noise=noise,
            record=record,
        )
        out.append(res)
        true_pose, belief = res.true_pose, res.belief
    return out
