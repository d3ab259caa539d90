"""Policy Search by Dynamic Programming (Bagnell et al. 2003) as used by Kollar & Roy (Fig. 2).

For ``t = T`` down to ``1``:

1. sample ``m1`` start states from the proposal distribution (:func:`torchslam.mdp.sample_start_states`);
   with ``warmup="hand"`` the hand controller first drives ``t - 1`` legs from them (plus
   ``warmup_extra``), so that step ``t`` is trained on beliefs like those met at leg ``t`` (Bagnell et
   al.'s baseline distribution ``mu_t``; the paper samples fresh states for every step, the default);
2. value every action ``a`` of the fixed action set by ``m2`` rollouts that take ``a`` for leg ``t`` and
   then follow the already learned ``pi_{t+1..T}``: ``V(s, a) = u_t - u_{T+1}`` (the telescoped sum of
   the per-leg rewards ``u_k - u_{k+1}``);
3. label each state with ``argmax_a V(s, a)`` (or with the argmax of kernel-smoothed values,
   :mod:`torchslam.labels`);
4. fit the step's classifier on (features, labels): ``pi_t``.

All ``states x rollouts x actions`` of a chunk run as one batch. Common random numbers: the ``A``
actions of one (state, rollout) pair form a noise group, so they see the same landmarks, the same
motion and sensor draws at every control step of every leg, and the same newly drawn waypoints. Draws
are keyed by (step t, chunk, leg), so the hand-controller baseline of a state sees exactly the same
stream as its actions. The cost is ``sum_t (T - t + 1) * A * m1 * m2 = T(T+1)/2 * A * m1 * m2`` legs.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import torch
from torch import Tensor

from ..labels import LABEL_MODES, make_labels
from ..map_metrics import map_trace
from ..mdp import (
    METRICS,
    StartStates,
    check_corridor,
    corridor_penalty,
    sample_start_states,
    shift_waypoints,
    uncertainty,
    waypoint_features,
)
from ..noise import GroupedNoise, derive_seed
from ..policy import Policy
from ..policy.base import Classifier, ConstantClassifier, step_features
from ..rollout import LegResult, Simulator
from ..world import WorldSettings
from .selection import bound_factory, fit_classifier, select_step

__all__ = [
    "FEATURE_MODES",
    "WARMUP_MODES",
    "WAYPOINT_STREAMS",
    "PSDP",
    "Draws",
    "PSDPSettings",
    "Rollout",
    "StepData",
]

WARMUP_MODES = ("none", "hand")
FEATURE_MODES = ("all", "remaining")  # every step sees the T waypoints (today's) / only those still to come
WAYPOINT_STREAMS = ("keyed", "leg")  # new waypoints from their own keyed stream / from the leg's generator


@dataclass(frozen=True)
class PSDPSettings:
    """Everything PSDP needs besides the simulator and the action set (plain values, no config files)."""

    horizon: int = 1
    m1: int = 1000
    m2: int = 1
    chunk_size: int = 20000  # [legs] batch elements simulated at once
    metric: str = "trace"
    world: WorldSettings = WorldSettings()  # where the start states are sampled
    seed: int = 0
    labels: str = "argmax"  # "argmax" (paper) or "smoothed" (torchslam.labels)
    label_bandwidth: float = 0.0  # smoothed labels: h > 0, or 0 = leave-one-out choice per step
    label_top_k: int = 0  # k > 0: labels among the k actions of the best mean value (torchslam.labels)
    warmup: str = "none"  # "none" (paper: a fresh belief at every step) or "hand" (t - 1 hand legs first)
    warmup_extra: int = 0  # hand legs added before the start states of every step
    corridor_width: float | None = None  # [m] Sec. IV-D's corridor around each start-goal line; None: off
    corridor_penalty: float = 100.0  # [reward units] subtracted from the value per leg that leaves it
    features: str = (
        "all"  # "all": pi_t sees waypoints 1..T of its list; "remaining": the T - t + 1 still to come
    )
    constant_fallback: bool = False  # a step whose cv value is below the best constant action's plays it
    search_folds: int = 3  # k of the per-step parameter search (and of the fallback's comparison)
    search_repeats: int = 1  # r > 1: the search's values averaged over r splits into folds (repeated CV)
    fallback_margin_se: float = 0.0  # a classifier replaces the constant only if better by this many SE
    # "keyed": new waypoints drawn from a stream of their own (the hand and the actions of a state share
    # them); "leg": from the leg's generator after the leg (the former draw; reproduces older runs)
    waypoint_stream: str = "keyed"

    def __post_init__(self) -> None:
        for name in ("horizon", "m1", "m2", "chunk_size"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise ValueError(f"{name}: must be an integer >= 1, got {v!r}")
        if self.labels not in LABEL_MODES:
            raise ValueError(f"labels: must be one of {LABEL_MODES}, got {self.labels!r}")
        if not self.label_bandwidth >= 0:
            raise ValueError(f"label_bandwidth: must be >= 0, got {self.label_bandwidth}")
        if not (isinstance(self.label_top_k, int) and self.label_top_k >= 0):
            raise ValueError(
                f"label_top_k: must be an integer >= 0 (0 = all actions), got {self.label_top_k!r}"
            )
        if self.metric not in METRICS:
            raise ValueError(f"metric: must be 'trace' or 'det', got {self.metric!r}")
        if self.warmup not in WARMUP_MODES:
            raise ValueError(f"warmup: must be one of {WARMUP_MODES}, got {self.warmup!r}")
        if not (isinstance(self.warmup_extra, int) and self.warmup_extra >= 0):
            raise ValueError(f"warmup_extra: must be an integer >= 0, got {self.warmup_extra!r}")
        check_corridor(self.corridor_width, self.corridor_penalty)
        if self.features not in FEATURE_MODES:
            raise ValueError(f"features: must be one of {FEATURE_MODES}, got {self.features!r}")
        if self.waypoint_stream not in WAYPOINT_STREAMS:
            raise ValueError(
                f"waypoint_stream: must be one of {WAYPOINT_STREAMS}, got {self.waypoint_stream!r}"
            )
        if not (isinstance(self.search_folds, int) and self.search_folds >= 2):
            raise ValueError(f"search_folds: must be an integer >= 2, got {self.search_folds!r}")
        if not (isinstance(self.search_repeats, int) and self.search_repeats >= 1):
            raise ValueError(f"search_repeats: must be an integer >= 1, got {self.search_repeats!r}")
        if not (isinstance(self.fallback_margin_se, (int, float)) and self.fallback_margin_se >= 0):
            raise ValueError(f"fallback_margin_se: must be >= 0, got {self.fallback_margin_se!r}")

    def warmup_legs(self, t: int) -> int:
        """Hand-controller legs run before the start states of step ``t`` are valued."""
        return (t - 1 if self.warmup == "hand" else 0) + self.warmup_extra

    def feature_width(self, t: int) -> int:
        """Feature columns ``pi_t`` reads: ``2 (T - t + 1)`` (waypoints t..T) or ``2 T`` (``features="all"``)."""
        return 2 * (self.horizon - t + 1 if self.features == "remaining" else self.horizon)


class Draws(NamedTuple):
    """Raw rollout values of :meth:`PSDP.value_draws`.

    Attributes:
        values: ``(N, R, A)`` value of action ``a`` in draw ``r`` of state ``i``.
        hand: ``(N, R)`` the hand controller's value in the same draws.
        capped_legs, sim_seconds, infer_seconds: legs stopped by the step cap, simulation and
            classifier-inference time.
        map_values: ``(N, R, A)`` the same rollouts' drop in the map trace over all ``n`` landmarks
            (:func:`torchslam.map_metrics.map_trace`: an unseen landmark counts with the world's prior).
        map_hand: ``(N, R)`` the hand controller's drop in the map trace.
    """

    values: Tensor
    hand: Tensor
    capped_legs: int
    sim_seconds: float
    infer_seconds: float
    map_values: Tensor
    map_hand: Tensor


class Rollout(NamedTuple):
    """What :meth:`PSDP.rollout` returns for a batch of ``B`` elements.

    Attributes:
        values: ``(B,)`` drop ``u_t - u_{T+1}`` in pose uncertainty (the PSDP value).
        map_values: ``(B,)`` drop in the all-``n`` map trace over the same legs.
        capped_legs: legs stopped by the controller's step cap.
        infer_seconds: time spent in classifier inference.
    """

    values: Tensor
    map_values: Tensor
    capped_legs: int
    infer_seconds: float


class StepData(NamedTuple):
    """What one PSDP step produced (numpy, for logging and the manifest)."""

    t: int
    features: np.ndarray  # (m1, 2K)
    values: np.ndarray  # (m1, A) mean value of every action
    hand_values: np.ndarray  # (m1,) hand controller on leg t, then pi_{t+1..T}
    labels: np.ndarray  # (m1,) the labels the classifier is fitted on (torchslam.labels)
    capped_legs: int  # legs stopped by the step cap
    sim_seconds: float
    inference_seconds: float
    label_bandwidth: float | None = None  # smoothed labels: the bandwidth used
    selection: dict[str, Any] | None = None  # the step's parameter search and fallback (:func:`select_step`)


class PSDP:
    """The learner of Fig. 2.

    Args:
        sim: the simulator (filter, controllers).
        actions: ``(A, 3)`` action set.
        settings: :class:`PSDPSettings`.
        pose_cov: ``(3, 3)`` initial pose covariance of sampled start states.
        make_classifier: ``t -> Classifier`` for step ``t``.
        progress: optional ``callback(t, states_done, states_total)`` called when a step's valuation
            starts (``states_done = 0``) and after every chunk (e.g. :class:`Progress`).
        param_grid: points ``{name: value}`` of the per-step search (:func:`select_step`;
            ``make_classifier(t, **point)``); empty: the configured classifier, no search.
        dtype, device: of the simulation.
    """

    def __init__(
        self,
        sim: Simulator,
        actions: Tensor,
        settings: PSDPSettings,
        *,
        pose_cov: Tensor,
        make_classifier: Callable[[int], Classifier],
        progress: Callable[[int, int, int], None] | None = None,
        param_grid: Sequence[dict[str, float]] = (),
        dtype: torch.dtype = torch.float32,
        device: torch.device | str = "cpu",
    ) -> None:
        self.sim, self.settings = sim, settings
        self.param_grid = [dict(p) for p in param_grid]
        self.actions = actions.to(dtype=dtype, device=device)
        self.pose_cov = pose_cov
        self.make_classifier = make_classifier
        self.progress = progress
        self.dtype, self.device = dtype, torch.device(device)

    # sampling -------------------------------------------------------------------------------------------
    def start_states(self, t: int) -> StartStates:
        s = self.settings
        g = torch.Generator().manual_seed(derive_seed(s.seed, "states", t))
        st = sample_start_states(
            s.m1,
            num_waypoints=s.horizon,
            world=s.world,
            pose_cov=self.pose_cov.double(),
            generator=g,
        )
        st = st.to(device=self.device, dtype=self.dtype)
        return self.warm_up(st, s.warmup_legs(t), key=(s.seed, "warmup", t))

    def warm_up(self, states: StartStates, legs: int, *, key: tuple) -> StartStates:
        """Run ``legs`` hand-controller legs from ``states``, shifting the waypoint list after each.

        The returned states are where the hand controller stands after those legs: its true pose, its
        belief (grown pose covariance, the landmarks it mapped) and the waypoints still ahead. Each
        state has its own noise (streams keyed by ``(*key, leg)``). With ``legs = 0`` the states are
        returned unchanged.
        """
        n = states.true_pose.shape[0]
        groups = torch.arange(n, device=self.device)
        with torch.no_grad():
            for leg in range(legs):
                gen = torch.Generator().manual_seed(derive_seed(*key, leg))
                wp_gen = self._waypoint_generator(gen, key, leg)
                states, _ = self._leg(states, None, groups, groups, n, gen, wp_gen, shift=True)
        return states

    def _waypoint_generator(self, gen: torch.Generator, key: tuple, leg: int) -> torch.Generator:
        """The generator of the new waypoints after leg ``leg``: a stream of its own keyed by
        ``(*key, "waypoints", leg)``, so every batch of the same key draws the same new waypoints whatever
        its legs consumed; with ``waypoint_stream="leg"`` the leg's own ``gen`` (the former draw, kept for
        older runs: there the hand controller's batch, whose longest leg is shorter, drew other waypoints
        than its actions)."""
        if self.settings.waypoint_stream == "leg":
            return gen
        return torch.Generator().manual_seed(derive_seed(*key, "waypoints", leg))

    def _leg(
        self,
        states: StartStates,
        action: Tensor | None,
        groups: Tensor,
        reps: Tensor,
        num_groups: int,
        gen: torch.Generator,
        wp_gen: torch.Generator,
        *,
        shift: bool,
    ) -> tuple[StartStates, LegResult]:
        """One leg of every element towards its first waypoint, then (``shift``) the waypoint transition.

        ``groups`` ``(B,)`` are the noise groups (common random numbers within a group), ``reps``
        ``(G,)`` one element of each group; the leg draws from ``gen``, the new waypoints from ``wp_gen``.
        """
        s = self.settings
        res = self.sim.leg(
            true_pose=states.true_pose,
            belief=states.belief,
            landmarks=states.landmarks,
            goal=states.waypoints[:, 0],
            action=action,
            noise=GroupedNoise(groups, gen, num_groups),
        )
        wps = states.waypoints
        if shift:
            wps = shift_waypoints(
                wps,
                groups,
                reps,
                min_travel=s.world.min_travel,
                max_travel=s.world.max_travel,
                size=s.world.size,
                generator=wp_gen,
            )
        return StartStates(res.true_pose, res.belief, states.landmarks, wps), res

    # rollouts -------------------------------------------------------------------------------------------
    def rollout(
        self,
        t: int,
        states: StartStates,
        first: Tensor | None,
        groups: Tensor,
        policies: Sequence[Classifier],
        key: tuple,
    ) -> Rollout:
        """Value ``u_t - u_{T+1}`` of taking ``first`` (``(B, 3)`` or ``None`` = hand) at leg ``t`` and
        following ``policies`` (``pi_{t+1..T}``) after it, less the corridor penalty of every leg that
        leaves its corridor (:func:`torchslam.mdp.corridor_penalty`; none without ``corridor_width``), and
        the drop in the all-``n`` map trace.

        Returns:
            :class:`Rollout`.
        """
        s = self.settings
        G = int(groups.max()) + 1
        reps = torch.zeros(G, dtype=torch.long, device=self.device).scatter_(
            0, groups.flip(0), torch.arange(len(groups) - 1, -1, -1, device=self.device)
        )
        u0 = uncertainty(states.belief, s.metric)
        m0 = map_trace(states.belief, size=s.world.size)
        penalty = torch.zeros_like(u0)
        capped, infer = 0, 0.0
        act_set = self.actions
        for k in range(t, s.horizon + 1):
            if k == t:
                action = first
            else:
                t0 = time.perf_counter()
                feats = waypoint_features(states.belief.pose, states.waypoints)
                clf = policies[k - t - 1]
                action = act_set[clf.predict_torch(step_features(clf, feats)).to(self.device)]
                infer += time.perf_counter() - t0
            gen = torch.Generator().manual_seed(derive_seed(*key, "leg", k))
            wp_gen = self._waypoint_generator(gen, (*key, "leg"), k)
            states, res = self._leg(states, action, groups, reps, G, gen, wp_gen, shift=k < s.horizon)
            capped += int((~res.reached).sum())
            penalty = penalty + corridor_penalty(res.max_line_distance, s.corridor_width, s.corridor_penalty)
        m1 = map_trace(states.belief, size=s.world.size)
        return Rollout(u0 - uncertainty(states.belief, s.metric) - penalty, m0 - m1, capped, infer)

    def value_draws(
        self, t: int, states: StartStates, policies: Sequence[Classifier], draws: int, key: tuple
    ) -> Draws:
        """Every action and the hand controller at step ``t`` in ``draws`` draws of each state.

        The actions and the hand controller of one (state, draw) pair share its noise (common random
        numbers); the streams of a chunk starting at state ``c0`` are keyed by ``(*key, c0)``.
        """
        A, n = self.actions.shape[0], states.true_pose.shape[0]
        per_chunk = max(1, self.settings.chunk_size // (A * draws))
        values, hand, map_values, map_hand = [], [], [], []
        capped, sim_s, inf_s = 0, 0.0, 0.0
        if self.progress is not None:
            self.progress(t, 0, n)  # the step starts (its time is measured from here)
        with torch.no_grad():
            for c0 in range(0, n, per_chunk):
                c1 = min(n, c0 + per_chunk)
                ns = c1 - c0
                t0 = time.perf_counter()
                # element (state i, draw r, action a) -> index ((i * draws) + r) * A + a
                pair = torch.arange(ns * draws, device=self.device)
                idx = c0 + pair.repeat_interleave(A) // draws
                groups = pair.repeat_interleave(A)
                first = self.actions.repeat(ns * draws, 1)
                k = (*key, c0)
                v, mv, cap, inf = self.rollout(t, states.index(idx), first, groups, policies, k)
                # hand controller on the same (state, draw) pairs and the same draws
                vh, mh, caph, infh = self.rollout(
                    t, states.index(c0 + pair // draws), None, pair, policies, k
                )
                if not bool(torch.isfinite(v).all()):
                    bad = int((~torch.isfinite(v)).nonzero()[0, 0])
                    raise FloatingPointError(
                        f"PSDP step {t}: non-finite value for state {c0 + bad // (A * draws)}"
                    )
                values.append(v.reshape(ns, draws, A))
                hand.append(vh.reshape(ns, draws))
                map_values.append(mv.reshape(ns, draws, A))
                map_hand.append(mh.reshape(ns, draws))
                capped += cap + caph
                inf_s += inf + infh
                sim_s += time.perf_counter() - t0 - inf - infh
                if self.progress is not None:
                    self.progress(t, c1, n)
        cat = torch.cat
        return Draws(cat(values), cat(hand), capped, sim_s, inf_s, cat(map_values), cat(map_hand))

    def value_states(self, t: int, states: StartStates, policies: Sequence[Classifier]) -> StepData:
        """Values of every action (and of the hand controller) for ``states`` at step ``t``: the mean
        over ``m2`` draws (:meth:`value_draws`)."""
        s = self.settings
        d = self.value_draws(t, states, policies, s.m2, key=(s.seed, "noise", t))
        values = d.values.mean(1).double().cpu().numpy()
        hand = d.hand.mean(1).double().cpu().numpy()
        feats = waypoint_features(states.belief.pose, states.waypoints[:, : s.feature_width(t) // 2])
        feats = feats.double().cpu().numpy()
        labels, h = make_labels(feats, values, s.labels, s.label_bandwidth, s.label_top_k)
        return StepData(t, feats, values, hand, labels, d.capped_legs, d.sim_seconds, d.infer_seconds, h)

    def _bandwidth(self, data: StepData) -> float:
        # the bandwidth value_states chose: the same labels, without repeating the leave-one-out search
        return self.settings.label_bandwidth if data.label_bandwidth is None else data.label_bandwidth

    def select(self, t: int, data: StepData) -> dict[str, Any] | None:
        """Step ``t``'s parameter search and fallback (:func:`select_step`), or ``None`` when there is no
        grid and no fallback (the paper's procedure: one fixed classifier)."""
        s = self.settings
        if not self.param_grid and not s.constant_fallback:
            return None
        return select_step(
            self.make_classifier,
            t,
            data.features,
            data.values,
            grid=self.param_grid,
            folds=min(s.search_folds, len(data.features)),
            seed=derive_seed(s.seed, "search", t),
            fallback=s.constant_fallback,
            labels=s.labels,
            bandwidth=self._bandwidth(data),
            workers=torch.get_num_threads(),  # the run's num_threads
            top_k=s.label_top_k,
            repeats=s.search_repeats,
            margin_se=s.fallback_margin_se,
        )

    def fit(self, t: int, data: StepData) -> Classifier:
        """Fit ``pi_t`` (a constant classifier when every state has the same label) with the parameters of
        ``data.selection``, or its best constant action when the fallback fired. With
        ``features="remaining"`` the classifier gets ``input_width`` (the leading feature columns it reads,
        saved in its step file's metadata)."""
        s, sel = self.settings, data.selection
        if sel is not None and sel["fallback"]:
            clf: Classifier = ConstantClassifier(sel["constant_action"])
        else:
            make = bound_factory(self.make_classifier, sel)
            clf = fit_classifier(
                make,
                t,
                data.features,
                data.values,
                labels=s.labels,
                bandwidth=self._bandwidth(data),
                top_k=s.label_top_k,
            )
        if s.features == "remaining":
            clf.input_width = s.feature_width(t)
        return clf

    def train(
        self,
        on_step: Callable[[StepData, Classifier, float], None] | None = None,
        start_from: Sequence[Classifier] = (),
    ) -> Policy:
        """Run PSDP for ``t = T..1``; ``on_step(data, classifier, fit_seconds)`` after every step.

        ``start_from`` holds already learned ``pi_{t+1..T}`` (e.g. from a resumed run).
        """
        later: list[Classifier] = list(start_from)
        for t in range(self.settings.horizon - len(later), 0, -1):
            data = self.value_states(t, self.start_states(t), later)
            data = data._replace(selection=self.select(t, data))
            t0 = time.perf_counter()
            clf = self.fit(t, data)
            fit_s = time.perf_counter() - t0
            if on_step is not None:
                on_step(data, clf, fit_s)
            later.insert(0, clf)
        return Policy(later, self.actions)
