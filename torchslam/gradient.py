"""A neural spline policy trained by backpropagating the simulated return through the simulator.

PSDP (:mod:`torchslam.psdp`) values a fixed set of sampled actions and classifies; here each step's
policy ``pi_t`` is a :class:`~torchslam.policy.actor.SplineActor` (features of the next ``T`` waypoints
-> the three continuous spline parameters inside the action box), and all ``T`` actors are trained
jointly by gradient ascent on the expected ``T``-leg return

.. math::

    J(\\theta) = \\mathbb{E}_{s_1 \\sim \\mu,\\ \\varepsilon}\\Big[\\sum_{k=1}^{T} r_k\\Big]
             = \\mathbb{E}\\big[u_1 - u_{T+1} - \\textstyle\\sum_k c_k\\big],

``u`` the pose-covariance trace (or determinant), ``c_k`` the smooth corridor penalty of leg ``k``
(:func:`torchslam.mdp.corridor_penalty`, off by default). One iteration:

1. sample ``batch`` start states from PSDP's proposal distribution (seeded by ``(seed, "grad", i)``);
2. draw the noise of every control step and the new waypoints from streams keyed by ``(seed, "grad-noise",
   i, leg)``: the realised standard normals are fixed for this batch (reparameterisation: the noise is an
   input, the dynamics a differentiable function of the actions), fresh at the next iteration;
3. drive the ``T`` legs with the actors in the *training simulator* (the simulator with the turn-rate
   saturation smoothed, ``smooth_saturation``); the return of every state is a differentiable function
   of the actors' parameters through the spline, the tracker, the motion model and the EKF;
4. ``loss = -mean(return)``; backpropagate, clip the global gradient norm (``grad_clip``), Adam step
   with a linear warm-up and cosine decay of the learning rate.

Every ``validate_every`` iterations the actors are scored on fixed validation states of the *training*
seed (``(seed, "grad-validation")``) in the *unmodified* simulator (clamped saturation, no gradient);
with ``keep_best`` the saved policy is the best one on that score. Truncation (``truncate = k > 0``)
detaches the pose and the belief every ``k`` legs: leg ``j``'s action then only sees the rewards up to
the end of its window (SHAC's short horizons, without its critic). What is and is not differentiable,
and why these choices: ``docs/differentiable.md``.

**The zeroth-order estimator** (``estimator="zeroth_order"``). The pathwise gradient of a ``T``-leg
return does not see its jumps (a landmark coming into range, a leg ending one control step later), and
on four legs following it *lowers* the return of the unmodified simulator (docs/differentiable.md).
Suh et al. (ICML 2022, "Do differentiable simulators give better policy gradients?") show that the
zeroth-order (randomised-smoothing) gradient is unbiased for such objectives. Iteration ``i`` trains the
actor of one leg ``k`` (cycling through ``train_legs``, as PSDP trains one step at a time with the
others fixed): the current actors drive legs ``1..k-1`` of ``batch`` states; at leg ``k`` the actor's
action ``a`` (as ``u = (a - low) / (high - low)``, box widths) is perturbed by ``pairs`` antithetic pairs
``u +- sigma eps`` (``eps ~ N(0, I)``, clipped to the box), the *unmodified* simulator drives legs
``k..T`` of every copy (legs after ``k`` by the current actors), all copies of a state on the same noise
and new waypoints (common random numbers), and

.. math::

    \\hat g_u = \\frac{1}{2 \\sigma P} \\sum_{p=1}^{P} \\big(R(u + \\sigma\\varepsilon_p)
              - R(u - \\sigma\\varepsilon_p)\\big)\\, \\varepsilon_p

(``R`` the return of legs ``k..T``; ``shaping="sign"`` replaces the difference by its sign: a rank
shaping that bounds the heavy-tailed differences). The surrogate ``-mean(g_u . u(theta))`` then carries
``g_u`` into the actor's parameters by one backward pass through the actor alone; clipping, Adam and the
schedule are the pathwise estimator's. ``truncate`` and ``smooth_saturation`` do not apply (no gradient
flows through the simulator).

Cost: ``iterations x batch x T`` simulated legs, plus ``validation_states x T`` per validation (the
zeroth-order estimator: ``batch x (k - 1 + 2 pairs (T - k + 1))`` legs at an iteration of leg ``k``).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import torch
from torch import Tensor

from .actor_rollouts import advance, continuation_returns
from .mdp import (
    METRICS,
    StartStates,
    corridor_penalty,
    sample_start_states,
    shift_waypoints,
    uncertainty,
    waypoint_features,
)
from .noise import GroupedNoise, derive_seed
from .policy import Policy, SplineActor
from .rollout import Simulator
from .spline import ActionRanges
from .types import Belief
from .world import WorldSettings

ESTIMATORS = ("pathwise", "zeroth_order")
SHAPINGS = ("difference", "sign")


@dataclass(frozen=True)
class GradientSettings:
    """Everything the gradient learner needs besides the simulator (plain values)."""

    horizon: int = 1  # [-] T, legs of the return (and actors pi_1..pi_T)
    iterations: int = 300  # [-] Adam steps
    batch: int = 256  # [-] start states per iteration
    lr: float = 3e-3  # peak learning rate
    lr_final: float = 0.1  # [-] learning rate at the end, as a fraction of lr (cosine decay)
    warmup_iterations: int = 10  # [-] linear warm-up of the learning rate
    grad_clip: float = 1.0  # largest global gradient norm; 0 disables clipping
    truncate: int = 0  # [legs] backpropagation window; 0: the whole T-leg return
    smooth_saturation: bool = True  # tanh turn-rate saturation in the training pass (docs/differentiable.md)
    hidden: tuple[int, ...] = (64, 64)  # actor hidden layers
    validation_states: int = 128  # [-] fixed states of the training seed, scored in the unmodified simulator
    validate_every: int = 10  # [iterations]; 0 disables validation (and keep_best)
    keep_best: bool = True  # the saved actors are the best validated ones
    metric: str = "trace"
    corridor_width: float | None = None  # [m] corridor around the start-goal line; None: off
    corridor_penalty: float = 100.0  # [reward units] P of leaving the corridor
    corridor_softness: float = 0.02  # [m] tau of the smooth penalty used by the gradient
    estimator: str = "pathwise"  # "pathwise" (backpropagation) or "zeroth_order" (module docstring)
    zo_sigma: float = 0.1  # [box widths] smoothing scale of the zeroth-order estimator
    zo_pairs: int = 4  # [-] antithetic perturbation pairs per state
    zo_shaping: str = "difference"  # "difference" or "sign" of each pair's returns
    train_legs: tuple[int, ...] | None = None  # 1-based legs whose actors are trained; None: all
    world: WorldSettings = WorldSettings()
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("horizon", "iterations", "batch"):
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= 1):
                raise ValueError(f"{name}: must be an integer >= 1, got {v!r}")
        for name in ("warmup_iterations", "truncate", "validate_every", "validation_states"):
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= 0):
                raise ValueError(f"{name}: must be an integer >= 0, got {v!r}")
        if not (math.isfinite(self.lr) and self.lr > 0):
            raise ValueError(f"lr: must be finite and > 0, got {self.lr}")
        if not 0.0 <= self.lr_final <= 1.0:
            raise ValueError(f"lr_final: must be in [0, 1], got {self.lr_final}")
        if not (math.isfinite(self.grad_clip) and self.grad_clip >= 0):
            raise ValueError(f"grad_clip: must be finite and >= 0, got {self.grad_clip}")
        if self.metric not in METRICS:
            raise ValueError(f"metric: must be 'trace' or 'det', got {self.metric!r}")
        if self.corridor_width is not None and not self.corridor_width > 0:
            raise ValueError(f"corridor_width: must be > 0 (or null: no corridor), got {self.corridor_width}")
        if not (math.isfinite(self.corridor_penalty) and self.corridor_penalty >= 0):
            raise ValueError(f"corridor_penalty: must be finite and >= 0, got {self.corridor_penalty}")
        if not (math.isfinite(self.corridor_softness) and self.corridor_softness > 0):
            raise ValueError(f"corridor_softness: must be finite and > 0, got {self.corridor_softness}")
        if self.validate_every > 0 and self.validation_states < 1:
            raise ValueError("validation_states: must be >= 1 when validate_every > 0, got 0")
        if not self.hidden or any(int(h) < 1 for h in self.hidden):
            raise ValueError(f"hidden: need at least one layer width >= 1, got {list(self.hidden)}")
        if self.estimator not in ESTIMATORS:
            raise ValueError(f"estimator: must be one of {list(ESTIMATORS)}, got {self.estimator!r}")
        if not (math.isfinite(self.zo_sigma) and 0 < self.zo_sigma <= 1):
            raise ValueError(f"zo_sigma: must be in (0, 1] box widths, got {self.zo_sigma}")
        if not (
            isinstance(self.zo_pairs, int) and not isinstance(self.zo_pairs, bool) and self.zo_pairs >= 1
        ):
            raise ValueError(f"zo_pairs: must be an integer >= 1, got {self.zo_pairs!r}")
        if self.zo_shaping not in SHAPINGS:
            raise ValueError(f"zo_shaping: must be one of {list(SHAPINGS)}, got {self.zo_shaping!r}")
        if self.estimator == "pathwise":
            for f in dataclasses.fields(self):
                if f.name.startswith("zo_") and getattr(self, f.name) != f.default:
                    raise ValueError(
                        f"{f.name}: applies to estimator=zeroth_order only (the estimator is pathwise), "
                        f"got {getattr(self, f.name)!r}"
                    )
        if self.estimator == "zeroth_order" and self.truncate:
            raise ValueError(
                f"truncate: applies to the pathwise estimator only (no gradient flows through the "
                f"simulator with estimator=zeroth_order), got {self.truncate}"
            )
        if self.train_legs is not None:
            legs = list(self.train_legs)
            if (
                not legs
                or len(set(legs)) != len(legs)
                or not all(
                    isinstance(k, int) and not isinstance(k, bool) and 1 <= k <= self.horizon for k in legs
                )
            ):
                raise ValueError(
                    f"train_legs: must be distinct legs in 1..{self.horizon} (horizon), got {legs}"
                )

    @property
    def trained_legs(self) -> tuple[int, ...]:
        """The 1-based legs whose actors are trained, in the order the zeroth-order estimator cycles."""
        return tuple(range(1, self.horizon + 1)) if self.train_legs is None else tuple(self.train_legs)

    def zo_leg(self, i: int) -> int:
        """The (1-based) leg trained at iteration ``i`` by the zeroth-order estimator."""
        legs = self.trained_legs
        return legs[i % len(legs)]

    def learning_rate(self, i: int) -> float:
        """The learning rate of (0-based) iteration ``i``: linear warm-up, then cosine to ``lr * lr_final``."""
        if i < self.warmup_iterations:
            return self.lr * (i + 1) / self.warmup_iterations
        span = max(1, self.iterations - self.warmup_iterations - 1)
        frac = min(1.0, (i - self.warmup_iterations) / span)
        return self.lr * (self.lr_final + (1 - self.lr_final) * 0.5 * (1 + math.cos(math.pi * frac)))

    def legs_of_iteration(self, i: int) -> int:
        """Legs simulated by iteration ``i`` (its validation not counted)."""
        if self.estimator == "pathwise":
            return self.batch * self.horizon
        k = self.zo_leg(i)
        return self.batch * (k - 1 + 2 * self.zo_pairs * (self.horizon - k + 1))

    def simulated_legs(self, iterations: int | None = None) -> int:
        """Legs simulated by ``iterations`` (default all) iterations and their validations."""
        n = self.iterations if iterations is None else iterations
        ve = self.validate_every  # the initial actors, every ve-th iteration and the last one
        validations = 0 if ve == 0 else 1 + n // ve + int(n == self.iterations and n % ve != 0)
        if self.estimator == "pathwise":
            train = n * self.batch * self.horizon
        else:
            train = sum(self.legs_of_iteration(i) for i in range(n))
        return train + validations * self.validation_states * self.horizon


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
) -> tuple[Tensor, dict[str, Any]]:
    """The ``T = len(actors)``-leg return of every state, differentiable in the actors' outputs.

    Args:
        sim: the simulator (the training one, or the unmodified one for scoring).
        actors: ``T`` callables ``(B, 2T) features -> (B, 3) actions``; leg ``k`` uses ``actors[k]``.
        states: ``B`` start states with ``T`` waypoints (after every leg the list shifts and a new
            waypoint is drawn, as in PSDP).
        noise_seed: leg ``k`` draws its noise from ``GroupedNoise.independent(B, (noise_seed, "leg", k))``
            and its new waypoint from ``(noise_seed, "waypoints", k)``: fixed for given states and seed.
        truncate: detach pose and belief every ``truncate`` legs (0: never).
        corridor: ``(width, penalty, softness)`` of :func:`torchslam.mdp.corridor_penalty` (``softness``
            ``None``: the exact step, as PSDP values it).

    Returns:
        ``((B,) return, info)``; ``info`` holds ``capped_legs`` (legs stopped by the step cap),
        ``actions`` (``(T, B, 3)``, detached) and ``penalty`` (``(B,)``, detached).
    """
    B, T = states.true_pose.shape[0], len(actors)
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
        action = actors[k](waypoint_features(belief.pose, wps))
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
        total = total + (u0 - uncertainty(res.belief, metric)) - c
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
    return total, {"capped_legs": capped, "actions": torch.stack(acts), "penalty": penalty}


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
    metric: str = "trace",
    corridor: tuple[float | None, float, float | None] = (None, 0.0, None),
) -> ZerothOrder:
    """The antithetic zeroth-order estimate of d(return of legs ``leg..T``)/d(leg ``leg``'s action).

    Legs ``1..leg-1`` are driven by ``actors`` (each state its own noise, as :func:`episode_return`
    draws it for the same ``noise_seed``); at leg ``leg`` the action ``a = actors[leg - 1](x)`` becomes
    ``2 pairs`` copies ``clip(a +- sigma (high - low) eps_p)``; the copies of one state share every noise
    draw and every new waypoint of legs ``leg..T`` (common random numbers), so a pair's difference is
    the effect of its perturbation alone. Nothing here carries a graph.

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
        shaping: ``"difference"`` (the estimator of the module docstring) or ``"sign"``.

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
        ret, penalty, capped = continuation_returns(
            sim, actors, at, leg, first, noise_seed=noise_seed, world=world, metric=metric, corridor=corridor
        )
        R = ret.reshape(B, P, 2)
        d = R[..., 0] - R[..., 1]
        if shaping == "sign":
            d = torch.sign(d)
        grad = (d[..., None] * eps).mean(1) / (2 * sigma)
    return ZerothOrder(feats, grad, R, capped, penalty.mean(1))


class TrainerState(NamedTuple):
    """What a resumed run continues from: the iteration reached, the actors' and Adam's state, the best
    validation score and the actors that reached it (``None`` before the first validation)."""

    iteration: int
    actors: list[dict[str, Tensor]]
    optimizer: dict[str, Any]
    best_value: float
    best_actors: list[dict[str, Tensor]] | None


def state_arrays(state: TrainerState) -> dict[str, np.ndarray]:
    """A :class:`TrainerState` as plain named arrays (for a ``.npz``; nothing pickled)."""
    out: dict[str, np.ndarray] = {
        "iteration": np.array([state.iteration]),
        "best_value": np.array([state.best_value]),
    }
    for t, sd in enumerate(state.actors):
        out.update({f"actor{t}.{k}": v.detach().double().cpu().numpy() for k, v in sd.items()})
    for t, sd in enumerate(state.best_actors or []):
        out.update({f"best{t}.{k}": v.detach().double().cpu().numpy() for k, v in sd.items()})
    for i, st in state.optimizer["state"].items():
        out.update({f"adam{i}.{k}": torch.as_tensor(v).double().cpu().numpy() for k, v in st.items()})
    return out


def state_from_arrays(arrays: dict[str, np.ndarray], horizon: int) -> TrainerState:
    """The inverse of :func:`state_arrays` (the optimizer's ``param_groups`` are rebuilt by the trainer)."""

    def group(prefix: str) -> list[dict[str, Tensor]]:
        return [
            {
                k[len(f"{prefix}{t}.") :]: torch.as_tensor(v)
                for k, v in arrays.items()
                if k.startswith(f"{prefix}{t}.")
            }
            for t in range(horizon)
        ]

    adam: dict[int, dict[str, Tensor]] = {}
    for k, v in arrays.items():
        if k.startswith("adam"):
            i, name = k[4:].split(".", 1)
            adam.setdefault(int(i), {})[name] = torch.as_tensor(v)
    best = group("best")
    return TrainerState(
        int(arrays["iteration"][0]),
        group("actor"),
        {"state": adam},
        float(arrays["best_value"][0]),
        best if best and all(best) else None,
    )


class GradientLearner:
    """Trains ``T`` :class:`~torchslam.policy.actor.SplineActor` s through the simulator (module docstring).

    Args:
        sim: the simulator; the policy is always scored in it, unmodified.
        settings: :class:`GradientSettings`.
        pose_cov: ``(3, 3)`` initial pose covariance of the start states.
        box: the action box (:class:`~torchslam.spline.ActionRanges`).
        dtype, device: of the simulation (the actors follow).
    """

    def __init__(
        self,
        sim: Simulator,
        settings: GradientSettings,
        *,
        pose_cov: Tensor,
        box: ActionRanges = ActionRanges(),
        dtype: torch.dtype = torch.float32,
        device: torch.device | str = "cpu",
    ) -> None:
        self.sim, self.settings, self.pose_cov, self.box = sim, settings, pose_cov, box
        self.train_sim = training_simulator(sim, settings.smooth_saturation)
        self.dtype, self.device = dtype, torch.device(device)
        s = settings
        self.corridor_train = (s.corridor_width, s.corridor_penalty, s.corridor_softness)
        self.corridor_exact = (s.corridor_width, s.corridor_penalty, None)

    # states ---------------------------------------------------------------------------------------------
    def states(self, n: int, key: tuple) -> StartStates:
        """``n`` start states with ``T`` waypoints from the stream keyed by ``key``."""
        s = self.settings
        g = torch.Generator().manual_seed(derive_seed(*key))
        st = sample_start_states(
            n, num_waypoints=s.horizon, world=s.world, pose_cov=self.pose_cov.double(), generator=g
        )
        return st.to(device=self.device, dtype=self.dtype)

    def make_actors(self, init: Sequence[SplineActor] | None = None) -> list[SplineActor]:
        """Fresh actors, features standardised by 4096 training-seed states.

        Without ``init`` every actor's output starts at the box centre. With ``init`` (the steps of a
        trained run, e.g. a one-step run: a warm start) actor ``t`` starts as ``init[min(t, len - 1)]``
        widened to this run's features (:meth:`SplineActor.widened`): the new actors then compute the
        ``init`` policy exactly, a one-step actor iterated over the ``T`` legs, and training starts there.
        """
        s, b = self.settings, self.box
        st = self.states(4096, (s.seed, "grad-scaling"))
        X = waypoint_features(st.belief.pose, st.waypoints).double().cpu()
        std = X.std(0)
        lo = torch.tensor([b.start_scale[0], b.arrival_angle[0], b.end_scale[0]], dtype=torch.float64)
        hi = torch.tensor([b.start_scale[1], b.arrival_angle[1], b.end_scale[1]], dtype=torch.float64)
        scale = torch.where(std > 0, std, torch.ones_like(std))
        if init is not None:
            if not init or not all(isinstance(a, SplineActor) for a in init):
                raise ValueError(
                    "init: need the steps of a gradient-trained run (SplineActor), got another policy"
                )
            for a in init:
                a_lo, a_hi = a.low.double().cpu(), a.high.double().cpu()
                if not (
                    torch.allclose(a_lo, lo, rtol=1e-6) and torch.allclose(a_hi, hi, rtol=1e-6)
                ):  # float32 files
                    raise ValueError(
                        f"init: its action box {a_lo.tolist()}..{a_hi.tolist()} is not this run's "
                        f"{lo.tolist()}..{hi.tolist()}"
                    )
                if a.in_dim > X.shape[1] or a.hidden != tuple(s.hidden):
                    raise ValueError(
                        f"init: an actor with {a.in_dim} features and hidden {list(a.hidden)} cannot start one "
                        f"with {X.shape[1]} features and hidden {list(s.hidden)}"
                    )
            return [
                init[min(t, len(init) - 1)]
                .widened(X.shape[1], X.mean(0), scale, seed=derive_seed(s.seed, "actor", t + 1))
                .to(device=self.device, dtype=self.dtype)
                for t in range(s.horizon)
            ]
        return [
            SplineActor(
                X.shape[1],
                lo,
                hi,
                hidden=s.hidden,
                feature_mean=X.mean(0),
                feature_scale=scale,
                seed=derive_seed(s.seed, "actor", t + 1),
            ).to(device=self.device, dtype=self.dtype)
            for t in range(s.horizon)
        ]

    # objective ------------------------------------------------------------------------------------------
    def objective(self, actors: Sequence[SplineActor], iteration: int) -> tuple[Tensor, dict[str, Any]]:
        """``(B,)`` training returns of iteration ``iteration`` (its states and noise), with a graph."""
        s = self.settings
        states = self.states(s.batch, (s.seed, "grad", iteration))
        return episode_return(
            self.train_sim,
            actors,
            states,
            noise_seed=derive_seed(s.seed, "grad-noise", iteration),
            world=s.world,
            metric=s.metric,
            truncate=s.truncate,
            corridor=self.corridor_train,
        )

    def zeroth_order(self, actors: Sequence[SplineActor], iteration: int) -> tuple[int, ZerothOrder]:
        """``(leg, estimate)`` of iteration ``iteration`` with the zeroth-order estimator (its states and
        noise are those :meth:`objective` would use)."""
        s = self.settings
        k = s.zo_leg(iteration)
        zo = zeroth_order_gradient(
            self.sim,
            actors,
            self.states(s.batch, (s.seed, "grad", iteration)),
            k,
            sigma=s.zo_sigma,
            pairs=s.zo_pairs,
            noise_seed=derive_seed(s.seed, "grad-noise", iteration),
            world=s.world,
            low=actors[k - 1].low,  # the action box, as the actor holds it
            high=actors[k - 1].high,
            shaping=s.zo_shaping,
            metric=s.metric,
            corridor=self.corridor_exact,
        )
        return k, zo

    def validate(self, actors: Sequence[SplineActor]) -> float:
        """Mean return on the fixed validation states of the training seed, in the unmodified simulator
        with the exact corridor penalty, without a graph."""
        s = self.settings
        with torch.no_grad():
            ret, _ = episode_return(
                self.sim,
                actors,
                self.states(s.validation_states, (s.seed, "grad-validation")),
                noise_seed=derive_seed(s.seed, "grad-validation-noise"),
                world=s.world,
                metric=s.metric,
                corridor=self.corridor_exact,
            )
        return float(ret.mean())

    # training -------------------------------------------------------------------------------------------
    def train(
        self,
        actors: list[SplineActor] | None = None,
        resume: TrainerState | None = None,
        on_iteration: Callable[[int, dict[str, float]], None] | None = None,
        on_checkpoint: Callable[[TrainerState, list[SplineActor]], None] | None = None,
        checkpoint_every: int = 25,
    ) -> tuple[Policy, TrainerState]:
        """Run the iterations left (all, or those after ``resume.iteration``).

        ``on_iteration(i, stats)`` after every iteration (``objective``, ``grad_norm`` before clipping,
        ``lr``, ``capped_legs``, ``seconds``, and ``validation`` when validated); ``on_checkpoint(state,
        saved_actors)`` every ``checkpoint_every`` iterations and at the end, ``saved_actors`` being the
        ones a policy file holds (the best validated with ``keep_best``).

        Returns:
            ``(policy, final state)``; the policy's steps are the saved actors.
        """
        s = self.settings
        actors = self.make_actors() if actors is None else actors
        trained = set(s.trained_legs)
        for t, a in enumerate(actors, start=1):  # the others stay as they start (fixed later steps)
            a.requires_grad_(t in trained)
        params = [p for t, a in enumerate(actors, start=1) if t in trained for p in a.parameters()]
        opt = torch.optim.Adam(params, lr=s.lr)
        best_value, best = -math.inf, None
        start = 0
        if resume is not None:
            for a, sd in zip(actors, resume.actors):
                a.load_state_dict({k: v.to(a.low.dtype) for k, v in sd.items()})
            if resume.optimizer["state"]:
                opt.load_state_dict(
                    {"state": resume.optimizer["state"], "param_groups": opt.state_dict()["param_groups"]}
                )
                for st in opt.state.values():  # moments in the parameters' dtype and device
                    for k, v in st.items():
                        if k != "step":
                            st[k] = v.to(device=self.device, dtype=self.dtype)
            best_value, start = resume.best_value, resume.iteration
            best = resume.best_actors

        def snapshot() -> list[dict[str, Tensor]]:
            return [{k: v.detach().clone() for k, v in a.state_dict().items()} for a in actors]

        def saved() -> list[SplineActor]:
            if not (s.keep_best and best is not None):
                return actors
            out = copy.deepcopy(actors)
            for a, sd in zip(out, best):
                a.load_state_dict({k: v.to(a.low.dtype) for k, v in sd.items()})
            return out

        def state(i: int) -> TrainerState:
            return TrainerState(i, snapshot(), opt.state_dict(), best_value, best)

        if start == 0 and s.validate_every > 0:  # the initial actors' score: what training must beat
            best_value, best = self.validate(actors), snapshot()
            if on_iteration is not None:
                on_iteration(-1, {"validation": best_value})
        for i in range(start, s.iterations):
            t0 = time.perf_counter()
            lr = s.learning_rate(i)
            for g in opt.param_groups:
                g["lr"] = lr
            extra: dict[str, float] = {}
            if s.estimator == "pathwise":
                ret, info = self.objective(actors, i)
                loss = -ret.mean()
            else:  # the surrogate whose gradient is J_theta(u)^T g_u (module docstring)
                k, zo = self.zeroth_order(actors, i)
                a = actors[k - 1]
                u = (a(zo.features) - a.low) / (a.high - a.low)
                loss = -(zo.gradient * u).sum(-1).mean()
                ret, info = zo.returns.mean((1, 2)), {"capped_legs": zo.capped_legs, "penalty": zo.penalty}
                extra = {"leg": float(k)}
            opt.zero_grad(set_to_none=True)
            loss.backward()
            norm = torch.nn.utils.clip_grad_norm_(params, s.grad_clip if s.grad_clip > 0 else math.inf)
            if not bool(torch.isfinite(norm)):
                raise FloatingPointError(f"gradient training: non-finite gradient at iteration {i}")
            opt.step()
            stats = {
                "objective": float(ret.detach().mean()),
                "grad_norm": float(norm),
                "lr": lr,
                "capped_legs": float(info["capped_legs"]),
                "penalty": float(info["penalty"].mean()),
                "seconds": time.perf_counter() - t0,
                **extra,
            }
            if s.validate_every > 0 and ((i + 1) % s.validate_every == 0 or i + 1 == s.iterations):
                v = self.validate(actors)
                stats["validation"] = v
                if v > best_value:
                    best_value, best = v, snapshot()
            if on_iteration is not None:
                on_iteration(i, stats)
            if on_checkpoint is not None and ((i + 1) % checkpoint_every == 0 or i + 1 == s.iterations):
                on_checkpoint(state(i + 1), saved())
        final = state(s.iterations)
        return Policy(saved(), torch.zeros(0, 3, dtype=self.dtype, device=self.device)), final
