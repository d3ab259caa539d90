"""Figures of an evaluation (``train/evaluate.py``, ``train/figures.py``): bar charts of the means with
standard errors and the win rates (Figs. 3 and 5), metrics against a swept parameter (Fig. 3 over the
landmark count, Fig. 1 / C3 over the noise ratio), and one trial learned vs hand (Fig. 4). Plotting only:
takes summaries and arrays, returns a matplotlib Figure (Agg, no display needed)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from ..evaluation import PAPER_METRICS, WIN_METRICS, SideResult, landmark_covariances  # noqa: E402
from ..mdp import StartStates  # noqa: E402

UNITS = {
    "pose_trace": "pose cov. trace [m^2 + rad^2]",
    "map_trace": "map cov. trace, all n [m^2]",
    "map_sse": "map SSE, all n [m^2]",
    "map_trace_mapped": "map cov. trace, mapped [m^2]",
    "map_sse_mapped": "map SSE, mapped [m^2]",
    "path_length_ratio": "path / straight line [-]",
    "max_abs_turn_rad": "max turn per step [rad]",
    "pose_sq_error": "pose squared error [m^2]",
    "pose_nees": "pose NEES (3: consistent) [-]",
}
COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red")


def plot_summary(
    summary: dict[str, Any],
    *,
    sides: Sequence[str] = ("rl", "hand"),
    labels: Sequence[str] | None = None,
    metrics: Sequence[str] = PAPER_METRICS,
    comparison: str | None = None,
    title: str = "",
) -> Figure:
    """Means (error bars: standard error) of every metric per side, and the win rates of a comparison.

    Args:
        summary: :func:`torchslam.evaluation.evaluate`'s summary (or a ``metrics.json``).
        comparison: key of ``summary["comparisons"]`` to draw (default: the first one).
    """
    labels = list(sides) if labels is None else list(labels)
    comps = summary.get("comparisons", {})
    comparison = comparison if comparison is not None else next(iter(comps), None)
    n = len(metrics) + (comparison is not None)
    fig, axes = plt.subplots(1, n, figsize=(2.6 * n, 3.4), squeeze=False)
    x = np.arange(len(sides))
    for ax, m in zip(axes[0], metrics):
        mean = [summary[s][m] for s in sides]
        sem = [summary[s]["sem"][m] for s in sides]
        ax.bar(x, mean, yerr=sem, capsize=4, color=COLORS[: len(sides)])
        ax.set_xticks(x, labels, fontsize=8)
        ax.set_title(UNITS.get(m, m), fontsize=8)
        ax.tick_params(axis="y", labelsize=7)
    if comparison is not None:
        ax = axes[0, -1]
        c = comps[comparison]
        w = [c["win_rate"][m] for m in WIN_METRICS]
        e = [c["win_rate_sem"][m] for m in WIN_METRICS]
        ax.bar(np.arange(len(w)), w, yerr=e, capsize=4, color="tab:green")
        ax.axhline(0.5, color="k", lw=0.8, ls=":")
        ax.set_ylim(0, 1)
        ax.set_xticks(np.arange(len(w)), [m.replace("_", "\n") for m in WIN_METRICS], fontsize=7)
        ax.set_title(f"win rate {comparison.replace('_vs_', ' < ')}", fontsize=8)
        for i, v in enumerate(w):
            ax.annotate(f"{v:.2f}", (i, min(v + 0.04, 0.95)), ha="center", fontsize=7)
    fig.suptitle(
        title or f"{summary.get('trials', '?')} trials x {summary.get('waypoints', '?')} waypoints",
        fontsize=9,
    )
    fig.tight_layout()
    return fig


def plot_sweep(
    x: Sequence[float],
    summaries: Sequence[dict[str, Any]],
    *,
    xlabel: str,
    sides: Sequence[str] = ("rl", "hand"),
    labels: Sequence[str] | None = None,
    metrics: Sequence[str] = PAPER_METRICS,
    comparison: str | None = "rl_vs_hand",
    logx: bool = False,
    title: str = "",
) -> Figure:
    """Means +- standard error of ``metrics`` against a swept parameter ``x`` (one summary per value),
    and the win rates of ``comparison`` (Fig. 3a/b over the landmark count, C3 over the noise ratio)."""
    order = np.argsort(np.asarray(x, dtype=float))
    xs = np.asarray(x, dtype=float)[order]
    rows = [summaries[i] for i in order]
    labels = list(sides) if labels is None else list(labels)
    n = len(metrics) + (comparison is not None)
    fig, axes = plt.subplots(1, n, figsize=(3.0 * n, 3.2), squeeze=False)
    for ax, m in zip(axes[0], metrics):
        for s, lab, col in zip(sides, labels, COLORS):
            mean = np.array([r[s][m] for r in rows])
            sem = np.array([r[s]["sem"][m] for r in rows])
            ax.errorbar(xs, mean, yerr=sem, marker="o", ms=3, capsize=3, color=col, label=lab)
        ax.set_title(UNITS.get(m, m), fontsize=8)
        ax.set_xlabel(xlabel, fontsize=8)
        ax.tick_params(labelsize=7)
        if logx:
            ax.set_xscale("log")
    axes[0, 0].legend(fontsize=7)
    if comparison is not None:
        ax = axes[0, -1]
        for m, col in zip(WIN_METRICS, COLORS):
            w = np.array([r["comparisons"][comparison]["win_rate"][m] for r in rows])
            e = np.array([r["comparisons"][comparison]["win_rate_sem"][m] for r in rows])
            ax.errorbar(xs, w, yerr=e, marker="o", ms=3, capsize=3, color=col, label=m)
        ax.axhline(0.5, color="k", lw=0.8, ls=":")
        ax.set_ylim(0, 1.02)
        ax.set_title(f"win rate {comparison.replace('_vs_', ' < ')}", fontsize=8)
        ax.set_xlabel(xlabel, fontsize=8)
        ax.tick_params(labelsize=7)
        ax.legend(fontsize=7)
        if logx:
            ax.set_xscale("log")
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return fig


def _trajectory(res: SideResult, b: int) -> dict[str, np.ndarray]:
    """True and estimated poses and pose covariances of trial ``b``, only at steps where it moved."""
    true, est, cov = [], [], []
    for k, leg in enumerate(res.legs):
        tr = leg.trajectory
        if tr is None:
            raise ValueError("episode_pair: the sides must be run with record=True")
        keep = np.concatenate(([k == 0], tr.active[:, b].cpu().numpy()))
        true.append(tr.true_pose[:, b].double().cpu().numpy()[keep])
        est.append(tr.est_pose[:, b].double().cpu().numpy()[keep])
        cov.append(tr.pose_cov[:, b].double().cpu().numpy()[keep])
    return {"true": np.concatenate(true), "est": np.concatenate(est), "pose_cov": np.concatenate(cov)}


def episode_pair(
    trials: StartStates,
    results: dict[str, SideResult],
    b: int,
    *,
    sides: tuple[str, str] = ("rl", "hand"),
    landmark_ellipses: bool = True,
) -> dict[str, dict[str, Any]]:
    """Trial ``b`` of two recorded sides as the ``{"learned": d, "hand": d}`` of
    :func:`torchslam.plotting.trajectories.plot_episode_pairs` (``sides[0]`` left, ``sides[1]`` right)."""
    out = {}
    for key, side in zip(("learned", "hand"), sides):
        res = results[side]
        final = res.legs[-1].belief
        d: dict[str, Any] = _trajectory(res, b)
        N = len(res.legs)
        d.update(
            landmarks=trials.landmarks[b].double().cpu().numpy(),
            waypoints=trials.waypoints[b, :N].double().cpu().numpy(),
            start=trials.true_pose[b].double().cpu().numpy(),
            landmark_est=final.landmarks[b].double().cpu().numpy(),
            mapped=final.initialized[b].cpu().numpy(),
            label=(
                f"pose trace {res.per_trial['pose_trace'][b]:.3f}, map trace "
                f"{res.per_trial['map_trace'][b]:.3f}, SSE {res.per_trial['map_sse'][b]:.3f} (map: all n)"
            ),
        )
        if landmark_ellipses:
            L = final.num_landmarks
            d["landmark_cov"] = landmark_covariances(final.cov[b : b + 1], L)[0].double().cpu().numpy()
        out[key] = d
    return out


def plot_noise_sweep(
    rows: Sequence[dict[str, Any]],
    *,
    metrics: Sequence[str] = ("path_length_ratio", "max_abs_turn_rad"),
    title: str = "",
) -> Figure:
    """Fig. 1 / C3: ``metrics`` of the learned policy (solid) and the hand controller (dashed) against the
    noise ratio ``sigma_theta / sigma_trans``, one line per ``sigma_trans``.

    Args:
        rows: evaluation summaries (``metrics.json``) holding ``config.effective.noise``.
    """
    noise = [r["config"]["effective"]["noise"] for r in rows]
    trans = sorted({n["sigma_trans"] for n in noise})
    fig, axes = plt.subplots(1, len(metrics), figsize=(4.0 * len(metrics), 3.4), squeeze=False)
    for ax, m in zip(axes[0], metrics):
        for st, col in zip(trans, COLORS * 4):
            idx = [i for i, n in enumerate(noise) if n["sigma_trans"] == st]
            idx.sort(key=lambda i: noise[i]["sigma_theta"])
            ratio = np.array([noise[i]["sigma_theta"] / st for i in idx])
            for side, ls, lab in (("rl", "-", "learned"), ("hand", "--", "hand")):
                mean = np.array([rows[i][side][m] for i in idx])
                sem = np.array([rows[i][side]["sem"][m] for i in idx])
                ax.errorbar(
                    ratio,
                    mean,
                    yerr=sem,
                    ls=ls,
                    marker="o",
                    ms=3,
                    capsize=3,
                    color=col,
                    label=f"{lab}, sigma_trans={st:g}",
                )
        ax.set_xscale("log")
        ax.set_xlabel("sigma_theta / sigma_trans", fontsize=8)
        ax.set_title(UNITS.get(m, m), fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0, 0].legend(fontsize=6)
    fig.suptitle(
        title or "Fig. 1 / C3: path shape against the rotation-to-translation noise ratio", fontsize=9
    )
    fig.tight_layout()
    return fig
