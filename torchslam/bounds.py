"""How often can any policy beat the hand controller on one leg? Nested upper bounds on the win rate.

The paper's Fig. 3b reports the fraction of one-leg trials in which the learned policy ends with a lower
pose-covariance trace than the hand controller ("nearly 98 %"). Whether a policy *can* reach a given
fraction depends on what it knows. For ``N`` start states and ``R`` independent draws per state (a
draw: the landmarks of the state and one noise stream, shared by all actions and the hand controller
of that draw: common random numbers), with action values ``V[i, r, a]`` and hand values ``H[i, r]``
(the drop in pose trace, higher is better), let

.. math::

    W_{ira} = [\\,V_{ira} > H_{ir}\\,] \\in \\{0, 1\\}.

The draws of every state are split in two halves: ``D_1`` (the first ``R // 2``) chooses, ``D_2`` (the
rest) scores, so no bound is inflated by choosing and scoring on the same draws. From the most to the
least informed policy:

1. **per-draw oracle**: ``mean_{i, r} max_a W_ira``, a policy that sees the whole draw (landmarks and
   noise); all draws are used, nothing is chosen.
2. **world-aware**: a policy that knows the state and where the landmarks are, but not the noise:
   ``a_i = argmax_a mean_{r in D_1} W_ira``, scored by ``mean_{i, r in D_2} W_{i r a_i}``. When every
   state has its own random landmarks (the paper's "randomly selected landmarks"), this is what a policy
   would reach if it were also shown the map.
3. **features only**: a policy of the state features ``x_i`` alone (the paper's: the waypoints'
   range and bearing in the robot frame), as good as a Nadaraya-Watson estimate of the win probability
   makes it: ``a_i = argmax_a sum_{j != i} w_ij mean_{r in D_1} W_jra`` with Gaussian weights ``w_ij``
   of bandwidth ``h`` on standardised features (:func:`torchslam.labels.smoothed_values`), scored on
   ``D_2`` of state ``i``; one row per ``h`` of the grid.
4. **one action for every state**: ``a = argmax_a mean_{i, r in D_1} W_ira``, scored on ``D_2``.

(1) >= (2) >= (3) >= (4) up to sampling noise. A learned policy (an SVM on the features) sits at or
below (3); the gaps say what the missing win rate depends on: (1) - (2) on the noise draw, which no
policy can know in advance, (2) - (3) on the landmarks, which the paper's state does not contain.

The states come from PSDP's proposal distribution (:meth:`torchslam.psdp.PSDP.start_states`), so
these bounds describe the same world a one-step policy is trained in. :func:`draw_values` also returns
the drop in the map trace over all ``n`` landmarks of the same rollouts (``map_values``, ``map_hand``);
:func:`win_bounds` on those gives the same four bounds for the map half of claim C2.

**The multi-step bound** (claim C6: the ``T``-step policy beats the iterated one-step policy). On states
with ``T`` waypoints, ``V[i, r, a]`` is the drop in pose uncertainty over all ``T`` legs when leg 1 takes
action ``a`` and legs ``2..T`` follow the *iterated one-step rule* ``rho``: a features-only one-step
policy (:class:`KernelRule`: the action with the best Nadaraya-Watson one-leg value at the next
waypoint's features), the policy C6 compares against. Every first action is therefore judged by its
effect on the later legs, and the later legs are the same for every row. ``rho`` is fitted on the
one-leg values ``V1[j, r, a]`` (leg 1 of the same draws) of the *other* fold of states (two folds), so a
state's own draws never enter the rule that drives it. Its first action ``a1_i = rho(x_i)`` makes
``C[i, r] = V[i, r, a1_i]`` the value of the iterated one-step policy over all ``T`` legs, and

.. math::

    W_{ira} = [\\,V_{ira} > C_{ir}\\,] + \\tfrac12\\,[\\,V_{ira} = C_{ir}\\,]

is the win of first action ``a`` over it, ties counted as half. The rows of :func:`multistep_bounds`,
each scored on ``D_2`` (after choosing on ``D_1`` where it chooses): the per-draw oracle, world-aware,
the **look-ahead** policy (kernel-smoothed ``W`` over the features of all ``T`` waypoints, ``2T``
numbers, leave-one-out, its bandwidth chosen on ``D_1``), the iterated one-step choice itself (0.5 by
construction) and one action for every state. Since legs ``2..T`` are ``rho`` in every row, this bounds
what look-ahead at leg 1 alone can buy; a true ``T``-step policy may also change legs ``2..T - 1``.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor

from .actor_rollouts import continuation_returns
from .labels import BANDWIDTH_GRID, choose_bandwidth, smoothed_values
from .mdp import StartStates, uncertainty, waypoint_features
from .noise import derive_seed
from .policy import Policy
from .policy.base import feature_scaling
from .psdp import PSDP, PSDPSettings
from .rollout import Simulator
from .world import WorldSettings


class DrawValues(NamedTuple):
    """Values of every action and of the hand controller in ``R`` draws of ``N`` states.

    Attributes:
        values: ``(N, R, A)`` drop in pose trace of action ``a`` in draw ``r`` of state ``i``.
        hand: ``(N, R)`` the same for the hand controller (same draws).
        features: ``(N, F)`` the policy features of the states (:func:`torchslam.mdp.waypoint_features`).
        capped_legs: legs stopped by the controller's step cap (reported, never hidden).
        map_values: ``(N, R, A)`` drop in the map trace over all ``n`` landmarks (an unseen landmark
            counts with the world's prior, :func:`torchslam.map_metrics.map_trace`), same rollouts.
        map_hand: ``(N, R)`` the same for the hand controller.
    """

    values: np.ndarray
    hand: np.ndarray
    features: np.ndarray
    capped_legs: int
    map_values: np.ndarray
    map_hand: np.ndarray


def draw_values(learner: PSDP, states: StartStates, draws: int, *, seed: int) -> DrawValues:
    """Run every action and the hand controller for one leg in ``draws`` draws of each state.

    Args:
        learner: a :class:`~torchslam.psdp.PSDP` of horizon 1 (its simulator, action set and settings).
        states: ``N`` start states (e.g. ``learner.start_states(1)``).
        draws: ``R >= 2`` draws per state; the actions and the hand controller of one draw share it.
        seed: seed of the noise streams (keyed as ``(seed, "bounds", chunk)``).

    Returns:
        :class:`DrawValues`.
    """
    if learner.settings.horizon != 1:
        raise ValueError(f"horizon: the bounds are for one-step policies, got {learner.settings.horizon}")
    if draws < 2:
        raise ValueError(f"draws: must be >= 2 (one half chooses, the other scores), got {draws}")
    d = learner.value_draws(1, states, [], draws, key=(seed, "bounds"))

    def np_(x: Tensor) -> np.ndarray:
        return x.double().cpu().numpy()

    feats = np_(waypoint_features(states.belief.pose, states.waypoints))
    return DrawValues(np_(d.values), np_(d.hand), feats, d.capped_legs, np_(d.map_values), np_(d.map_hand))


def win_bounds(
    values: np.ndarray,
    hand: np.ndarray,
    features: np.ndarray,
    grid: tuple[float, ...] = BANDWIDTH_GRID,
) -> dict:
    """The bounds (1)-(4) of the module docstring.

    Args:
        values: ``(N, R, A)``; hand: ``(N, R)``; features: ``(N, F)``.
        grid: bandwidths ``h`` of bound (3), in standardised feature units.

    Returns:
        ``{"per_draw_oracle", "world_aware", "features_only" (best over the grid), "features_only_by_h"
        ({h: fraction}), "one_action", "hand_ties"}``, every value a fraction of (state, draw) pairs.
    """
    values, hand = np.asarray(values, np.float64), np.asarray(hand, np.float64)
    if values.ndim != 3 or hand.shape != values.shape[:2] or len(features) != len(values):
        raise ValueError(
            f"values, hand, features: want (N, R, A), (N, R), (N, F), got {values.shape}, {hand.shape}, "
            f"{np.shape(features)}"
        )
    N, R, _ = values.shape
    if R < 2:
        raise ValueError(f"values: need R >= 2 draws per state, got {R}")
    W = values > hand[:, :, None]  # (N, R, A)
    choose, score = W[:, : R // 2].mean(1), W[:, R // 2 :].mean(1)  # (N, A) each
    rows = np.arange(N)
    out = {
        "states": N,
        "draws": R,
        "per_draw_oracle": float(W.any(2).mean()),
        "world_aware": float(score[rows, choose.argmax(1)].mean()),
        "one_action": float(score[:, choose.mean(0).argmax()].mean()),
        "hand_ties": float((values == hand[:, :, None]).mean()),
    }
    by_h = {}
    if N > 1:
        for h in grid:
            a = smoothed_values(features, choose, h, leave_one_out=True).argmax(1)
            by_h[float(h)] = float(score[rows, a].mean())
    out["features_only_by_h"] = by_h
    out["features_only"] = max(by_h.values()) if by_h else float("nan")
    return out


# the multi-step bound ------------------------------------------------------------------------------------
class KernelRule:
    """A features-only one-step rule: the action with the best Nadaraya-Watson value at features ``x``.

    .. math::

        \\rho(x) = \\arg\\max_a \\frac{\\sum_j w_j(x)\\, \\bar V_{ja}}{\\sum_j w_j(x)}, \\qquad
        w_j(x) = \\exp\\Big(-\\frac{\\lVert z(x) - z_j \\rVert^2}{2 h^2}\\Big),

    ``z`` standardised with the training states' mean and std (as :func:`torchslam.labels.smoothed_values`,
    whose argmax it reproduces at the training states). Only the first ``f`` columns of a feature row are
    read (``f`` that of the training features: for a one-step rule, the next waypoint's range and
    bearing), so PSDP's rollouts can follow it with their full ``(B, 2K)`` features.

    Args:
        X: ``(n, f)`` training features; values: ``(n, A)`` their action values.
        bandwidth: ``h > 0`` [standardised units], or ``None`` for the leave-one-out choice of
            :func:`torchslam.labels.choose_bandwidth` (``1.0`` when there is a single state).

    Example:
        >>> rule = KernelRule(np.array([[0.0], [1.0]]), np.array([[1.0, 0.0], [0.0, 1.0]]), 0.1)
        >>> rule.predict(np.array([[0.1], [0.9]])).tolist()
        [0, 1]
    """

    kind = "kernel_rule"

    def __init__(self, X: np.ndarray, values: np.ndarray, bandwidth: float | None = None) -> None:
        X, values = np.asarray(X, np.float64), np.asarray(values, np.float64)
        if X.ndim != 2 or values.ndim != 2 or len(X) != len(values) or len(X) == 0:
            raise ValueError(f"X, values: want (n, f), (n, A) with n >= 1, got {X.shape}, {values.shape}")
        if bandwidth is None:
            bandwidth = choose_bandwidth(X, values)[0] if len(X) >= 2 else 1.0
        if not bandwidth > 0:
            raise ValueError(f"bandwidth: must be > 0, got {bandwidth}")
        self.bandwidth = float(bandwidth)
        mean, scale = feature_scaling(X)
        self.dim = X.shape[1]
        self.mean, self.scale = torch.from_numpy(mean), torch.from_numpy(scale)
        self.Z = torch.from_numpy((X - mean) / scale)
        self.values = torch.from_numpy(values)

    def predict_torch(self, X: Tensor) -> Tensor:
        """``(B,)`` long labels for ``(B, >= f)`` features (float64 internally, on ``X``'s device)."""
        dev = X.device
        Z = (X[:, : self.dim].double() - self.mean.to(dev)) / self.scale.to(dev)
        d2 = torch.cdist(Z, self.Z.to(dev)).square()  # (B, n)
        logw = -d2 / (2.0 * self.bandwidth**2)
        w = (logw - logw.amax(1, keepdim=True)).exp()  # every row keeps its nearest state at weight 1
        return (w @ self.values.to(dev)).argmax(1)

    def predict(self, X: np.ndarray) -> np.ndarray:
        """``(n,)`` int64 labels for ``(n, >= f)`` features."""
        return self.predict_torch(torch.as_tensor(np.asarray(X, np.float64))).numpy()


class MultiStepValues(NamedTuple):
    """Values of every first action over ``T`` legs in ``R`` draws of ``N`` states (module docstring).

    Attributes:
        values: ``(N, R, A)`` drop in pose uncertainty over all ``T`` legs: action ``a`` at leg 1, then
            the iterated one-step rule of the state's fold.
        one_leg: ``(N, R, A)`` the drop over leg 1 alone, in the same draws (what the rules are fitted on).
        first: ``(N,)`` the iterated one-step rule's first action ``a1_i``.
        features: ``(N, 2T)`` the features of all ``T`` waypoints (:func:`torchslam.mdp.waypoint_features`).
        start: ``(N,)`` pose uncertainty ``u_1`` of the start states (final = ``start - values``).
        folds: ``(N,)`` fold of each state (its rule is fitted on the other fold).
        bandwidths: ``(2,)`` bandwidth of the rule that drives each fold.
        capped_legs: legs stopped by the controller's step cap (reported, never hidden).
    """

    values: np.ndarray
    one_leg: np.ndarray
    first: np.ndarray
    features: np.ndarray
    start: np.ndarray
    folds: np.ndarray
    bandwidths: np.ndarray
    capped_legs: int


def _with_horizon(learner: PSDP, horizon: int) -> PSDP:
    """The same learner (simulator, actions, settings) with another horizon."""
    return _with_settings(learner, dataclasses.replace(learner.settings, horizon=horizon))


def _with_settings(learner: PSDP, settings: PSDPSettings) -> PSDP:
    """The same learner (simulator, actions, classifiers) with other settings."""
    return PSDP(
        learner.sim,
        learner.actions,
        settings,
        pose_cov=learner.pose_cov,
        make_classifier=learner.make_classifier,
        dtype=learner.dtype,
        device=learner.device,
    )


def multistep_draw_values(learner: PSDP, states: StartStates, draws: int, *, seed: int) -> MultiStepValues:
    """Run every first action, then the iterated one-step rule, for ``T`` legs in ``draws`` draws.

    1. one leg of every action in every draw of every state (:meth:`~torchslam.psdp.PSDP.value_draws`
       of a horizon-1 learner), fold ``f`` keyed ``(seed, "bounds", T, f)``;
    2. fold ``f``'s rule (:func:`one_step_rules`): a :class:`KernelRule` on the next waypoint's
       features and the mean one-leg values (all draws) of the other fold's states;
    3. ``T`` legs of every action and draw (the same keys, so leg 1 repeats the draws of 1. exactly),
       legs ``2..T`` following the fold's rule.

    Args:
        learner: a :class:`~torchslam.psdp.PSDP` of horizon ``T >= 1`` (simulator, actions, settings).
        states: ``N >= 2`` start states with ``T`` waypoints (e.g. ``learner.start_states(1)``).
        draws: ``R >= 2`` draws per state; the actions of one draw share it.
        seed: seed of the noise streams.

    Returns:
        :class:`MultiStepValues`.
    """
    T = learner.settings.horizon
    n = states.true_pose.shape[0]
    if draws < 2:
        raise ValueError(f"draws: must be >= 2 (one half chooses, the other scores), got {draws}")
    if n < 2:
        raise ValueError(f"states: need >= 2 (two folds), got {n}")
    if states.waypoints.shape[1] != T:
        raise ValueError(f"states: want {T} waypoints (the horizon), got {states.waypoints.shape[1]}")
    folds = np.arange(n) % 2
    idx = [torch.from_numpy(np.flatnonzero(folds == f)).to(learner.device) for f in (0, 1)]
    feats = waypoint_features(states.belief.pose, states.waypoints).double().cpu().numpy()
    one = _with_horizon(learner, 1)
    A = learner.actions.shape[0]
    one_leg, values = np.zeros((n, draws, A)), np.zeros((n, draws, A))
    capped = 0
    for f in (0, 1):  # 1. one leg
        d = one.value_draws(1, states.index(idx[f]), [], draws, key=(seed, "bounds", T, f))
        one_leg[idx[f].cpu().numpy()] = d.values.double().cpu().numpy()
        capped += d.capped_legs
    rules = one_step_rules(feats, one_leg, folds)  # 2.
    first = np.zeros(n, dtype=np.int64)
    for f, rule in enumerate(rules):  # 3. T legs, the rule on legs 2..T
        own = np.flatnonzero(folds == f)
        first[own] = rule.predict(feats[own])
        d = learner.value_draws(1, states.index(idx[f]), [rule] * (T - 1), draws, key=(seed, "bounds", T, f))
        values[own] = d.values.double().cpu().numpy()
        capped += d.capped_legs
    start = uncertainty(states.belief, learner.settings.metric).double().cpu().numpy()
    bws = np.array([r.bandwidth for r in rules])
    return MultiStepValues(values, one_leg, first, feats, start, folds, bws, capped)


class ActorValues(NamedTuple):
    """Values of candidate first actions over ``T`` legs, later legs by continuous actors
    (:func:`actor_multistep_values`).

    Attributes:
        values: ``(N, R, A + 1 + K)`` drop in pose uncertainty over all ``T`` legs: columns ``0..A-1`` the
            action set, column ``A`` the later-leg actors' own first action (the iterated one-step
            policy when they are one actor repeated), columns ``A + 1 ..`` the first actions of ``K`` other
            policies (e.g. learned four-step ones).
        features: ``(N, 2T)``; start: ``(N,)`` pose uncertainty ``u_1``; capped_legs: step-cap stops.
    """

    values: np.ndarray
    features: np.ndarray
    start: np.ndarray
    capped_legs: int


def actor_multistep_values(
    sim: Simulator,
    actors: list,
    actions: Tensor,
    states: StartStates,
    draws: int,
    *,
    seed: int,
    world: WorldSettings,
    others: tuple = (),
    metric: str = "trace",
    chunk: int = 8000,
) -> ActorValues:
    """The multi-step values of :func:`multistep_draw_values` with continuous actors on legs ``2..T``.

    Every (state, draw) pair runs all ``A + 1 + K`` first actions on common random numbers
    (:func:`torchslam.actor_rollouts.continuation_returns`, noise keyed by ``(seed, "actor-bounds", r, c0)``
    for draw ``r`` of the chunk starting at state ``c0``); legs ``2..T`` follow ``actors[1:]``. With
    ``first = A`` (the actors' own choice) :func:`multistep_bounds` then says how often a first action
    chosen with the features of all ``T`` waypoints can beat the iterated actor.

    Args:
        actors: ``T`` callables ``(B, 2T) -> (B, 3)``.
        actions: ``(A, 3)`` the candidate action set (e.g. the 160 PSDP actions).
        states: ``N`` start states with ``T`` waypoints; draws: ``R``.
        others: ``K`` callables ``(B, 2T) -> (B, 3)``: further first actions valued on the same draws.
        chunk: at most this many simulated elements per batch (part of the noise key, as in
            :meth:`~torchslam.psdp.PSDP.value_draws`: the same chunk gives the same values).

    Returns:
        :class:`ActorValues`.
    """
    N, T = states.true_pose.shape[0], len(actors)
    if states.waypoints.shape[1] != T:
        raise ValueError(f"states: want {T} waypoints (one per actor), got {states.waypoints.shape[1]}")
    if draws < 1:
        raise ValueError(f"draws: must be >= 1, got {draws}")
    dev, dt = states.true_pose.device, states.true_pose.dtype
    acts = actions.to(device=dev, dtype=dt)
    M = acts.shape[0] + 1 + len(others)
    per = max(1, chunk // M)
    values = np.zeros((N, draws, M))
    capped = 0
    with torch.no_grad():
        for c0 in range(0, N, per):
            sub = states.index(torch.arange(c0, min(N, c0 + per), device=dev))
            x = waypoint_features(sub.belief.pose, sub.waypoints)
            b = x.shape[0]
            first = torch.cat(
                [acts.expand(b, -1, -1), actors[0](x)[:, None], *(o(x)[:, None] for o in others)], 1
            )
            for r in range(draws):
                ret, _, cap = continuation_returns(
                    sim,
                    actors,
                    sub,
                    1,
                    first,
                    noise_seed=derive_seed(seed, "actor-bounds", r, c0),
                    world=world,
                    metric=metric,
                )
                values[c0 : c0 + b, r] = ret.double().cpu().numpy()
                capped += cap
    feats = waypoint_features(states.belief.pose, states.waypoints).double().cpu().numpy()
    start = uncertainty(states.belief, metric).double().cpu().numpy()
    return ActorValues(values, feats, start, capped)


def one_step_rules(features: np.ndarray, one_leg: np.ndarray, folds: np.ndarray) -> list[KernelRule]:
    """The iterated one-step rule of each fold, cross-fitted.

    Args:
        features: ``(N, >= 2)`` state features; only the next waypoint's (the first two columns) are used.
        one_leg: ``(N, R, A)`` one-leg values; their mean over the draws is what a rule is fitted on.
        folds: ``(N,)`` fold 0 or 1 of each state, both present.

    Returns:
        ``[rule_0, rule_1]``: ``rule_f`` is a :class:`KernelRule` (bandwidth by leave-one-out) fitted on
        the states *outside* fold ``f``, and drives the states of fold ``f`` on every leg.
    """
    folds = np.asarray(folds)
    if not set(np.unique(folds).tolist()) == {0, 1}:
        raise ValueError(f"folds: want both folds 0 and 1, got {np.unique(folds).tolist()}")
    X = np.asarray(features, np.float64)[:, :2]
    return [KernelRule(X[folds != f], np.asarray(one_leg)[folds != f].mean(1)) for f in (0, 1)]


def multistep_bounds(
    values: np.ndarray,
    first: np.ndarray,
    features: np.ndarray,
    start: np.ndarray | None = None,
    grid: tuple[float, ...] = BANDWIDTH_GRID,
) -> dict:
    """The rows of the multi-step bound (module docstring): win rates over the iterated one-step choice.

    Args:
        values: ``(N, R, A)`` ``T``-leg values of every first action; first: ``(N,)`` the iterated
            one-step choice ``a1_i``; features: ``(N, F)`` what the look-ahead policy sees (all ``T``
            waypoints); start: ``(N,)`` start uncertainty (default 0: the traces are minus the values).
        grid: bandwidths of the look-ahead policy; the one with the best leave-one-out win rate on
            ``D_1`` is the row ``look_ahead``.

    Returns:
        fractions of (state, ``D_2`` draw) pairs, ties counted as half: ``per_draw_oracle``,
        ``world_aware``, ``look_ahead`` (and ``look_ahead_bandwidth``, ``look_ahead_by_h`` ``{h: win}``),
        ``iterated_one_step`` (0.5), ``one_action``; ``trace_<row>``: the mean final uncertainty
        ``start - V`` of each row's first action on ``D_2``; ``look_ahead_same_first``: the fraction
        of states where the look-ahead picks ``a1_i``; ``states``, ``draws``.
    """
    values, first = np.asarray(values, np.float64), np.asarray(first)
    N = len(values)
    start = np.zeros(N) if start is None else np.asarray(start, np.float64)
    if values.ndim != 3 or first.shape != (N,) or len(features) != N or start.shape != (N,):
        raise ValueError(
            f"values, first, features, start: want (N, R, A), (N,), (N, F), (N,), got {values.shape}, "
            f"{first.shape}, {np.shape(features)}, {start.shape}"
        )
    R = values.shape[1]
    if R < 2:
        raise ValueError(f"values: need R >= 2 draws per state, got {R}")
    rows = np.arange(N)
    C = values[rows, :, first]  # (N, R) the iterated one-step policy over T legs
    W = (values > C[:, :, None]) + 0.5 * (values == C[:, :, None])  # (N, R, A)
    choose, score = W[:, : R // 2].mean(1), W[:, R // 2 :].mean(1)  # (N, A) each
    final = start[:, None, None] - values[:, R // 2 :]  # (N, R2, A) uncertainty after T legs, D_2

    def row(a: np.ndarray) -> tuple[float, float]:
        return float(score[rows, a].mean()), float(final[rows, :, a].mean())

    out: dict = {"states": N, "draws": R}
    out["per_draw_oracle"] = float(W[:, R // 2 :].max(2).mean())
    out["trace_per_draw_oracle"] = float(final.min(2).mean())
    out["world_aware"], out["trace_world_aware"] = row(choose.argmax(1))
    by_h, on_d1, picks = {}, {}, {}
    if N > 1:
        for h in grid:
            a = smoothed_values(features, choose, h, leave_one_out=True).argmax(1)
            by_h[float(h)], on_d1[float(h)], picks[float(h)] = row(a)[0], float(choose[rows, a].mean()), a
    out["look_ahead_by_h"] = by_h
    if by_h:
        h = max(on_d1, key=lambda k: (on_d1[k], -k))  # chosen on D_1; ties: the narrower kernel
        out["look_ahead_bandwidth"] = h
        out["look_ahead"], out["trace_look_ahead"] = row(picks[h])
        out["look_ahead_same_first"] = float((picks[h] == first).mean())
    else:
        out["look_ahead_bandwidth"] = out["look_ahead"] = out["trace_look_ahead"] = float("nan")
        out["look_ahead_same_first"] = float("nan")
    out["iterated_one_step"], out["trace_iterated_one_step"] = row(first)
    out["one_action"], out["trace_one_action"] = row(np.full(N, choose.mean(0).argmax()))
    return out


def policy_win(values: np.ndarray, hand: np.ndarray, labels: np.ndarray) -> float:
    """How often a given policy's actions beat the hand controller: ``mean_{i, r} W[i, r, labels_i]`` over
    all draws (nothing is chosen on them, so none is held out).

    Args:
        values: ``(N, R, A)``; hand: ``(N, R)``; labels: ``(N,)`` the policy's action of every state.

    Example:
        >>> v = np.array([[[1.0, 0.0]], [[0.0, 1.0]]])
        >>> policy_win(v, np.full((2, 1), 0.5), np.array([0, 0]))
        0.5
    """
    values, labels = np.asarray(values), np.asarray(labels)
    if labels.shape != values.shape[:1] or hand.shape != values.shape[:2]:
        raise ValueError(
            f"values, hand, labels: want (N, R, A), (N, R), (N,), got {values.shape}, {hand.shape}, {labels.shape}"
        )
    chosen = values[np.arange(len(values)), :, labels]  # (N, R)
    return float((chosen > hand).mean())


def measure(
    learner: PSDP, states: int, draws: int, *, horizon: int, seed: int, policy: Policy | None = None
) -> dict:
    """Sample ``states`` start states with ``horizon`` waypoints and report their bounds.

    The states are those step 1 of ``learner``'s training run would sample (its world, warm-up and seed)
    with ``m1 = states``; ``horizon = 1`` gives :func:`win_bounds` on the pose trace and, under ``"map"``,
    on the all-``n`` map trace; ``horizon > 1`` gives :func:`multistep_bounds`.

    Args:
        learner: a :class:`~torchslam.psdp.PSDP` (its simulator, action set and settings).
        states: ``N >= 2``; draws: ``R >= 2``; horizon: ``T >= 1``.
        seed: seed of the noise streams.
        policy: (``T = 1``) a learned policy of the same action set: its win fraction on these draws is
            reported beside the bounds (``policy``, and ``map.policy``), where it should sit at or below
            the features-only bound.

    Returns:
        the bounds' dict, plus ``capped_legs``, ``horizon`` and, for ``T = 1``, ``value_hand_mean`` and
        ``value_best_action_mean``; for ``T > 1``, ``one_step_bandwidths`` and ``start_uncertainty_mean``.
    """
    if policy is not None:
        if horizon != 1:
            raise ValueError(
                f"policy: its win fraction is reported for one-step bounds, got horizon {horizon}"
            )
        if policy.window != 1:
            raise ValueError(f"policy: want a one-step policy (window 1), got window {policy.window}")
        theirs, ours = policy.actions.double().cpu(), learner.actions.double().cpu()
        if theirs.shape != ours.shape or not torch.allclose(theirs, ours, rtol=0, atol=1e-6):
            raise ValueError(
                f"policy: its action set {tuple(theirs.shape)} is not this world's {tuple(ours.shape)} "
                "(another action box, count or seed)"
            )
    settings = dataclasses.replace(learner.settings, m1=states, m2=1, horizon=horizon)
    learner = _with_settings(learner, settings)
    sample = learner.start_states(1)
    if horizon == 1:
        dv = draw_values(learner, sample, draws, seed=seed)
        out = win_bounds(dv.values, dv.hand, dv.features)
        out["map"] = win_bounds(dv.map_values, dv.map_hand, dv.features)
        if policy is not None:
            labels = policy.labels(1, sample.belief.pose, sample.waypoints)
            labels = labels.cpu().numpy()
            out["policy"] = policy_win(dv.values, dv.hand, labels)
            out["map"]["policy"] = policy_win(dv.map_values, dv.map_hand, labels)
        out.update(
            capped_legs=dv.capped_legs,
            value_hand_mean=float(dv.hand.mean()),
            value_best_action_mean=float(dv.values.mean(1).max(1).mean()),
        )
    else:
        mv = multistep_draw_values(learner, sample, draws, seed=seed)
        out = multistep_bounds(mv.values, mv.first, mv.features, mv.start)
        out.update(
            capped_legs=mv.capped_legs,
            one_step_bandwidths=mv.bandwidths.tolist(),
            start_uncertainty_mean=float(mv.start.mean()),
        )
    out["horizon"] = horizon
    return out
