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
these bounds describe the same world a one-step policy is trained in.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .labels import BANDWIDTH_GRID, smoothed_values
from .mdp import StartStates, waypoint_features
from .psdp import PSDP


class DrawValues(NamedTuple):
    """Values of every action and of the hand controller in ``R`` draws of ``N`` states.

    Attributes:
        values: ``(N, R, A)`` drop in pose trace of action ``a`` in draw ``r`` of state ``i``.
        hand: ``(N, R)`` the same for the hand controller (same draws).
        features: ``(N, F)`` the policy features of the states (:func:`torchslam.mdp.waypoint_features`).
        capped_legs: legs stopped by the controller's step cap (reported, never hidden).
    """

    values: np.ndarray
    hand: np.ndarray
    features: np.ndarray
    capped_legs: int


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
    values, hand = d.values.double().cpu().numpy(), d.hand.double().cpu().numpy()
    feats = waypoint_features(states.belief.pose, states.waypoints).double().cpu().numpy()
    return DrawValues(values, hand, feats, d.capped_legs)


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
