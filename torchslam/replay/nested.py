"""Nested leave-one-log-out: the replay's model structure and values chosen inside each fold.

The numerical core of ``train/replay_lolo.py protocol=nested`` (protocol, registered before it ran:
``docs/research/2026-12-21-nested-lolo.md``). A *candidate* is a :class:`Structure` (execution model,
filter error, range correction, odometry states, lost-lock rule) and a value set (noise values). For each
fold, ``fit(train)`` fits what the structure fits (the execution model, the range distortion) on the
fold's training logs only; every candidate is replayed on those logs; the fold's choice is the best by
the worst training log, the simpler structure among those within noise (:func:`choose`); the choice is
then replayed on the held-out log, whose truth nothing before that step reads.

With an inner leave-one-log-out (:func:`nested_inner_leave_one_log_out`, ``protocol=nested_inner``;
registered in ``docs/research/2026-12-25-nested-lolo-inner.md``) a candidate is scored on each training log
``j`` with the fits made on the other training logs, so a structure with more fitted parts is not scored
on the logs it was fitted on.

Nothing here reads files: the caller passes ``fit(train) -> Fit`` and ``load(i, load_kwargs) -> SlamLog``
(log ``i`` converted with those loader keyword arguments). Replays are memoised by (log, loader
arguments, candidates, range model), so loading groups that fit nothing (``execution="none"``) are replayed once for
every fold.

Example:
    >>> s = Structure("full", "invariant", "logged", "bias", True)
    >>> s.complexity, s.name
    (7, 'full/invariant/logged/bias/recovery')
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch

from ..datasets.log import SlamLog
from .engine import replay_batch
from .metrics import replay_metrics
from .tuning import batch_filter

__all__ = [
    "BIAS",
    "GROUPS",
    "GROUP_SETS",
    "INNER_ADDITIVE_GROUPS",
    "INNER_GROUPS",
    "NEUTRAL",
    "RECOVERY",
    "TIE_BREAKS",
    "TURN_SCALE",
    "VALUE_SETS",
    "Fit",
    "Structure",
    "candidate_settings",
    "choose",
    "load_kwargs",
    "nested_inner_leave_one_log_out",
    "nested_leave_one_log_out",
    "nested_tables",
    "replay_overrides",
]

# level -> complexity (parts of the execution model on); "full-no-X": the full fit with part X neutral
EXECUTION = {"none": 0, "delay": 1, "full": 4, "full-no-scale": 3, "full-no-slowdown": 3, "full-no-drift": 3}
# the neutral value of each part of the execution model (torchslam.datasets.mrclam.executed_velocities)
NEUTRAL = {
    "scale": {"odometry_scale": [1.0, 1.0]},
    "slowdown": {"odometry_turn_slowdown": 0.0},
    "drift": {"odometry_drift": 0.0},
}
ERRORS = {"additive": 0, "invariant": 1}
RANGES = {"logged": 0, "corrected": 1}
STATES = {"off": 0, "bias": 1, "bias+turn": 2}  # odometry states estimated online by the filter
# the loading groups (execution level or levels, error, range levels): each is one batched replay per
# log; the range correction is per filter inside a group (torchslam.replay.replay_batch range_correction),
# and so are the execution levels of a group that names several (they share the log's step times: the
# same delay; replay_batch controls)
Group = tuple[str | tuple[str, ...], str, tuple[str, ...]]
GROUPS: tuple[Group, ...] = (
    ("none", "additive", ("logged",)),
    ("none", "invariant", ("logged",)),
    ("full", "invariant", ("logged", "corrected")),
)
# the inner protocol's groups (docs/research/2026-12-25-nested-lolo-inner.md): the execution model as a
# whole, without each of its parts, and its delay alone, in one batch
INNER_GROUPS: tuple[Group, ...] = (
    ("none", "additive", ("logged",)),
    ("none", "invariant", ("logged",)),
    (
        ("full", "full-no-scale", "full-no-slowdown", "full-no-drift", "delay"),
        "invariant",
        ("logged", "corrected"),
    ),
)
# the inner protocol's tie-breaks (nested_inner_leave_one_log_out tie_break)
TIE_BREAKS = ("simpler", "recovery")
# the inner protocol with the additive error under every fitted execution level as well (G3; dropped for
# time from the 2026-12-25 registration; docs/research/2026-12-25-replay-additive-fitted.md)
INNER_ADDITIVE_GROUPS: tuple[Group, ...] = (
    *INNER_GROUPS,
    (INNER_GROUPS[2][0], "additive", ("logged", "corrected")),
)
# train/replay_lolo.py protocol=nested_inner groups=<name>
GROUP_SETS: dict[str, tuple[Group, ...]] = {"inner": INNER_GROUPS, "inner_additive": INNER_ADDITIVE_GROUPS}
BIAS = {"heading_bias.initial_std": 0.01, "heading_bias.walk": 0.0007}  # [rad/s], [rad/s per sqrt(s)]
TURN_SCALE = {"heading_bias.turn_scale_std": 0.05, "heading_bias.turn_scale_walk": 0.001}  # [-], [1/sqrt(s)]
RECOVERY = {"recovery.gated_run": 10, "recovery.position_std": 0.5, "recovery.heading_std": 0.2}
NOISE_KEYS = (
    "motion.sigma_trans",  # [m/m]
    "motion.sigma_theta",  # [rad/rad]
    "motion.floor_trans",  # [m] per step
    "motion.floor_theta",  # [rad] per step
    "sensor.sigma_range",  # [m]
    "sensor.sigma_bearing",  # [rad]
)
# the registered value sets V0 (the search's defaults) and V1 (the single-log values): the protocol's table
_V0 = dict(zip(NOISE_KEYS, (0.57, 0.24, 0.0058, 0.0023, 0.24, 0.056)))
_V1 = dict(zip(NOISE_KEYS, (0.1, 0.06, 0.0005, 0.007, 0.4, 0.05)))


def _jittered(base: dict[str, float], seed: int, factor: float = 2.0) -> dict[str, float]:
    rng = np.random.default_rng(seed)
    return {
        k: float(base[k] * math.exp(rng.uniform(-math.log(factor), math.log(factor)))) for k in NOISE_KEYS
    }


# the value sets: noise values, the gate and the initialising reading's noise scale (one for all)
VALUE_SETS: tuple[dict[str, Any], ...] = tuple(
    {**v, "gate_prob": 0.999, "init_noise_scale": 2.2, "max_period": 0.1}
    for v in (_V0, _V1, _jittered(_V0, 31), _jittered(_V0, 32))
)


@dataclass(frozen=True)
class Structure:
    """One model structure of the replay (the registration's axes).

    Attributes:
        execution: ``"none"``, ``"delay"``, ``"full"`` or ``"full-no-scale"``, ``"full-no-slowdown"``,
            ``"full-no-drift"``: which parts of the fitted execution model (:data:`NEUTRAL` for the others).
        error: ``"additive"`` or ``"invariant"``.
        ranges: ``"logged"`` or ``"corrected"`` (the fitted range distortion divided out).
        states: ``"off"``, ``"bias"`` or ``"bias+turn"``: odometry parameters estimated online.
        recovery: the lost-lock rule on.
    """

    execution: str
    error: str
    ranges: str
    states: str
    recovery: bool

    def __post_init__(self) -> None:
        for name, levels in (
            ("execution", EXECUTION),
            ("error", ERRORS),
            ("ranges", RANGES),
            ("states", STATES),
        ):
            if getattr(self, name) not in levels:
                raise ValueError(f"{name}: must be one of {', '.join(levels)}, got {getattr(self, name)!r}")

    @property
    def complexity(self) -> int:
        """The number of structural parts switched on (the tie-break: fewer is simpler)."""
        return (
            EXECUTION[self.execution]
            + ERRORS[self.error]
            + RANGES[self.ranges]
            + STATES[self.states]
            + int(self.recovery)
        )

    @property
    def name(self) -> str:
        rec = "recovery" if self.recovery else "no-recovery"
        return f"{self.execution}/{self.error}/{self.ranges}/{self.states}/{rec}"


@dataclass(frozen=True)
class Fit:
    """What a fold fitted on its training logs, as loader keyword arguments.

    Attributes:
        odometry: the execution model's (``odometry_delay``, ``odometry_scale``, ``odometry_turn_slowdown``,
            ``odometry_drift``).
        range_model: the range distortion's (``range_offset``, ``range_bearing_sq``).
    """

    odometry: dict[str, Any]
    range_model: dict[str, Any]


def load_kwargs(structure: Structure, fit: Fit) -> dict[str, Any]:
    """The loader keyword arguments of ``structure`` under ``fit`` (neutral values where a part is off; the
    range correction is the filter's, :func:`candidate_settings`)."""
    kw: dict[str, Any] = {}
    if structure.execution == "delay":
        kw["odometry_delay"] = fit.odometry["odometry_delay"]
    elif structure.execution.startswith("full"):
        kw.update(fit.odometry)
        if structure.execution != "full":
            kw.update(NEUTRAL[structure.execution.removeprefix("full-no-")])
    return kw


def candidate_settings(
    structure: Structure, values: dict[str, Any], fit: Fit | None = None
) -> dict[str, Any]:
    """The :func:`torchslam.replay.tuning.batch_filter` candidate of a structure and a value set (with
    ``ranges="corrected"``, ``fit``'s range distortion, applied per filter)."""
    c = {**values, "error": structure.error, "heading_bias": structure.states != "off", **BIAS}
    if structure.ranges == "corrected":
        if fit is None:
            raise ValueError("fit: corrected ranges need the fold's range model, got None")
        c.update(fit.range_model)
    if structure.states == "bias+turn":
        c.update(TURN_SCALE)
    c["recovery"] = structure.recovery
    c.update(RECOVERY)
    return c


def _frozen(kw: dict[str, Any]) -> tuple:
    return tuple(sorted((k, tuple(v) if isinstance(v, list) else v) for k, v in kw.items()))


SCORE_KEYS = (
    "pose_rmse_m",
    "landmark_rmse_m",
    "pose_nees_mean",
    "dead_reckoning_pose_rmse_m",
    "recovery_triggers",
    "lost_lock_detections",
    "measurements_gated",
    "landmark_rmse_aligned_m",
    "heading_rmse_rad",
)


def _score(m: dict[str, Any]) -> float:
    """A replay's score on one log: ``max(pose, landmark)`` RMSE, infinite where undefined."""
    vals = [m.get(k) for k in ("pose_rmse_m", "landmark_rmse_m")]
    if any(v is None or not math.isfinite(v) for v in vals):
        return math.inf
    return float(max(vals))


def choose(
    objectives: np.ndarray,
    means: np.ndarray,
    complexity: np.ndarray,
    *,
    abs_tol: float = 0.01,
    rel_tol: float = 0.05,
    preferred: np.ndarray | None = None,
) -> int:
    """The registration's rule: among the candidates whose objective (worst training log) is within
    ``max(abs_tol, rel_tol * best)`` of the best, the smallest ``complexity``, then the smaller objective,
    then the smaller ``means``, then the earlier index. All arrays ``(N,)``; infinite objectives never tie.
    ``preferred`` ``(N,)`` bool (e.g. the lost-lock rule on: ``tie_break="recovery"`` of
    :func:`nested_inner_leave_one_log_out`): among the tied, the preferred ones first, whatever their
    complexity; the rest of the rule among them.

    Example:
        >>> choose(np.array([0.40, 0.41, 0.30]), np.zeros(3), np.array([0, 1, 5]))  # 0.40 is > 5 % off
        2
        >>> choose(np.array([0.31, 0.41, 0.30]), np.zeros(3), np.array([0, 1, 5]))  # 0.31 ties: simpler
        0
        >>> choose(np.array([0.31, 0.41, 0.30]), np.zeros(3), np.array([0, 1, 5]),
        ...        preferred=np.array([False, True, True]))  # 0.30 ties too, and is preferred
        2
    """
    best = float(np.min(objectives))
    if not math.isfinite(best):
        return int(np.lexsort((np.arange(len(means)), means, objectives))[0])
    tied = objectives <= best + max(abs_tol, rel_tol * best)
    idx = np.flatnonzero(tied)
    first = np.zeros(len(idx), bool) if preferred is None else ~np.asarray(preferred, bool)[idx]
    order = np.lexsort((idx, means[idx], objectives[idx], complexity[idx], first))
    return int(idx[order[0]])


def _executions(group: Group) -> tuple[str, ...]:
    """The execution levels of a loading group (one, or several sharing the log's step times)."""
    return (group[0],) if isinstance(group[0], str) else tuple(group[0])


def _candidates(groups: Sequence[Group] = GROUPS) -> list[tuple[int, Structure, int]]:
    """Every (group index, structure, value set index), in the registered order (group, execution level,
    ranges, odometry states, lost-lock rule, value set)."""
    out = []
    for g, group in enumerate(groups):
        _, error, range_levels = group
        for execution in _executions(group):
            for ranges in range_levels:
                for states in STATES:
                    for rec in (False, True):
                        for v in range(len(VALUE_SETS)):
                            out.append((g, Structure(execution, error, ranges, states, rec), v))
    return out


def _same_steps(a: SlamLog, b: SlamLog) -> bool:
    """Whether two conversions of one log differ in their controls at most (same steps and readings)."""

    def same(x: np.ndarray | None, y: np.ndarray | None) -> bool:
        if x is None or y is None:
            return x is None and y is None
        return np.array_equal(x, y, equal_nan=True)

    fields = ("step_times", "meas_step", "meas_landmark", "meas_range", "meas_bearing", "true_poses")
    return a.num_steps == b.num_steps and all(same(getattr(a, k), getattr(b, k)) for k in fields)


class _Replays:
    """Batched replays of candidates on one log each, memoised by what a replay reads: the log, each
    filter's loader arguments, the candidates and (where one has corrected ranges) the range model. So a
    replay whose fit two folds share (the same training logs, or a group that fits nothing) runs once.

    ``replays(i, fit, members)`` -> the :data:`SCORE_KEYS` metrics of the candidates ``members`` on log
    ``i`` under ``fit``. Execution levels of one group that load different controls are replayed as one
    batch with per-filter controls (:func:`torchslam.replay.replay_batch` ``controls``); they must share
    the log's step times and readings (the same delay), else a ``ValueError``.
    """

    def __init__(
        self,
        cands: list[tuple[int, Structure, int]],
        load: Callable[[int, dict[str, Any]], SlamLog],
        progress: Callable[[str], None] | None = None,
        memo: bool = True,
    ) -> None:
        self.cands, self.load, self.progress, self.memo = cands, load, progress, memo
        self.done: dict[tuple, list[dict[str, Any]]] = {}
        self.count = 0  # batched replays run

    def key(self, i: int, f: Fit, members: Sequence[int]) -> tuple:
        kws = tuple(dict.fromkeys(_frozen(load_kwargs(self.cands[n][1], f)) for n in members))
        corrected = any(self.cands[n][1].ranges == "corrected" for n in members)
        return (i, kws, tuple(members), _frozen(f.range_model) if corrected else ())

    def cached(self, i: int, f: Fit, members: Sequence[int]) -> list[dict[str, Any]] | None:
        return self.done.get(self.key(i, f, members)) if self.memo else None

    def __call__(self, i: int, f: Fit, members: Sequence[int]) -> list[dict[str, Any]]:
        key = self.key(i, f, members)
        if self.memo and key in self.done:
            return self.done[key]
        kws = [load_kwargs(self.cands[n][1], f) for n in members]
        distinct: dict[tuple, SlamLog] = {}
        for kw in kws:
            if _frozen(kw) not in distinct:
                distinct[_frozen(kw)] = self.load(i, kw)
        logs = [distinct[_frozen(kw)] for kw in kws]
        controls = None
        if len(distinct) > 1:
            for other in distinct.values():
                if not _same_steps(logs[0], other):
                    levels = sorted({self.cands[n][1].execution for n in members})
                    raise ValueError(
                        f"groups: the execution levels {levels} give log {i} different steps or readings "
                        "(another delay): give each its own group"
                    )
            controls = np.stack([lg.controls for lg in logs])  # (B, T, 2)
        settings = [candidate_settings(self.cands[n][1], VALUE_SETS[self.cands[n][2]], f) for n in members]
        ekf, bkw = batch_filter(settings)
        with torch.inference_mode():
            results = replay_batch(logs[0], ekf, len(members), controls=controls, **bkw)
        rows = [{k: replay_metrics(lg, r).get(k) for k in SCORE_KEYS} for lg, r in zip(logs, results)]
        self.count += 1
        if self.memo:
            self.done[key] = rows
        if self.progress is not None:
            levels = "+".join(dict.fromkeys(self.cands[n][1].execution for n in members))
            error = self.cands[members[0]][1].error
            self.progress(f"log {i}, group {levels}/{error}, {len(members)} filters")
        return rows


def _best_by_structure(cands: list[tuple[int, Structure, int]], objectives: np.ndarray) -> dict[str, float]:
    best: dict[str, float] = {}
    for m, (_, s, _) in enumerate(cands):
        best[s.name] = min(best.get(s.name, math.inf), float(objectives[m]))
    return best


def _search_space(
    groups: Sequence[Group],
) -> tuple[list[tuple[int, Structure, int]], dict[int, list[int]], np.ndarray, dict[str, Any]]:
    """``(candidates, {group: its candidates' indices}, (N,) complexity, the result's head)`` of a search
    over ``groups``."""
    cands = _candidates(groups)
    by_group: dict[int, list[int]] = {}
    for n, (g, _, _) in enumerate(cands):
        by_group.setdefault(g, []).append(n)
    complexity = np.array([c[1].complexity for c in cands])
    head = {
        "candidates": [{"group": g, "structure": asdict(s), "values": v} for g, s, v in cands],
        "value_sets": [dict(v) for v in VALUE_SETS],
    }
    return cands, by_group, complexity, head


def _choose_fold(
    per_log: np.ndarray, complexity: np.ndarray, preferred: np.ndarray | None = None
) -> tuple[np.ndarray, int]:
    """``(objectives (N,), choice)`` of a fold from its ``(N, logs)`` scores: the worst log is the
    objective, the mean (a diverged replay counted as 1e9) breaks ties (:func:`choose`)."""
    objectives = per_log.max(axis=1)
    means = np.where(np.isfinite(per_log), per_log, 1e9).mean(axis=1)
    return objectives, choose(objectives, means, complexity, preferred=preferred)


def _fold_record(
    cands: list[tuple[int, Structure, int]],
    held: int | None,
    train: tuple[int, ...],
    f: Fit,
    objectives: np.ndarray,
    n: int,
    scores: tuple[str, list[dict[str, Any]]],
    held_metrics: dict[str, Any] | None,
    inner: list[dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """One fold's entry of the result: the choice ``n`` and what it scored (``scores``: the key and the
    choice's metrics per training log; ``inner``: the inner folds, where there are)."""
    _, structure, v = cands[n]
    return {
        "held_out": held,
        "train": list(train),
        "fit": asdict(f),
        **({} if inner is None else {"inner_folds": inner}),
        "objectives": objectives.tolist(),
        "choice": n,
        "structure": asdict(structure),
        "structure_name": structure.name,
        "complexity": structure.complexity,
        "values": v,
        "train_objective": float(objectives[n]),
        scores[0]: dict(zip(map(str, train), scores[1])),
        "held_out_metrics": held_metrics,
        "best_by_structure": _best_by_structure(cands, objectives),
    }


def nested_leave_one_log_out(
    num_logs: int,
    fit: Callable[[tuple[int, ...]], Fit],
    load: Callable[[int, dict[str, Any]], SlamLog],
    *,
    progress: Callable[[str], None] | None = None,
    groups: Sequence[Group] = GROUPS,
    on_fold: Callable[[dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """The registered protocol for every fold (one log held out) and the fold "all" (trained on all).

    A candidate's objective is its worst score on the fold's training logs, replayed with the fits made
    on those same logs (in sample; :func:`nested_inner_leave_one_log_out` scores each training log held
    out from the fits instead).

    Args:
        num_logs: ``K``.
        fit: ``fit(train)`` -> :class:`Fit` on the training logs ``train`` only.
        load: ``load(i, kwargs)`` -> log ``i`` converted with the loader keyword arguments ``kwargs``.
        progress: called with a line of text after each batched replay.
        groups: the loading groups (default :data:`GROUPS`; a test may pass fewer).
        on_fold: called with the result so far after each fold (e.g. to save it).

    The fold "all" runs first (it gives the defaults), then the folds holding out log 0, 1, ...

    Returns:
        ``{"candidates": [{"group", "structure", "values"}], "folds": [{"held_out", "train", "fit",
        "objectives" (N,), "choice", "structure", "values", "train_scores" {log: metrics},
        "held_out_metrics" or None, "best_by_structure" {name: objective}}]}``; the last fold is "all"
        (``held_out`` None), whatever order they ran in.
    """
    cands, by_group, complexity, head = _search_space(groups)
    replays = _Replays(cands, load, progress)
    folds: list[dict[str, Any]] = []
    for held in [None, *range(num_logs)]:
        train = tuple(i for i in range(num_logs) if i != held)
        f = fit(train)
        per_log = np.full((len(cands), len(train)), math.inf)
        metrics: dict[int, list[dict[str, Any]]] = {n: [] for n in range(len(cands))}
        for members in by_group.values():
            for col, i in enumerate(train):
                rows = replays(i, f, members)
                for n, m in zip(members, rows):
                    per_log[n, col] = _score(m)
                    metrics[n].append(m)
        objectives, n = _choose_fold(per_log, complexity)
        g, structure, v = cands[n]
        held_metrics = None
        if held is not None:  # the held-out log: the chosen candidate alone, after the choice
            shared = replays.cached(held, f, by_group[g])  # replayed for another fold with the same fit
            held_metrics = shared[by_group[g].index(n)] if shared is not None else replays(held, f, [n])[0]
        folds.append(
            _fold_record(cands, held, train, f, objectives, n, ("train_scores", metrics[n]), held_metrics)
        )
        if progress is not None:
            progress(f"fold held out {held}: {structure.name} values V{v}, objective {objectives[n]:.3f}")
        if on_fold is not None:
            on_fold({**head, "folds": [*folds[1:], folds[0]]})  # the fold "all" last
    return {**head, "folds": [*folds[1:], folds[0]]}


def nested_inner_leave_one_log_out(
    num_logs: int,
    fit: Callable[[tuple[int, ...]], Fit],
    load: Callable[[int, dict[str, Any]], SlamLog],
    *,
    progress: Callable[[str], None] | None = None,
    groups: Sequence[Group] = INNER_GROUPS,
    on_fold: Callable[[dict[str, Any]], None] | None = None,
    memo: bool = True,
    tie_break: str = "simpler",
) -> dict[str, Any]:
    """The nested protocol with an inner leave-one-log-out in each fold (the registration:
    docs/research/2026-12-25-nested-lolo-inner.md).

    For the fold with training logs ``L`` (held out ``h``; the fold "all": ``L`` every log), a candidate's
    objective is its worst score over the inner folds ``j`` in ``L``: fitted (:class:`Fit`) on
    ``L \\ {j}``, replayed and scored on ``j``. The choice (:func:`choose`; the mean over the inner folds
    breaks ties as the mean training score did) is then replayed on ``h`` with the fit on ``L``. No
    replay is scored on a log its fit saw; nothing of ``h`` is read before its held-out replay.

    Replays are memoised (:class:`_Replays`): the fold "all"'s inner folds (fits on ``K - 1`` logs) are the
    other folds' held-out replays, and a group that fits nothing is replayed once per log. ``memo=False``
    replays everything (and refits every training set) anew, for the tests.

    Args:
        as :func:`nested_leave_one_log_out`; ``groups`` default :data:`INNER_GROUPS`.
        tie_break: ``"simpler"`` (the registration's rule 4) or ``"recovery"`` (the amendment of
            docs/research/2026-12-25-replay-safety-rule.md: among the tied, the candidates with the
            lost-lock rule on first, then rule 4: a safety rule that never fires on the training logs
            costs nothing there and is what protects an unseen log).

    Returns:
        As :func:`nested_leave_one_log_out` with ``"objective": "inner"`` and ``"batched_replays"``; each
        fold has ``"inner_folds"`` ``[{"held_out" j, "train", "fit"}]``, ``"inner_scores"`` {j: the
        choice's metrics on j} (in place of ``"train_scores"``) and ``"fit"`` the fit on ``L`` (the fold
        "all": the defaults' fit on every log).
    """
    if tie_break not in TIE_BREAKS:
        raise ValueError(f"tie_break: must be one of {', '.join(TIE_BREAKS)}, got {tie_break!r}")
    cands, by_group, complexity, space = _search_space(groups)
    preferred = np.array([s.recovery for _, s, _ in cands]) if tie_break == "recovery" else None
    replays = _Replays(cands, load, progress, memo=memo)
    fits: dict[tuple[int, ...], Fit] = {}

    def fitted(train: tuple[int, ...]) -> Fit:
        if not memo or train not in fits:
            fits[train] = fit(train)
        return fits[train]

    folds: list[dict[str, Any]] = []
    head: dict[str, Any] = {"objective": "inner", "tie_break": tie_break, **space}
    for held in [None, *range(num_logs)]:
        train = tuple(i for i in range(num_logs) if i != held)
        per_fold = np.full((len(cands), len(train)), math.inf)
        metrics: dict[int, list[dict[str, Any]]] = {n: [] for n in range(len(cands))}
        inner = []
        for col, j in enumerate(train):  # inner fold j: fitted on train \ {j}, scored on j
            sub = tuple(i for i in train if i != j)
            f = fitted(sub)
            inner.append({"held_out": j, "train": list(sub), "fit": asdict(f)})
            for members in by_group.values():
                for n, m in zip(members, replays(j, f, members)):
                    per_fold[n, col] = _score(m)
                    metrics[n].append(m)
        objectives, n = _choose_fold(per_fold, complexity, preferred)
        g, structure, v = cands[n]
        f = fitted(train)
        held_metrics = None
        if held is not None:  # after the choice: the fold "all"'s inner fold j = held, memoised
            held_metrics = replays(held, f, by_group[g])[by_group[g].index(n)]
        scores = ("inner_scores", metrics[n])
        folds.append(_fold_record(cands, held, train, f, objectives, n, scores, held_metrics, inner))
        if progress is not None:
            progress(
                f"fold held out {held}: {structure.name} values V{v}, inner objective {objectives[n]:.3f} "
                f"({replays.count} batched replays so far)"
            )
        if on_fold is not None:
            on_fold({**head, "batched_replays": replays.count, "folds": [*folds[1:], folds[0]]})
    return {**head, "batched_replays": replays.count, "folds": [*folds[1:], folds[0]]}


def _sig(v: float, digits: int = 3) -> float:
    return float(f"{v:.{digits}g}")


def replay_overrides(
    fold: dict[str, Any], value_sets: Sequence[dict[str, Any]] = VALUE_SETS
) -> dict[str, Any]:
    """A fold's choice as ``train/replay.py`` keys (``dataset.*`` of conf/dataset/mrclam.yaml and
    ``gate_prob``): its structure, its value set, its fits rounded to 3 significant digits (neutral values
    where a part is off)."""
    s = Structure(**fold["structure"])
    v = value_sets[fold["values"]]
    odo = load_kwargs(s, Fit(**fold["fit"])) if s.execution.startswith("full") else {}
    out: dict[str, Any] = {
        "dataset.odometry_delay": _sig(odo.get("odometry_delay", 0.0)),
        "dataset.odometry_scale": [_sig(x) for x in odo.get("odometry_scale", [1.0, 1.0])],
        "dataset.odometry_turn_slowdown": _sig(odo.get("odometry_turn_slowdown", 0.0)),
        "dataset.odometry_drift": _sig(odo.get("odometry_drift", 0.0)),
    }
    if s.execution == "delay":
        out["dataset.odometry_delay"] = _sig(fold["fit"]["odometry"]["odometry_delay"])
    rng = fold["fit"]["range_model"] if s.ranges == "corrected" else {}
    out["dataset.range_offset"] = _sig(rng.get("range_offset", 0.0))
    out["dataset.range_bearing_sq"] = _sig(rng.get("range_bearing_sq", 0.0))
    out["dataset.error"] = s.error
    for k in NOISE_KEYS:
        out[f"dataset.{k}"] = _sig(v[k])
    out["dataset.init_noise_scale"] = v["init_noise_scale"]
    out["gate_prob"] = v["gate_prob"]
    on = s.states != "off"
    out["dataset.heading_bias.initial_std"] = BIAS["heading_bias.initial_std"] if on else None
    out["dataset.heading_bias.walk"] = BIAS["heading_bias.walk"] if on else 0.0
    turn = s.states == "bias+turn"
    out["dataset.heading_bias.turn_scale_std"] = TURN_SCALE["heading_bias.turn_scale_std"] if turn else None
    out["dataset.heading_bias.turn_scale_walk"] = TURN_SCALE["heading_bias.turn_scale_walk"] if turn else 0.0
    out["dataset.recovery.gated_run"] = RECOVERY["recovery.gated_run"] if s.recovery else None
    out["dataset.recovery.position_std"] = RECOVERY["recovery.position_std"]
    out["dataset.recovery.heading_std"] = RECOVERY["recovery.heading_std"]
    return out


def _override(v: Any) -> str:
    if v is None:
        return "null"
    if isinstance(v, list):
        return "[" + ",".join(f"{x:g}" for x in v) + "]"
    return v if isinstance(v, str) else f"{v:g}"


def _f(v: Any, digits: int = 3) -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{digits}f}"


def nested_tables(res: dict[str, Any], names: Sequence[str]) -> str:
    """The Markdown tables of the registration's report from :func:`nested_leave_one_log_out`'s result."""
    vs = res["value_sets"]
    inner = res.get("objective") == "inner"
    what = "inner held-out objective [m]" if inner else "objective on the training logs [m]"
    out = [
        "Nested leave-one-log-out (structure and values chosen on the other logs, scored on the held-out one"
        + (
            "; each fold's objective by an inner leave-one-log-out over its training logs):"
            if inner
            else "):"
        ),
        "",
        "| held-out log | pose RMSE [m] | landmark RMSE [m] | landmark aligned [m] | pose NEES | dead reckoning [m] "
        f"| pose / dead reckoning | lost lock | recoveries | gated | structure chosen | values | {what} |",
        "| --- |" + " --- |" * 12,
    ]
    held = [f for f in res["folds"] if f["held_out"] is not None]
    for f in held:
        m = f["held_out_metrics"]
        ratio = m["pose_rmse_m"] / m["dead_reckoning_pose_rmse_m"] if m.get("pose_rmse_m") else None
        out.append(
            f"| {names[f['held_out']]} | {_f(m['pose_rmse_m'])} | {_f(m['landmark_rmse_m'])} | "
            f"{_f(m.get('landmark_rmse_aligned_m'))} | {_f(m['pose_nees_mean'], 1)} | "
            f"{_f(m['dead_reckoning_pose_rmse_m'])} | {_f(ratio, 2)} | {m.get('lost_lock_detections', '-')} | "
            f"{m['recovery_triggers']} | "
            f"{m['measurements_gated']} | {f['structure_name']} | V{f['values']} | {f['train_objective']:.3f} |"
        )
    if held:
        pose = [f["held_out_metrics"]["pose_rmse_m"] for f in held]
        lm = [f["held_out_metrics"]["landmark_rmse_m"] for f in held]
        out += [
            "",
            f"Held out: pose RMSE median {np.median(pose):.3f} m, worst {max(pose):.3f} m; landmark RMSE median "
            f"{np.median(lm):.3f} m, worst {max(lm):.3f} m.",
        ]
    worst = "worst inner held-out log" if inner else "worst training log"
    out += [
        "",
        f"Best objective ({worst}, max(pose, landmark) RMSE [m]) of each structure, per fold "
        "(the column head is the held-out log):",
        "",
    ]
    heads = [names[f["held_out"]] if f["held_out"] is not None else "all logs" for f in res["folds"]]
    out.append("| structure | " + " | ".join(heads) + " |")
    out.append("| --- |" + " --- |" * len(heads))
    for s in res["folds"][0]["best_by_structure"]:
        out.append(f"| {s} | " + " | ".join(_f(f["best_by_structure"][s]) for f in res["folds"]) + " |")
    out += [
        "",
        "Value sets:",
        "",
        "| set | " + " | ".join(NOISE_KEYS) + " |",
        "| --- |" + " --- |" * len(NOISE_KEYS),
    ]
    for n, v in enumerate(vs):
        out.append(f"| V{n} | " + " | ".join(f"{v[k]:.3g}" for k in NOISE_KEYS) + " |")
    last = res["folds"][-1]
    out += [
        "",
        f"The fold of all logs chooses **{last['structure_name']}** with values V{last['values']} "
        f"(objective {last['train_objective']:.3f} m); fitted on all logs: {last['fit']}.",
    ]
    over = replay_overrides(last, vs)
    out += [
        "",
        "As `train/replay.py` overrides (the defaults of conf/dataset/mrclam.yaml and gate_prob):",
        "",
        "    " + " ".join(f"{k}={_override(x)}" for k, x in over.items()),
    ]
    return "\n".join(out) + "\n"
