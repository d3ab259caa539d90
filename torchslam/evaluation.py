"""Evaluation of learned policies against the hand controller on common random numbers.

Every side (the learned policy ``rl``, the hand controller ``hand``, optionally a second policy
``baseline``) drives the *same* trials: the same start pose and belief, landmarks and waypoints, and the
same per-leg noise stream (:func:`torchslam.episodes.run_episodes`, one noise group per trial, seeded by
``(noise_seed, leg)``). Differences between sides are then due to the controllers alone, and evaluating
the hand controller against itself gives identical numbers (win rates exactly 0).

A trial is a start state of :func:`torchslam.mdp.sample_start_states` with ``N + K - 1`` waypoints: the
robot visits the first ``N`` (``eval.waypoints``) and a policy of horizon ``K`` always sees the next
``K``. A policy of horizon ``T < N`` is applied as the paper's iterated policy
(:func:`torchslam.episodes.policy_step`, ``iterate="receding"`` or ``"restart"``).

Metrics per trial (lower is better for the first three and their ``*_mapped`` variants; all at the end
of the trial unless per leg):

* ``pose_trace``: trace of the pose covariance [m^2 + rad^2];
* ``map_trace``: trace of the map covariance over all ``n`` landmarks of the paper's state, an unseen one
  counting with the world's prior trace ``2 size^2 / 12`` [m^2] (:func:`torchslam.map_metrics.map_trace`);
* ``map_sse``: sum of squared errors of all ``n`` landmark estimates, an unseen one estimated at the world
  centre [m^2] (:func:`torchslam.map_metrics.map_sse`);
* ``map_trace_mapped``, ``map_sse_mapped``: the same over the mapped (initialised) landmarks only, the
  earlier definitions, kept so older numbers reproduce (:class:`~torchslam.rollout.LegResult`'s fields;
  docs/evaluation.md);
* ``path_length_ratio``: true path length / the sum of straight-line leg lengths from the start through
  the waypoints [-];
* ``max_abs_turn_rad``: largest commanded heading change of one control step over the trial [rad];
* ``turn_per_m``: the sum of the absolute commanded heading changes over the trial per metre of true
  path [rad/m], a robust sharpness statistic (claim C3): one sharp step moves ``max_abs_turn_rad``, not
  this; a point turn of ``phi`` before a straight leg of length ``D`` gives ``|phi| / D``;
* ``pose_sq_error``: squared error of the estimated position against the truth [m^2] (what the position
  part of ``pose_trace`` claims to bound, on average);
* ``max_line_distance``: the largest distance of the true position from a leg's start-goal segment, over
  the trial's legs [m] (Sec. IV-D's corridor; with a corridor width ``w`` the summary also counts
  ``corridor_violations``, the mean number of legs per trial that went farther than ``w / 2``);
* ``pose_nees``: normalised estimation error squared of the pose, ``e^T P^-1 e`` with ``e`` the true
  minus the estimated pose (heading wrapped) and ``P`` the pose covariance; its mean is 3 for a
  consistent filter (Bar-Shalom, Li & Kirubarajan 2001, Sec. 5.4). Far above 3, the filter is
  overconfident and its covariance trace understates the error.

The win rate of side ``a`` over side ``b`` is the fraction of trials where ``a``'s final value is strictly
lower than ``b``'s; it is reported for the paper's three (:data:`WIN_METRICS`), their mapped-only variants
and ``pose_sq_error`` (:data:`COMPARED_METRICS`). Numerical core only: no config files, no file I/O, no
plotting; the world size comes from the caller (``world_size``, :attr:`TrialSettings.world`).
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import torch
from torch import Tensor

from .consistency import nees, pose_errors
from .episodes import run_episodes
from .map_metrics import map_sse, map_trace
from .mdp import StartStates, sample_start_states
from .noise import derive_seed
from .policy import Policy
from .rollout import LegResult, Simulator
from .world import WorldSettings, sample_waypoints

PAPER_METRICS = ("pose_trace", "map_trace", "map_sse", "path_length_ratio", "max_abs_turn_rad", "turn_per_m")
MAPPED_METRICS = ("map_trace_mapped", "map_sse_mapped")  # mapped landmarks only: the earlier definitions
CONSISTENCY_METRICS = ("pose_sq_error", "pose_nees")  # is the pose covariance believable?
CORRIDOR_METRICS = ("max_line_distance",)  # Sec. IV-D
METRICS = PAPER_METRICS + MAPPED_METRICS + CONSISTENCY_METRICS + CORRIDOR_METRICS
WIN_METRICS = ("pose_trace", "map_trace", "map_sse")  # the paper's win-rate metrics (Figs. 3b, 5), all n
# win rates in every comparison: the paper's, their mapped-only variants, the pose's truth check
COMPARED_METRICS = WIN_METRICS + MAPPED_METRICS + ("pose_sq_error",)


@dataclass(frozen=True)
class TrialSettings:
    """The test trials: how many, how long, in which world (plain values)."""

    trials: int = 300  # [-]
    waypoints: int = 4  # [-] legs per trial
    window: int = 1  # [-] waypoints a policy sees: the largest horizon among the sides
    world: WorldSettings = WorldSettings()

    def __post_init__(self) -> None:
        for name in ("trials", "waypoints", "window"):
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= 1):
                raise ValueError(f"{name}: must be an integer >= 1, got {v!r}")


def eval_seeds(seed: int) -> dict[str, int]:
    """Seeds of the test trials, of the look-ahead waypoints and of the noise, derived from the eval seed
    (never the training ones: training derives ``(seed, "states", t)`` and ``(seed, "noise", ...)``)."""
    return {
        "trials": derive_seed(seed, "eval", "trials"),
        "lookahead": derive_seed(seed, "eval", "lookahead"),
        "noise": derive_seed(seed, "eval", "noise"),
    }


def sample_trials(
    settings: TrialSettings, *, pose_cov: Tensor, seed: int, dtype: torch.dtype = torch.float64
) -> StartStates:
    """``settings.trials`` start states with ``waypoints + window - 1`` waypoints each.

    The start poses, beliefs, landmarks and the ``waypoints`` visited come from one stream, the
    ``window - 1`` look-ahead waypoints after them (seen by policies, never visited) from another, so the
    visited part of a trial depends only on ``seed``, ``trials``, ``waypoints`` and the world: policies of
    different horizons evaluated with the same seed see the same trials.
    """
    s = settings
    seeds = eval_seeds(seed)
    g = torch.Generator().manual_seed(seeds["trials"])
    st = sample_start_states(
        s.trials,
        num_waypoints=s.waypoints,
        world=s.world,
        pose_cov=pose_cov.double(),
        generator=g,
    )
    if s.window > 1:
        g = torch.Generator().manual_seed(seeds["lookahead"])
        extra = sample_waypoints(
            st.waypoints[:, -1],
            s.window - 1,
            s.world.min_travel,
            s.world.max_travel,
            s.world.size,
            generator=g,
        )
        st = st._replace(waypoints=torch.cat((st.waypoints, extra), dim=1))
    return st if dtype == torch.float64 else st.to(dtype=dtype)


class SideResult(NamedTuple):
    """One side's outcome on the trials.

    Attributes:
        legs: the :class:`~torchslam.rollout.LegResult` of every leg (with trajectories if recorded).
        per_trial: ``{metric: (B,)}`` for :data:`METRICS`.
        per_leg: ``{metric: (N, B)}``: uncertainties and SSE after leg ``n``, and the leg's own path
            length ratio and largest turn.
        reached: ``(N, B)`` bool, the leg ended at its goal (``False``: stopped by the step cap).
    """

    legs: list[LegResult]
    per_trial: dict[str, np.ndarray]
    per_leg: dict[str, np.ndarray]
    reached: np.ndarray


def straight_line_lengths(start: Tensor, waypoints: Tensor) -> Tensor:
    """``(N, B)`` straight-line length of every leg: start -> waypoint 1 -> ... -> waypoint N.

    Args:
        start: ``(B, 2)`` start positions [m].
        waypoints: ``(B, N, 2)`` the visited waypoints [m].
    """
    pts = torch.cat((start[:, None], waypoints), dim=1)
    return (pts[:, 1:] - pts[:, :-1]).square().sum(-1).sqrt().T


def pose_consistency(res: LegResult) -> tuple[Tensor, Tensor]:
    """``(B,)`` squared position error [m^2] and ``(B,)`` pose NEES at the end of a leg (module
    docstring), in float64; :func:`torchslam.consistency.nees` keeps a singular covariance (a noise-free
    run) finite."""
    e = pose_errors(res.true_pose, res.belief.mean[:, :3]).double()
    return e[:, :2].square().sum(-1), nees(e, res.belief.cov[:, :3, :3].double())


def side_metrics(legs: list[LegResult], trials: StartStates, *, world_size: float) -> SideResult:
    """Per-trial and per-leg metrics of one side's legs on ``trials`` (module docstring).

    Args:
        legs: the ``N`` legs of every trial, in order.
        trials: the ``B`` trials they ran on (``trials.landmarks (B, L, 2)``: the truth of ``map_sse``).
        world_size: side of the square world the landmarks were drawn in [m]: the prior of an unseen
            landmark in ``map_trace`` and ``map_sse`` (:func:`torchslam.world.landmark_prior`).
    """
    N = len(legs)

    def np_(x: Tensor) -> np.ndarray:
        return x.detach().double().cpu().numpy()

    straight = np_(straight_line_lengths(trials.true_pose[:, :2], trials.waypoints[:, :N]))  # (N, B)
    path = np.stack([np_(r.path_length) for r in legs])
    turn = np.stack([np_(r.max_abs_turn) for r in legs])
    total_turn = np.stack([np_(r.total_abs_turn) for r in legs])
    consistency = [pose_consistency(r) for r in legs]
    per_leg = {
        "pose_trace": np.stack([np_(r.pose_trace) for r in legs]),
        "map_trace": np.stack([np_(map_trace(r.belief, size=world_size)) for r in legs]),
        "map_sse": np.stack([np_(map_sse(r.belief, trials.landmarks, size=world_size)) for r in legs]),
        "map_trace_mapped": np.stack([np_(r.map_trace_mapped) for r in legs]),
        "map_sse_mapped": np.stack([np_(r.map_sse_mapped) for r in legs]),
        "path_length_ratio": path / straight,
        "max_abs_turn_rad": turn,
        "turn_per_m": total_turn / np.maximum(path, 1e-9),
        "pose_sq_error": np.stack([np_(c[0]) for c in consistency]),
        "pose_nees": np.stack([np_(c[1]) for c in consistency]),
        "max_line_distance": np.stack([np_(r.max_line_distance) for r in legs]),
    }
    per_trial = {m: v[-1] for m, v in per_leg.items()}  # after the last leg, except:
    per_trial["path_length_ratio"] = path.sum(0) / straight.sum(0)
    per_trial["max_abs_turn_rad"] = turn.max(0)
    per_trial["max_line_distance"] = per_leg["max_line_distance"].max(0)
    per_trial["turn_per_m"] = total_turn.sum(0) / np.maximum(path.sum(0), 1e-9)
    reached = np.stack([r.reached.detach().cpu().numpy() for r in legs])
    return SideResult(legs, per_trial, per_leg, reached)


def run_side(
    sim: Simulator,
    policy: Policy | None,
    trials: StartStates,
    *,
    num_legs: int,
    noise_seed: int,
    world_size: float,
    iterate: str = "receding",
    record: bool = False,
) -> SideResult:
    """Drive ``num_legs`` legs of every trial with ``policy`` (``None``: the hand controller);
    ``world_size`` [m] as in :func:`side_metrics`."""
    window = 1 if policy is None else policy.horizon
    with torch.no_grad():
        legs = run_episodes(
            sim,
            policy,
            true_pose=trials.true_pose,
            belief=trials.belief,
            landmarks=trials.landmarks,
            waypoints=trials.waypoints,
            num_legs=num_legs,
            window=window,
            noise_seed=noise_seed,
            iterate=iterate,
            record=record,
        )
    return side_metrics(legs, trials, world_size=world_size)


def _stats(x: np.ndarray) -> tuple[float, float, float]:
    """Mean, sample std (ddof 1; 0 for one value) and standard error of the mean."""
    n = x.shape[0]
    std = float(x.std(ddof=1)) if n > 1 else 0.0
    return float(x.mean()), std, std / math.sqrt(n)


def corridor_violations(res: SideResult, width: float | None) -> np.ndarray | None:
    """``(B,)`` number of legs of every trial whose true path left the corridor of ``width`` [m] (farther
    than ``width / 2`` from the leg's start-goal segment; :func:`torchslam.mdp.corridor_penalty`), or
    ``None`` without a width."""
    if width is None:
        return None
    return (res.per_leg["max_line_distance"] > 0.5 * width).sum(0)


def summarize_side(res: SideResult, corridor_width: float | None = None) -> dict[str, Any]:
    """``{metric: mean, "std": {...}, "sem": {...}, "median": {...}, "per_leg": {metric: [N means]},
    "capped_legs": ...}`` (over trials);
    ``corridor_violations`` (mean legs per trial outside the corridor, ``None`` without a width) and
    ``corridor_violation_trials`` (fraction of trials with one)."""
    out: dict[str, Any] = {"std": {}, "sem": {}, "median": {}, "per_leg": {}, "per_leg_sem": {}}
    v = corridor_violations(res, corridor_width)
    out["corridor_width"] = corridor_width
    out["corridor_violations"] = None if v is None else float(v.mean())
    out["corridor_violation_trials"] = None if v is None else float((v > 0).mean())
    for m in METRICS:
        mean, std, sem = _stats(res.per_trial[m])
        out[m], out["std"][m], out["sem"][m] = mean, std, sem
        out["median"][m] = float(np.median(res.per_trial[m])) if res.per_trial[m].size else float("nan")
        leg = [_stats(v) for v in res.per_leg[m]]
        out["per_leg"][m] = [s[0] for s in leg]
        out["per_leg_sem"][m] = [s[2] for s in leg]
    capped = ~res.reached
    out["capped_legs"] = int(capped.sum())
    out["capped_legs_per_leg"] = [int(c) for c in capped.sum(1)]
    out["trials_with_capped_leg"] = int(capped.any(0).sum())
    return out


NEAR_TIE_RTOL = 1e-3  # [-] two final values within 0.1 % of the larger are a near tie (compare)


def compare(a: SideResult, b: SideResult) -> dict[str, Any]:
    """Paired comparison of side ``a`` against side ``b`` on the same trials.

    Returns:
        ``win_rate`` (fraction ``a < b``, strict: a tie is no win), ``tie_rate``, ``win_rate_sem``
        (binomial), ``sign_test_p`` (two-sided sign test over the untied trials), ``per_leg_win_rate``,
        and the paired difference ``a - b`` (``difference_mean``, ``difference_sem``) for every metric.
        Beside them, what is decided by more than a rounding of the policy: ``near_tie_rate``, the
        fraction of trials with ``|a - b| <= NEAR_TIE_RTOL * max(|a|, |b|)``; ``decided_win_rate``, the
        fraction of all trials that ``a`` wins by more than that; ``decided_sign_test_p``, the sign test
        over the trials that are not near ties. Two policies that choose almost the same actions win
        about half of their trials each by differences of 1e-6, and the sign test calls that significant
        at 300 trials; the decided columns do not.
    """
    from scipy.stats import binomtest  # imported here: scipy.stats is slow to import

    out: dict[str, Any] = {
        k: {}
        for k in (
            "win_rate",
            "tie_rate",
            "win_rate_sem",
            "sign_test_p",
            "per_leg_win_rate",
            "difference_mean",
            "difference_sem",
            "near_tie_rate",
            "decided_win_rate",
            "decided_sign_test_p",
        )
    }
    for m in METRICS:
        d = a.per_trial[m] - b.per_trial[m]
        mean, _, sem = _stats(d)
        out["difference_mean"][m], out["difference_sem"][m] = mean, sem
    for m in COMPARED_METRICS:
        x, y = a.per_trial[m], b.per_trial[m]
        n = x.shape[0]
        wins, ties = int((x < y).sum()), int((x == y).sum())
        p = wins / n
        out["win_rate"][m] = p
        out["tie_rate"][m] = ties / n
        out["win_rate_sem"][m] = math.sqrt(p * (1 - p) / n)
        untied = n - ties
        out["sign_test_p"][m] = float(binomtest(wins, untied, 0.5).pvalue) if untied > 0 else 1.0
        out["per_leg_win_rate"][m] = [float((u < v).mean()) for u, v in zip(a.per_leg[m], b.per_leg[m])]
        near = np.abs(x - y) <= NEAR_TIE_RTOL * np.maximum(np.abs(x), np.abs(y))
        decided_wins, decided = int(((x < y) & ~near).sum()), int((~near).sum())
        out["near_tie_rate"][m] = float(near.mean())
        out["decided_win_rate"][m] = decided_wins / n
        out["decided_sign_test_p"][m] = (
            float(binomtest(decided_wins, decided, 0.5).pvalue) if decided > 0 else 1.0
        )
    return out


def evaluate(
    sim: Simulator,
    sides: dict[str, Policy | None],
    trials: StartStates,
    *,
    num_legs: int,
    noise_seed: int,
    world_size: float,
    iterate: str = "receding",
    record: bool = False,
    pairs: tuple[tuple[str, str], ...] = (("rl", "hand"),),
    corridor_width: float | None = None,
) -> tuple[dict[str, SideResult], dict[str, Any]]:
    """Run every side on the same trials and noise and summarise.

    Args:
        sides: ``{name: policy or None (hand)}``, e.g. ``{"rl": policy, "hand": None}``.
        trials: from :func:`sample_trials` with ``window`` >= every policy's horizon.
        world_size: side of the world the trials were drawn in (``TrialSettings.world.size``) [m]: the
            prior of an unseen landmark in ``map_trace`` and ``map_sse``.
        pairs: ``(a, b)`` comparisons; ``("rl", "hand")`` fills the top-level ``win_rate``.
        corridor_width: [m] count ``corridor_violations`` per side (:func:`summarize_side`); ``None``: not.

    Returns:
        ``({name: SideResult}, summary)``; the summary holds ``trials``, ``waypoints``, ``iterate``,
        ``win_rate`` (of the first pair), ``comparisons`` (``"<a>_vs_<b>"``: :func:`compare`) and one
        :func:`summarize_side` block per side.
    """
    have = trials.waypoints.shape[1]
    for name, pol in sides.items():
        k = 1 if pol is None else pol.horizon
        if have < num_legs + k - 1:
            raise ValueError(
                f"trials: side {name!r} (horizon {k}) needs {num_legs + k - 1} waypoints per trial "
                f"for {num_legs} legs, got {have}"
            )
    results, seconds = {}, {}
    for name, pol in sides.items():
        t0 = time.perf_counter()
        results[name] = run_side(
            sim,
            pol,
            trials,
            num_legs=num_legs,
            noise_seed=noise_seed,
            world_size=world_size,
            iterate=iterate,
            record=record,
        )
        seconds[name] = time.perf_counter() - t0
    summary: dict[str, Any] = {
        "trials": int(trials.true_pose.shape[0]),
        "waypoints": int(num_legs),
        "iterate": iterate,
        "comparisons": {f"{a}_vs_{b}": compare(results[a], results[b]) for a, b in pairs},
    }
    if pairs:
        first = summary["comparisons"][f"{pairs[0][0]}_vs_{pairs[0][1]}"]
        summary["win_rate"] = dict(first["win_rate"])
    for name, res in results.items():
        summary[name] = summarize_side(res, corridor_width)
        summary[name]["seconds"] = seconds[name]
    return results, summary


def example_episodes(
    sim: Simulator,
    policy: Policy,
    world: WorldSettings,
    *,
    pose_cov: Tensor,
    trials: int,
    seed: int,
) -> tuple[StartStates, dict[str, SideResult]]:
    """A few recorded trials of ``policy.horizon`` legs, learned (``rl``) and hand, in float64 on the CPU:
    what a training run draws at its end. Trials and noise are keyed by ``(seed, "examples")`` and
    ``(seed, "examples-noise")``, never by the training or eval streams."""
    T = policy.horizon
    states = sample_trials(
        TrialSettings(trials, T, T, world), pose_cov=pose_cov, seed=derive_seed(seed, "examples")
    )
    sim, noise_seed = sim.to("cpu"), derive_seed(seed, "examples-noise")
    pol64 = Policy(policy.classifiers, policy.actions.double().cpu())
    return states, {
        key: run_side(sim, pol, states, num_legs=T, noise_seed=noise_seed, world_size=world.size, record=True)
        for key, pol in (("rl", pol64), ("hand", None))
    }


def _mean_se_median(side: dict[str, Any], m: str) -> str:
    """``"mean x (s.e. y), median z"`` of metric ``m`` in a :func:`summarize_side` block."""
    out = f"mean {side[m]:.4f} (s.e. {side['sem'][m]:.4f})"
    return out + (f", median {side['median'][m]:.4f}" if m in side.get("median", {}) else "")


def verdict(summary: dict[str, Any], sides: list[str]) -> list[str]:
    """A few lines of text: every side's means with their standard errors ("s.e.") and medians, every
    comparison's paired win rates (with the sign test) beside the paired mean difference, and, when a side's
    mean and its win rate disagree, why (a heavy tail: a few trials much worse move the mean, not the win)."""
    lines = []
    for side in sides:
        s = summary[side]
        stat = functools.partial(_mean_se_median, s)
        lines.append(
            f"{side:8s} pose trace {stat('pose_trace')}; map trace {stat('map_trace')} (mapped "
            f"{s['map_trace_mapped']:.4f}); SSE {stat('map_sse')} (mapped {s['map_sse_mapped']:.4f}); "
            f"path ratio {s['path_length_ratio']:.3f}, max turn {s['max_abs_turn_rad']:.3f} rad, pose NEES "
            f"{s['pose_nees']:.1f}, {s['capped_legs']} capped legs"
            + (
                ""
                if s.get("corridor_violations") is None
                else f", {s['corridor_violations']:.2f} corridor violations per trial (width {s['corridor_width']} m)"
            )
        )
    tail = False
    for name, c in summary["comparisons"].items():
        parts = []
        for m, v in c["win_rate"].items():
            part = f"{m} {v:.3f}"
            if m in c.get("sign_test_p", {}):
                part += f" (p {c['sign_test_p'][m]:.2g}"
                if m in c.get("difference_mean", {}):
                    d = c["difference_mean"][m]
                    part += f", mean difference {d:+.4f}"
                    loss = 1.0 - v - c.get("tie_rate", {}).get(m, 0.0)
                    tail |= (v > 0.5 and d > 0) or (loss > 0.5 and d < 0)  # wins most, yet worse on the mean
                part += ")"
            parts.append(part)
        lines.append(f"paired win rate {name} (fraction of trials lower; sign test p): " + ", ".join(parts))
    if tail:
        lines.append(
            "note: a side can win most paired trials and still have the higher mean when a few trials are much "
            "worse (a heavy tail): compare the medians"
        )
    return lines


def trial_arrays(trials: StartStates, results: dict[str, SideResult]) -> dict[str, np.ndarray]:
    """Per-trial arrays of an evaluation (``trials.npz``): ``start_pose (B, 3)``, ``waypoints``,
    ``landmarks``, and per side ``<side>/<metric> (B,)``, ``<side>/per_leg/<metric> (N, B)``,
    ``<side>/reached (N, B)``."""
    out: dict[str, np.ndarray] = {
        "start_pose": trials.true_pose.double().cpu().numpy(),
        "waypoints": trials.waypoints.double().cpu().numpy(),
        "landmarks": trials.landmarks.double().cpu().numpy(),
    }
    for side, res in results.items():
        out.update({f"{side}/{m}": v for m, v in res.per_trial.items()})
        out.update({f"{side}/per_leg/{m}": v for m, v in res.per_leg.items()})
        out[f"{side}/reached"] = res.reached
    return out


def landmark_covariances(cov: Tensor, num_landmarks: int) -> Tensor:
    """``(B, L, 2, 2)`` marginal covariance of every landmark from the state covariance ``(B, 3+2L, 3+2L)``."""
    idx = 3 + 2 * torch.arange(num_landmarks, device=cov.device)
    rows = torch.stack((idx, idx + 1), dim=-1)  # (L, 2)
    return cov[:, rows[:, :, None], rows[:, None, :]]
