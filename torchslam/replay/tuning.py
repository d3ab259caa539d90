"""Choosing replay settings across recorded logs: a search space, batched scoring, leave-one-log-out.

The numerical core of ``train/replay_lolo.py`` (protocol and results: ``docs/replay.md``). A *candidate*
is a dict of replay settings (:data:`SEARCH_SPACE` names them); :func:`score_candidates` replays many
candidates at once on each log (one batched filter per log and loading group, :func:`batch_filter`) and
returns their errors; :func:`objective` and :func:`select` implement the selection rule, and
:func:`leave_one_log_out` the protocol. Nothing here reads files: the caller passes, per fold, a loader
``load(log_index, max_period) -> SlamLog`` (the logs converted with what that fold fitted on its training
logs: the odometry model of :mod:`torchslam.datasets.mrclam_odometry`).

Example:
    >>> import numpy as np
    >>> scores = np.array([[[0.2, 0.3], [0.5, 0.1]],    # candidate 0: (pose, landmark) RMSE on logs 0, 1
    ...                    [[0.25, 0.2], [0.3, 0.3]]])  # candidate 1
    >>> objective(scores, [0, 1]).tolist()               # max over the logs of max(pose, landmark)
    [0.5, 0.3]
    >>> select(scores, [0])                              # chosen on log 0 alone
    1
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch
from torch import Tensor

from ..datasets.log import SlamLog
from ..ekf import EKFSLAM
from ..motion import MotionModel
from ..sensor import RangeBearingSensor
from .engine import HeadingBias, Recovery, replay_batch
from .metrics import replay_metrics

__all__ = [
    "METRICS",
    "OPTIONS",
    "SEARCH_SPACE",
    "BatchMotionModel",
    "BatchRangeBearingSensor",
    "batch_filter",
    "leave_one_log_out",
    "objective",
    "perturb",
    "rank_keys",
    "round_candidate",
    "sample_candidates",
    "score_candidates",
    "select",
]

# name -> (kind, range or levels): "log" log-uniform on [lo, hi], "uniform" on [lo, hi], "choice" of levels
SEARCH_SPACE: dict[str, tuple[str, Any]] = {
    "motion.sigma_trans": ("log", (0.01, 0.5)),  # [m/m]
    "motion.sigma_theta": ("log", (0.02, 1.0)),  # [rad/rad]
    "motion.floor_trans": ("log", (1e-4, 1e-2)),  # [m] per control step
    "motion.floor_theta": ("log", (1e-3, 5e-2)),  # [rad] per control step
    "sensor.sigma_range": ("log", (0.05, 1.0)),  # [m]
    "sensor.sigma_bearing": ("log", (0.005, 0.2)),  # [rad]
    "max_period": ("choice", (0.1,)),  # [s] control period (0.2 was searched once: no fold chose it)
    "gate_prob": ("choice", (None, 0.999, 0.99999)),  # chi-square(2) gate; None: off
    # the replay's two filter options (torchslam.replay.engine); initial_std and walk are drawn for
    # every candidate and used only where heading_bias is on
    "heading_bias": ("choice", (False, True)),
    "heading_bias.initial_std": ("log", (3e-4, 1e-2)),  # [rad/s] prior std of the bias
    "heading_bias.walk": ("log", (1e-6, 1e-3)),  # [rad/s per sqrt(s)] random walk of the bias
    "init_noise_scale": ("log", (1.0, 4.0)),  # factor on the std of a landmark's initialising reading
}
# the filter options: drawn (and perturbed) with a numpy generator of their own, default_rng([seed, 3]),
# so that adding them left every other setting of candidate n as it was (earlier runs stay comparable)
OPTIONS = ("heading_bias", "heading_bias.initial_std", "heading_bias.walk", "init_noise_scale")
OPTIONS_STREAM = 3
LOADING = ("max_period",)  # the settings that change the log itself
# the odometry scale and delay are not searched: each fold fits the odometry model (docs/replay.md)
METRICS = ("pose_rmse_m", "landmark_rmse_m", "pose_nees_mean", "heading_rmse_rad")
RULES = ("worst", "targets")  # the selection rules of rank_keys
TARGET = 0.3  # [m] the per-log target for pose and landmark RMSE (docs/replay.md)


class BatchMotionModel(MotionModel):
    """:class:`MotionModel` with one value of each noise parameter per filter: buffers ``(B,)``.

    ``std = sigma[b] * |u| + floor[b]`` for filter ``b`` (eqs. 5-6 of :mod:`torchslam.motion`).
    """

    def noise_std(self, control: Tensor) -> Tensor:
        """``(B, 2)`` std of (d_trans, d_theta) of each filter's control ``(B, 2)``."""
        sigma = torch.stack((self.sigma_trans, self.sigma_theta), -1).to(control)
        floor = torch.stack((self.floor_trans, self.floor_theta), -1).to(control)
        return sigma * control.abs() + floor


class BatchRangeBearingSensor(RangeBearingSensor):
    """:class:`RangeBearingSensor` (constant noise model) with one noise value per filter: ``(B,)``."""

    def unit_cov(self, like: Tensor) -> Tensor:
        """``(B, 2, 2)`` ``diag(sigma_range[b]^2, sigma_bearing[b]^2)``."""
        return torch.diag_embed(torch.stack((self.sigma_range, self.sigma_bearing), -1).square()).to(like)


def batch_filter(candidates: Sequence[dict[str, Any]]) -> tuple[EKFSLAM, dict[str, Any]]:
    """One batched filter for ``B = len(candidates)`` candidates, and the rest of their settings as
    keyword arguments of :func:`torchslam.replay.replay_batch`.

    Filter ``b`` has candidate ``b``'s motion and sensor noise and gate (the torch backend: the compiled
    kernels take one noise value) and the candidates' ``error`` (the same for all; ``"additive"`` where
    absent); the keywords give it control scales ``odometry_scale_trans``,
    ``odometry_scale_theta`` where the candidate has them (1 otherwise), its heading-bias state (where
    ``heading_bias`` is true; with ``heading_bias.turn_scale_std`` the turn-scale state too),
    ``init_noise_scale`` (1 where absent) and, where a candidate has ``recovery`` true, the lost-lock rule
    (``recovery.gated_run``, ``recovery.position_std``, ``recovery.heading_std``); where a candidate has
    ``range_offset`` or ``range_bearing_sq``, the range correction per filter (``range_max_bearing`` 0.6
    where absent). The loading settings
    (:data:`LOADING`) must be the same for all, and ``init_noise_scale`` all 1 or none
    (:func:`score_candidates` groups them so).

    Example:
        >>> ekf, kw = batch_filter(sample_candidates(3, seed=0))
        >>> sorted(kw), tuple(kw["control_scale"].shape)
        (['control_scale', 'heading_bias', 'init_noise_scale'], (3, 2))
    """

    def col(key: str, default: float | None = None) -> Tensor:
        return torch.tensor([float(c.get(key, default)) for c in candidates], dtype=torch.float64)

    motion = BatchMotionModel(
        *(col(f"motion.{k}") for k in ("sigma_trans", "sigma_theta", "floor_trans", "floor_theta"))
    )
    sensor = BatchRangeBearingSensor(col("sensor.sigma_range"), col("sensor.sigma_bearing"))
    errors = {(c.get("error", "additive"), c.get("retraction", "additive")) for c in candidates}
    if len(errors) != 1:
        raise ValueError(
            f"error: a batch's candidates must share the filter's error and retraction, got {sorted(errors)}"
        )
    error, retraction = errors.pop()
    ekf = EKFSLAM(motion, sensor, backend="torch", error=error, retraction=retraction)
    # per-filter chi-square(2) threshold -2 ln(1 - p) (inf: no gate), as EKFSLAM computes it for one value
    ekf.gate_threshold = torch.tensor(
        [math.inf if c["gate_prob"] is None else -2.0 * math.log(1.0 - c["gate_prob"]) for c in candidates],
        dtype=torch.float64,
    )
    scale = torch.stack((col("odometry_scale_trans", 1.0), col("odometry_scale_theta", 1.0)), -1)
    bias = [
        HeadingBias(
            c["heading_bias.initial_std"],
            c["heading_bias.walk"],
            c.get("heading_bias.turn_scale_std"),
            c.get("heading_bias.turn_scale_walk", 0.0),
        )
        if c.get("heading_bias")
        else None
        for c in candidates
    ]
    init = [float(c.get("init_noise_scale", 1.0)) for c in candidates]
    kw = {"control_scale": scale, "heading_bias": bias, "init_noise_scale": init}
    if any(c.get("range_offset", 0.0) or c.get("range_bearing_sq", 0.0) for c in candidates):
        kw["range_correction"] = torch.stack(  # per filter: each range / (1 + a + b min(|beta|, max)^2)
            (col("range_offset", 0.0), col("range_bearing_sq", 0.0), col("range_max_bearing", 0.6)), -1
        )
    if any(c.get("recovery") for c in candidates):  # the lost-lock rule where a candidate has it on
        kw["recovery"] = [
            Recovery(c["recovery.gated_run"], c["recovery.position_std"], c["recovery.heading_std"])
            if c.get("recovery")
            else None
            for c in candidates
        ]
    return ekf, kw


def _draw(rng: np.random.Generator, kind: str, spec: Any) -> Any:
    """One value of a :data:`SEARCH_SPACE` entry."""
    if kind == "log":
        return float(np.exp(rng.uniform(math.log(spec[0]), math.log(spec[1]))))
    if kind == "uniform":
        return float(rng.uniform(*spec))
    return spec[int(rng.integers(len(spec)))]


def sample_candidates(n: int, seed: int) -> list[dict[str, Any]]:
    """``n`` candidates drawn independently from :data:`SEARCH_SPACE`: the settings not in
    :data:`OPTIONS` from numpy's ``default_rng(seed)``, in the table's order, candidate after candidate (the
    same values as before the options were added); those in :data:`OPTIONS` from ``default_rng([seed, 3])``, the
    same way (the bias's two values drawn whether it is on or not)."""
    rng, rng_options = np.random.default_rng(seed), np.random.default_rng([seed, OPTIONS_STREAM])
    out = []
    for _ in range(n):
        c: dict[str, Any] = {}
        for name, (kind, spec) in SEARCH_SPACE.items():
            c[name] = _draw(rng_options if name in OPTIONS else rng, kind, spec)
        out.append(c)
    return out


def perturb(center: dict[str, Any], n: int, seed: int, *, factor: float = 1.5, shift: float = 0.03):
    """``n`` neighbours of ``center``: each log-uniform value times ``exp(U(-ln factor, ln factor))``, each
    uniform one plus ``U(-shift, shift)``; the choices are kept. Draws as in :func:`sample_candidates`:
    :data:`OPTIONS` from ``default_rng([seed, 3])``, the rest from ``default_rng(seed)``."""
    rng, rng_options = np.random.default_rng(seed), np.random.default_rng([seed, OPTIONS_STREAM])
    out = []
    for _ in range(n):
        c = dict(center)
        for name, (kind, _) in SEARCH_SPACE.items():
            r = rng_options if name in OPTIONS else rng
            if kind == "log":
                c[name] = float(center[name] * math.exp(r.uniform(-math.log(factor), math.log(factor))))
            elif kind == "uniform":
                c[name] = float(center[name] + r.uniform(-shift, shift))
        out.append(c)
    return out


def round_candidate(c: dict[str, Any], digits: int = 2) -> dict[str, Any]:
    """The candidate's continuous values rounded to ``digits`` significant digits (choices unchanged)."""
    out = dict(c)
    for name, (kind, _) in SEARCH_SPACE.items():
        if kind != "choice":
            out[name] = float(f"{c[name]:.{digits}g}")
    return out


_TASK: dict[str, Any] = {}  # the candidates and loader of the current score_candidates call (forked workers)


def _score_chunk(task: tuple[tuple, int, list[int]]) -> tuple[list[int], int, np.ndarray]:
    """Replay candidates ``idx`` (one loading group ``key``) on log ``i``: ``(idx, i, (len(idx), M))``."""
    key, i, idx = task
    log = _TASK["load"](i, *key[: len(LOADING)])
    ekf, kw = batch_filter([_TASK["candidates"][n] for n in idx])
    with torch.inference_mode():
        results = replay_batch(log, ekf, len(idx), **kw)
    out = np.full((len(idx), len(METRICS)), np.nan)
    for row, res in enumerate(results):
        m = replay_metrics(log, res)
        out[row] = [np.nan if m.get(k) is None else m[k] for k in METRICS]
    return idx, i, out


def score_candidates(
    candidates: Sequence[dict[str, Any]],
    load: Callable[..., SlamLog],
    num_logs: int,
    *,
    chunk: int = 128,
    workers: int = 1,
    progress: Callable[[str], None] | None = None,
) -> np.ndarray:
    """Replay every candidate on every log.

    Args:
        candidates: ``N`` candidates (keys of :data:`SEARCH_SPACE`).
        load: ``load(i, *[candidate[k] for k in LOADING])`` -> log ``i`` loaded with those settings.
        num_logs: ``K``.
        chunk: most filters per batched replay.
        workers: processes (forked, one torch thread each) sharing the batched replays.
        progress: called with a line of text after each batched replay.

    Returns:
        ``(N, K, len(METRICS))`` float64 (NaN where a metric is undefined, e.g. a diverged filter). The
        result does not depend on ``chunk`` or ``workers`` beyond float64 round-off (relative ~1e-14: a
        batched BLAS kernel may sum in another order for another batch size or thread count, and which
        order depends on the CPU); the same ``chunk`` and ``workers`` on the same machine repeat it bitwise.
    """
    out = np.full((len(candidates), num_logs, len(METRICS)), np.nan)
    groups: dict[tuple, list[int]] = {}
    for n, c in enumerate(candidates):
        # one batch per loading settings, update order (init_noise_scale 1 or not: torchslam.replay) and
        # filter error and retraction
        key = (
            *(c[k] for k in LOADING),
            float(c.get("init_noise_scale", 1.0)) == 1.0,
            c.get("error", "additive"),
            c.get("retraction", "additive"),
        )
        groups.setdefault(key, []).append(n)
    tasks = [
        (key, i, members[start : start + chunk])
        for key, members in groups.items()
        for i in range(num_logs)
        for start in range(0, len(members), chunk)
    ]
    _TASK.update(load=load, candidates=list(candidates))
    try:
        if workers > 1 and len(tasks) > 1:
            import multiprocessing

            with multiprocessing.get_context("fork").Pool(workers) as pool:
                done = pool.imap_unordered(_score_chunk, tasks)
                for idx, i, rows in done:
                    out[idx, i] = rows
                    if progress is not None:
                        progress(f"log {i}: {len(idx)} candidates")
        else:
            for task in tasks:
                idx, i, rows = _score_chunk(task)
                out[idx, i] = rows
                if progress is not None:
                    progress(f"{dict(zip(LOADING, task[0]))} log {i}: {len(idx)} candidates")
    finally:
        _TASK.clear()
    return out


def _per_log(scores: np.ndarray, logs: Sequence[int]) -> np.ndarray:
    """``(N, len(logs))`` ``max(pose RMSE, landmark RMSE)`` per log, NaN as infinitely bad."""
    per_log = np.max(scores[:, list(logs), :2], axis=-1)
    return np.where(np.isfinite(per_log), per_log, np.inf)


def objective(scores: np.ndarray, logs: Sequence[int]) -> np.ndarray:
    """``(N,)`` the selection objective of rule ``"worst"``: the largest, over ``logs``, of ``max(pose RMSE,
    landmark RMSE)`` (``scores (N, K, >=2)`` as from :func:`score_candidates`); NaN counts as infinitely
    bad."""
    return _per_log(scores, logs).max(axis=1)


def rank_keys(scores: np.ndarray, logs: Sequence[int], rule: str = "worst") -> list[np.ndarray]:
    """The selection rule's keys on ``logs``, most significant first, each ``(N,)`` (smaller is better),
    with ``s`` the per-log ``max(pose, landmark)`` RMSE:

    * ``"worst"``: the largest ``s`` (:func:`objective`), then the mean ``s``;
    * ``"targets"``: the number of logs with ``s >= TARGET`` (the per-log target),
      then the median ``s`` (its median target), then the largest, then the mean.
    """
    per_log = _per_log(scores, logs)
    if rule == "worst":
        return [per_log.max(axis=1), per_log.mean(axis=1)]
    if rule == "targets":
        misses = (per_log >= TARGET).sum(axis=1).astype(float)
        return [misses, np.median(per_log, axis=1), per_log.max(axis=1), per_log.mean(axis=1)]
    raise ValueError(f"rule: must be one of {', '.join(map(repr, RULES))}, got {rule!r}")


def select(
    scores: np.ndarray, logs: Sequence[int], among: Sequence[int] | None = None, rule: str = "worst"
) -> int:
    """The candidate (index into ``scores``) that is best by :func:`rank_keys` on ``logs``, remaining ties
    broken by index; only ``among`` if given."""
    idx = np.arange(scores.shape[0]) if among is None else np.asarray(among)
    keys = rank_keys(scores[idx], logs, rule)
    order = np.lexsort((idx, *reversed(keys)))
    return int(idx[order[0]])


def leave_one_log_out(
    stage1: Sequence[dict[str, Any]],
    loader: Callable[[tuple[int, ...]], Callable[..., SlamLog]],
    num_logs: int,
    *,
    neighbours: int,
    seed: int,
    chunk: int = 128,
    workers: int = 1,
    progress: Callable[[str], None] | None = None,
    rule: str = "worst",
    stage1_scores: Sequence[np.ndarray] | None = None,
) -> dict[str, Any]:
    """The two-stage protocol of ``docs/replay.md`` for every fold and for all logs together.

    For each fold (held-out log ``i``: trained on the others) and for the fold "all" (trained on every
    log), ``loader(train)`` gives the loader of the logs converted with what was fitted on the training
    logs ``train`` alone; stage 1 scores ``stage1`` on every log so converted, stage 2 ``neighbours``
    :func:`perturb` neighbours of the stage-1 winner (seed ``seed + fold``), and the fold's choice is the
    winner of stage 1 and its own neighbours on the training logs, by :func:`select` with ``rule``. The
    held-out log is scored too (read, never used to choose).

    ``stage1_scores``: optional, per fold, the ``(len(stage1), K, M)`` scores of ``stage1`` from an earlier
    run of the same loaders (the replays are deterministic); stage 1 is then not replayed, except its winner,
    whose scores must be the stored ones (to 1e-9; ``ValueError`` otherwise).

    Returns:
        ``{"folds": [{"held_out", "train", "candidates", "scores" (N_f, K, M), "stage1", "choice"}]}``,
        indices into the fold's own ``candidates`` (its stage 1, then its neighbours); the last fold is
        "all" (``held_out=None``).
    """
    kw = {"chunk": chunk, "workers": workers, "progress": progress}
    n1 = len(stage1)
    if stage1_scores is not None and len(stage1_scores) != num_logs + 1:
        raise ValueError(f"stage1_scores: one array per fold ({num_logs + 1}), got {len(stage1_scores)}")
    folds = []
    for f, held in enumerate([*range(num_logs), None]):
        train = tuple(i for i in range(num_logs) if i != held)
        load = loader(train)
        if stage1_scores is None:
            scores = score_candidates(stage1, load, num_logs, **kw)
        else:
            scores = np.asarray(stage1_scores[f], dtype=float)
            if scores.shape[:2] != (n1, num_logs):
                raise ValueError(f"stage1_scores[{f}]: expected ({n1}, {num_logs}, ...), got {scores.shape}")
        best = select(scores, train, rule=rule)
        if stage1_scores is not None:  # the stored scores must be what the winner replays to
            again = score_candidates([stage1[best]], load, num_logs, **kw)[0]
            if not np.allclose(again, scores[best], rtol=1e-9, atol=1e-12, equal_nan=True):
                raise ValueError(
                    f"stage1_scores[{f}]: candidate {best} replays to {again[:, :2].tolist()}, "
                    f"not the stored {scores[best, :, :2].tolist()}"
                )
        near = perturb(stage1[best], neighbours, seed + f)
        scores = np.concatenate((scores, score_candidates(near, load, num_logs, **kw)))
        choice = select(scores, train, [best, *range(n1, n1 + neighbours)], rule=rule)
        folds.append(
            {
                "held_out": held,
                "train": list(train),
                "candidates": [*stage1, *near],
                "scores": scores,
                "stage1": best,
                "choice": choice,
            }
        )
    return {"folds": folds}
