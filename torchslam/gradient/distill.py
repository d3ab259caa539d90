"""A warm start distilled from a policy over an action set (PSDP's): the actors fitted to its decisions.

Before any gradient iteration, actor ``t`` (:class:`~torchslam.policy.actor.SplineActor`) is fitted by
least squares to the action ``a_t(x) = A[pi_t(x)]`` that step ``t`` of a trained policy (e.g. PSDP-SVM's,
``A`` its ``(A, 3)`` action set) chooses, in the actor's own normalised action coordinates
``u = (a - lo) / (hi - lo)`` (box widths, ``[0, 1]^3``):

.. math::

    \\min_\\theta \\frac{1}{3 n} \\sum_{i=1}^{n} \\big\\lVert \\sigma\\big(f_\\theta((x_i - m) / s)\\big)
        - u\\big(a_t(x_i)\\big) \\big\\rVert^2

(the actor's output is ``lo + (hi - lo) sigma(f_theta)``, so its ``sigma(f_theta)`` is its ``u``), on the
features ``x_i`` of ``n`` start states of the run's training seed (the stream ``(seed, "grad-distill")``,
``T`` waypoints each, the stream the gradient iterations draw from, under its own key; never an
evaluation seed), by full-batch Adam for ``steps`` steps with the learning rate decayed by a cosine from
``lr`` to ``lr / 10``. Every step ``t`` is fitted on the same states (their features of the next ``T``
waypoints; a step of the source that reads fewer, PSDP's ``features="remaining"``, reads its leading
ones): start states, not the states that ``t - 1`` legs of either policy reach, since visiting those
would cost simulated legs. No leg is simulated: the states are drawn and the source's decisions are a
function of their features (``simulated_legs = 0``).

The fit is measured on :data:`HOLDOUT_STATES` further states of the training seed (the stream
``(seed, "grad-distill-holdout")``): the RMS action error in box widths, over the states and the three
parameters, before (the fresh actor: the box centre everywhere) and after; what
:func:`distill_policy` returns records it, per step, for the run's manifest.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import torch
from torch import Tensor

from ..mdp import waypoint_features
from ..policy import Policy, SplineActor

if TYPE_CHECKING:
    from .learner import GradientLearner

__all__ = ["HOLDOUT_STATES", "DistillSettings", "action_error", "distill_policy"]

HOLDOUT_STATES = 2048  # [-] states of (seed, "grad-distill-holdout") that measure the fit


@dataclass(frozen=True)
class DistillSettings:
    """How the actors are fitted to the source policy (module docstring)."""

    states: int = 8192  # [-] n, training-seed start states (full batch)
    steps: int = 1000  # [-] Adam steps per actor
    lr: float = 0.01  # peak learning rate (cosine decay to lr / 10)

    def __post_init__(self) -> None:
        for name in ("states", "steps"):
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= 1):
                raise ValueError(f"distill_{name}: must be an integer >= 1, got {v!r}")
        if not (isinstance(self.lr, (int, float)) and math.isfinite(self.lr) and self.lr > 0):
            raise ValueError(f"distill_lr: must be finite and > 0, got {self.lr!r}")


def _targets(policy: Policy, t: int, pose: Tensor, waypoints: Tensor, actor: SplineActor) -> Tensor:
    """``(n, 3)`` the source's actions of step ``t`` in the actor's box widths (the actor's dtype)."""
    with torch.no_grad():
        a = policy.act(t, pose, waypoints).to(actor.low.dtype)
    return (a - actor.low) / (actor.high - actor.low)


def action_error(actor: SplineActor, features: Tensor, target: Tensor) -> float:
    """The RMS error ``(mean over (n, 3) of (u_actor - target)^2)^(1/2)`` in box widths of ``actor`` on
    ``features (n, F)`` against ``target (n, 3)`` (box widths)."""
    with torch.no_grad():
        u = (actor(features) - actor.low) / (actor.high - actor.low)
        return float(((u - target) ** 2).mean().sqrt())


def distill_policy(
    learner: GradientLearner, policy: Policy, settings: DistillSettings = DistillSettings()
) -> tuple[list[SplineActor], dict[str, Any]]:
    """Fresh actors of ``learner`` (:meth:`~torchslam.gradient.GradientLearner.make_actors`) fitted to
    the steps of ``policy`` (``T`` classifier steps over an action set, ``T`` the learner's horizon;
    module docstring).

    Returns:
        ``(actors, record)``: ``record`` holds the settings, ``holdout_states``, ``simulated_legs`` (0),
        ``seconds`` and per step (``"1"``..``"T"``) the RMS action error in box widths on the held-out
        states before and after (``holdout_before``, ``holdout_after``) and on the fitting states after
        (``train_after``).

    Raises:
        ValueError: a policy of another horizon or with continuous steps.
    """
    s = learner.settings
    T = s.horizon
    if policy.horizon != T:
        raise ValueError(f"policy: has {policy.horizon} steps, the run's horizon is {T}")
    if any(getattr(c, "continuous", False) for c in policy.classifiers):
        raise ValueError("policy: has continuous steps (a gradient run): distil a policy over an action set")
    t0 = time.perf_counter()
    actors = learner.make_actors()
    fit, held = (
        learner.states(settings.states, (s.seed, "grad-distill")),
        learner.states(HOLDOUT_STATES, (s.seed, "grad-distill-holdout")),
    )
    X, Xh = (waypoint_features(st.belief.pose, st.waypoints) for st in (fit, held))
    steps: dict[str, dict[str, float]] = {}
    for t, actor in enumerate(actors, start=1):
        y = _targets(policy, t, fit.belief.pose, fit.waypoints, actor)
        yh = _targets(policy, t, held.belief.pose, held.waypoints, actor)
        before = action_error(actor, Xh, yh)
        opt = torch.optim.Adam(actor.parameters(), lr=settings.lr)
        span = max(1, settings.steps - 1)
        for i in range(settings.steps):
            for g in opt.param_groups:
                g["lr"] = settings.lr * (0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * i / span)))
            u = (actor(X) - actor.low) / (actor.high - actor.low)
            loss = ((u - y) ** 2).mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        steps[str(t)] = {
            "holdout_before": before,
            "holdout_after": action_error(actor, Xh, yh),
            "train_after": action_error(actor, X, y),
        }
    for a in actors:
        a.requires_grad_(True)
        a.zero_grad(set_to_none=True)
    record = {
        "states": settings.states,
        "steps": settings.steps,
        "lr": settings.lr,
        "holdout_states": HOLDOUT_STATES,
        "simulated_legs": 0,
        "seconds": time.perf_counter() - t0,
        "action_rms_box_widths": steps,
    }
    return actors, record
