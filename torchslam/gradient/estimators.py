"""The two gradient estimators of :mod:`torchslam.gradient.learner` (its docstring has the equations).

* pathwise: :func:`episode_return`, the ``T``-leg return as a differentiable function of the actors'
  parameters, driven in the *training simulator* (:func:`training_simulator`: the turn-rate saturation
  smoothed); backpropagating it is the gradient;
* zeroth order: :func:`zeroth_order_gradient`, the antithetic randomised-smoothing estimate of the
  return's gradient with respect to one leg's action, in the unmodified simulator (:class:`ZerothOrder`).
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import torch
from torch import Tensor

from ..actor_rollouts import advance, continuation_returns
from ..mdp import (
    StartStates,
    corridor_penalty,
    shift_waypoints,
    uncertainty,
    waypoint_features,
)
from ..noise import GroupedNoise, derive_seed
from ..rollout import Simulator
from ..types import Belief
from ..world import WorldSettings
from .settings import OBJECTIVES, SHAPINGS

__all__ = [
    "PolicyStep",
    "ZerothOrder",
    "episode_return",
    "leg_gain",
    "paired_gain",
    "training_simulator",
    "zeroth_order_gradient",
]


class PolicyStep:
    """Step ``t`` (1-based) of a :class:`~torchslam.policy.Policy` as an actor of :func:`episode_return`:
    it acts on the estimated pose and the waypoints (:meth:`Policy.act`), not on the actor's features, so
    a policy over an action set (PSDP's, whatever its steps' features) drives the same legs as the actors.
    """

    def __init__(self, policy: Any, t: int) -> None:
        self.policy, self.t = policy, t

    def act_on(self, pose: Tensor, waypoints: Tensor) -> Tensor:
        """``(B, 3)`` the step's actions for ``pose (B, 3)`` and ``waypoints (B, W, 2)``."""
        return self.policy.act(self.t, pose, waypoints)


def paired_gain(final: Tensor, reference: Tensor, weight: float, temperature: float) -> Tensor:
    """``(B,)`` the paired term ``w sigmoid((log u_ref - log u) / tau)`` of final uncertainties ``final``
    and ``reference`` (both ``(B,)``, > 0, the same states and noise): a smooth count of the states on
    which the policy ends with less uncertainty than the reference (``w / 2`` on a tie; a state decided
    by more than a few ``tau`` in relative terms adds ``w`` or nothing and no gradient)."""
    return weight * torch.sigmoid((torch.log(reference) - torch.log(final)) / temperature)


def leg_gain(u0: Tensor, u1: Tensor, objective: str = "return", power: float = 0.25) -> Tensor:
    """What a leg from uncertainty ``u0`` to ``u1`` (both ``(B,)``, > 0) earns under ``objective``.

    * ``"return"``: ``u0 - u1``, the paper's reward (the drop in the uncertainty);
    * ``"log_ratio"``: ``log u0 - log u1``, the relative drop;
    * ``"power"``: ``(u0^p - u1^p) / p`` with ``p = power`` in (0, 1], the difference of the Box-Cox
      transforms ``(u^p - 1) / p`` of the two (Box & Cox, JRSS-B 1964): the gradient weighs a trial by
      ``u^(p - 1)``, between the return's 1 and the log ratio's ``1 / u``. ``p = 1`` is ``"return"``
      (the same expression, bit for bit); ``p -> 0`` tends to ``"log_ratio"``. Computed as
      ``-u0^p expm1(p (log u1 - log u0)) / p``, exact to rounding even where ``p`` is small.

    A sum of leg gains over legs telescopes: ``(u_1^p - u_{T+1}^p) / p`` (``log(u_1 / u_{T+1})``) per
    episode, as the return's ``u_1 - u_{T+1}``.
    """
    if objective == "return" or (objective == "power" and power == 1):
        return u0 - u1
    if objective == "log_ratio":
        return torch.log(u0) - torch.log(u1)
    if objective == "power":
        if not 0 < power <= 1:
            raise ValueError(f"objective_power: must be in (0, 1], got {power!r}")
        return -(u0**power) * torch.expm1(power * (torch.log(u1) - torch.log(u0))) / power
    raise ValueError(f"objective: must be one of {list(OBJECTIVES)}, got {objective!r}")


def training_simulator(sim: Simulator, smooth_saturation: bool) -> Simulator:
    """The simulator of the training pass: ``sim`` itself, or a shallow copy whose spline tracker
    saturates the turn rate with ``tanh`` (the filter, models and step cap are shared)."""
    if not smooth_saturation:
        return sim
    out = copy.copy(sim)
    out.tracker = type(sim.tracker)(sim.params, smooth_saturation=True)
    return out


def episode_return(
    sim: Simulator,
    actors: Sequence[Callable[[Tensor], Tensor]],
    states: StartStates,
    *,
    noise_seed: int,
    world: WorldSettings,
    metric: str = "trace",
    truncate: int = 0,
    corridor: tuple[float | None, float, float | None] = (None, 0.0, None),
    objective: str = "return",
    objective_power: float = 0.25,
) -> tuple[Tensor, dict[str, Any]]:
    """The ``T = len(actors)``-leg return of every state, differentiable in the actors' outputs.

    Args:
        sim: the simulator (the training one, or the unmodified one for scoring).
        actors: ``T`` callables ``(B, 2T) features -> (B, 3) actions`` (or :class:`PolicyStep` s); leg
            ``k`` uses ``actors[k]``.
        states: ``B`` start states with ``T`` waypoints (after every leg the list shifts and a new
            waypoint is drawn, as in PSDP).
        noise_seed: leg ``k`` draws its noise from ``GroupedNoise.independent(B, (noise_seed, "leg", k))``
            and its new waypoint from ``(noise_seed, "waypoints", k)``: fixed for given states and seed.
        truncate: detach pose and belief every ``truncate`` legs (0: never).
        corridor: ``(width, penalty, softness)`` of :func:`torchslam.mdp.corridor_penalty` (``softness``
            ``None``: the exact step, as PSDP values it).
        objective: ``"return"``: leg ``k`` earns ``u_k - u_{k+1}`` (the paper's reward, the drop in the
            uncertainty); ``"log_ratio"``: ``log u_k - log u_{k+1}`` (the relative drop: the sum over the
            legs is ``log(u_1 / u_{T+1})``, so a trial with a large uncertainty does not outweigh the
            others); ``"power"``: ``(u_k^p - u_{k+1}^p) / p`` with ``p = objective_power``, between the
            two (:func:`leg_gain`; its sum over the legs is ``(u_1^p - u_{T+1}^p) / p``). The corridor
            penalty is subtracted in all three.
        objective_power: ``p`` in (0, 1] of ``objective="power"``.

    Returns:
        ``((B,) return, info)``; ``info`` holds ``capped_legs`` (legs stopped by the step cap),
        ``actions`` (``(T, B, 3)``, detached), ``penalty`` (``(B,)``, detached) and ``final`` (``(B,)``,
        the uncertainty after the last leg, with its graph).
    """
    B, T = states.true_pose.shape[0], len(actors)
    if objective not in OBJECTIVES:
        raise ValueError(f"objective: must be one of {list(OBJECTIVES)}, got {objective!r}")
    if objective == "power" and not 0 < objective_power <= 1:
        raise ValueError(f"objective_power: must be in (0, 1], got {objective_power!r}")
    if states.waypoints.shape[1] != T:
        raise ValueError(
            f"states: need {T} waypoints per state for {T} actors, got {states.waypoints.shape[1]}"
        )
    groups = torch.arange(B, device=states.true_pose.device)
    true_pose, belief, wps = states.true_pose, states.belief, states.waypoints
    total = true_pose.new_zeros(B)
    penalty = true_pose.new_zeros(B)
    capped, acts = 0, []
    width, P, tau = corridor
    for k in range(T):
        if truncate and k > 0 and k % truncate == 0:
            true_pose = true_pose.detach()
            belief = Belief(belief.mean.detach(), belief.cov.detach(), belief.initialized)
        u0 = uncertainty(belief, metric)
        actor = actors[k]
        if isinstance(actor, PolicyStep):
            action = actor.act_on(belief.pose, wps)
        else:
            action = actor(waypoint_features(belief.pose, wps))
        acts.append(action.detach())
        gen = torch.Generator().manual_seed(derive_seed(noise_seed, "waypoints", k))
        res = sim.leg(
            true_pose=true_pose,
            belief=belief,
            landmarks=states.landmarks,
            goal=wps[:, 0],
            action=action,
            noise=GroupedNoise.independent(B, derive_seed(noise_seed, "leg", k), device=true_pose.device),
        )
        c = corridor_penalty(res.max_line_distance, width, P, tau)
        u1 = uncertainty(res.belief, metric)
        total = total + leg_gain(u0, u1, objective, objective_power) - c
        penalty = penalty + c.detach()
        capped += int((~res.reached).sum())
        true_pose, belief = res.true_pose, res.belief
        if k < T - 1:
            wps = shift_waypoints(
                wps,
                groups,
                groups,
                min_travel=world.min_travel,
                max_travel=world.max_travel,
                size=world.size,
                generator=gen,
            )
    return total, {
        "capped_legs": capped,
        "actions": torch.stack(acts),
        "penalty": penalty,
        "final": uncertainty(belief, metric),
    }


class ZerothOrder(NamedTuple):
    """One zeroth-order gradient estimate (:func:`zeroth_order_gradient`).

    Attributes:
        features: ``(B, 2T)`` features of the states at the trained leg (the actor's input).
        gradient: ``(B, 3)`` estimated gradient of the return of legs ``k..T`` with respect to the
            action in box widths, ``u = (a - low) / (high - low)``.
        returns: ``(B, P, 2)`` returns of the ``+`` and ``-`` copies of every pair.
        capped_legs: legs stopped by the step cap, over all copies.
        penalty: ``(B,)`` mean corridor penalty over the copies.
    """

    features: Tensor
    gradient: Tensor
    returns: Tensor
    capped_legs: int
    penalty: Tensor


def zeroth_order_gradient(
    sim: Simulator,
    actors: Sequence[Callable[[Tensor], Tensor]],
    states: StartStates,
    leg: int,
    *,
    sigma: float,
    pairs: int,
    noise_seed: int,
    world: WorldSettings,
    low: Tensor,
    high: Tensor,
    shaping: str = "difference",
    mix: float = 1.0,
    metric: str = "trace",
    corridor: tuple[float | None, float, float | None] = (None, 0.0, None),
) -> ZerothOrder:
    """The antithetic zeroth-order estimate of d(return of legs ``leg..T``)/d(leg ``leg``'s action).

    Legs ``1..leg-1`` are driven by ``actors`` (each state its own noise, as :func:`episode_return`
    draws it for the same ``noise_seed``); at leg ``leg`` the action ``a = actors[leg - 1](x)`` becomes
    ``2 pairs`` copies ``clip(a +- sigma (high - low) eps_p)``; the copies of one state share every noise
    draw and every new waypoint of legs ``leg..T`` (common random numbers), so a pair's difference is
    the effect of its perturbation alone. A gated step (:class:`~torchslam.policy.gated.GatedStep`) is
    not perturbed where its reference decides: those states' copies are one action, their estimate 0.
    Nothing here carries a graph.

    Args:
        sim: the simulator (the unmodified one: the estimate sees its jumps).
        actors: ``T`` callables ``(B, 2T) -> (B, 3)``.
        states: ``B`` start states with ``T`` waypoints.
        leg: the 1-based leg whose action is perturbed.
        sigma: smoothing scale in box widths; pairs: ``P``.
        noise_seed: the streams: legs before ``leg`` ``(noise_seed, "leg", j)`` (and ``"waypoints"``),
            the copies' legs ``(noise_seed, "zo-leg", j)`` and ``(noise_seed, "zo-waypoints", j)``, the
            perturbations ``(noise_seed, "zo-eps")``.
        low, high: ``(3,)`` the action box.
        shaping: ``"difference"`` (the estimator of the module docstring), ``"sign"``, or ``"mixed"``:
            ``sign(d) + mix * d / mean|d|`` of each pair's difference ``d`` (the mean over the batch's pairs
            that no gate holds), the sign's count of the typical pair plus the difference's weight of a
            heavy-tailed one (``mix = 0`` is ``"sign"``; large ``mix`` the difference, rescaled).
        mix: ``kappa >= 0`` of ``"mixed"``.

    Returns:
        :class:`ZerothOrder`.
    """
    B, T = states.true_pose.shape[0], len(actors)
    if not 1 <= leg <= T:
        raise ValueError(f"leg: must be in 1..{T}, got {leg}")
    if shaping not in SHAPINGS:
        raise ValueError(f"shaping: must be one of {list(SHAPINGS)}, got {shaping!r}")
    dev, dt = states.true_pose.device, states.true_pose.dtype
    low, high = low.to(device=dev, dtype=dt), high.to(device=dev, dtype=dt)
    width, P = high - low, pairs
    with torch.no_grad():
        at = advance(sim, actors, states, leg - 1, noise_seed=noise_seed, world=world)
        feats = waypoint_features(at.belief.pose, at.waypoints)
        base = actors[leg - 1](feats)
        g = torch.Generator().manual_seed(derive_seed(noise_seed, "zo-eps"))
        eps = torch.randn(B, P, 3, generator=g, dtype=torch.float64).to(device=dev, dtype=dt)
        u = torch.stack((eps, -eps), 2) * sigma  # (B, P, 2, 3): copy (p, s) of state i -> column 2 p + s
        first = (base[:, None, None] + u * width).clamp(low, high).reshape(B, 2 * P, 3)
        fallback = getattr(actors[leg - 1], "fallback", None)
        keep = None if fallback is None else fallback(feats)  # a gated step's reference rows stay put
        if keep is not None:
            first = torch.where(keep[:, None, None], base[:, None], first)
        ret, penalty, capped = continuation_returns(
            sim, actors, at, leg, first, noise_seed=noise_seed, world=world, metric=metric, corridor=corridor
        )
        R = ret.reshape(B, P, 2)
        d = R[..., 0] - R[..., 1]
        if keep is not None:  # one action in every copy: 0 by construction, not by equal rounding of copies
            d = torch.where(keep[:, None], torch.zeros_like(d), d)
        if shaping == "sign":
            d = torch.sign(d)
        elif shaping == "mixed":
            free = d if keep is None else d[~keep]
            scale = free.abs().mean() if free.numel() else d.new_zeros(())
            d = torch.sign(d) + (mix * d / scale if scale > 0 else 0.0)
        grad = (d[..., None] * eps).mean(1) / (2 * sigma)
    return ZerothOrder(feats, grad, R, capped, penalty.mean(1))
