"""Figures of an evaluation (``train/evaluate.py``, ``train/figures.py``): bar charts of the means with
standard errors and the win rates (Figs. 3 and 5), metrics against a swept parameter (Fig. 3 over the
landmark count, Fig. 1 / C3 over the noise ratio), and one trial learned vs hand (Fig. 4). Plotting only:
takes summaries and arrays, returns a matplotlib Figure (Agg canvas, no display needed). Colours, names
and font sizes: :mod:`torchslam.plotting.style`."""

from __future__ import annotations

import math
import re
import textwrap
from collections.abc import Sequence
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from ..evaluation import PAPER_METRICS, WIN_METRICS, SideResult, landmark_covariances
from ..mdp import StartStates
from .style import (
    OTHER_COLORS,
    OTHER_MARKERS,
    TICK_PT,
    TITLE_PT,
    display,
    new_figure,
    side_color,
    side_marker,
    side_name,
    style_axes,
    with_unit,
)

# quantity [unit] of every metric: the single source of the figures' axis labels
METRIC_LABELS = {
    "pose_trace": "pose-covariance trace [m$^2$ + rad$^2$]",
    "map_trace": "map-covariance trace, all n landmarks [m$^2$]",
    "map_sse": "map squared error, all n landmarks [m$^2$]",
    "map_trace_mapped": "map-covariance trace, mapped landmarks [m$^2$]",
    "map_sse_mapped": "map squared error, mapped landmarks [m$^2$]",
    "path_length_ratio": "path length / straight-line length [-]",
    "max_abs_turn_rad": "largest turn in one step [rad]",
    "turn_per_m": "total turn per metre of path [rad/m]",
    "pose_sq_error": "position squared error [m$^2$]",
    "pose_nees": "pose NEES (3: consistent) [-]",
}
UNITS = METRIC_LABELS  # the older name, kept for callers that import it
SHORT_NAMES = {  # tick labels of the win-rate panels
    "pose_trace": "pose\ntrace",
    "map_trace": "map\ntrace",
    "map_sse": "map\nSSE",
    "map_trace_mapped": "map trace\n(mapped)",
    "map_sse_mapped": "map SSE\n(mapped)",
    "pose_sq_error": "position\nsq. error",
}
SEM_NOTE = "error bars: $\\pm$1 standard error of the mean over trials"
SEM_LEGEND = "$\\pm$1 standard error of the mean"
HALF_NOTE = "dashed line at 0.5: no difference"
_LINE = dict(capsize=3, ms=4.5, lw=1.3, elinewidth=0.9)


def metric_label(metric: str, width: int = 30) -> str:
    """``METRIC_LABELS[metric]`` wrapped to lines of about ``width`` characters, the unit on the last."""
    label = METRIC_LABELS.get(metric, with_unit(metric))
    m = re.fullmatch(r"(.*?)\s*(\[.*\])", label)
    quantity, unit = (m.group(1), m.group(2)) if m else (label, "")
    lines = textwrap.wrap(quantity, width) or [""]
    if len(re.sub(r"\$|\^", "", lines[-1] + unit)) < width:
        lines[-1] += " " + unit
    else:
        lines.append(unit)
    return "\n".join(lines)


def _comparison_sides(comparison: str) -> tuple[str, str]:
    a, _, b = comparison.partition("_vs_")
    return side_name(a), side_name(b or "?")


def win_rate_label(comparison: str) -> str:
    a, b = _comparison_sides(comparison)
    return f"win rate, {a} vs {b} [-]\n(fraction of trials {a} < {b})"


def _grid(fig: Figure, n: int, cols_max: int = 3) -> list[Axes]:
    """``n`` axes in rows of at most ``cols_max``; the unused cells are hidden."""
    rows = math.ceil(n / cols_max)
    cols = math.ceil(n / rows)
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    for ax in axes[n:]:
        ax.set_visible(False)
    return list(axes[:n])


def _legend(fig: Figure, handles: list, notes: Sequence[str], n_trials: Any = None, ncols: int = 4) -> None:
    """One figure legend below the panels (outside every axes), headed by a caption made of ``notes``
    (what the error bars and lines are; "over trials" says how many when ``n_trials`` is known)."""
    text = "; ".join(notes)
    if n_trials is not None:
        text = text.replace("over trials", f"over the {n_trials} trials", 1)
    fig.legend(
        handles=handles,
        loc="outside lower center",
        ncols=min(len(handles), ncols),
        fontsize=TICK_PT,
        title=textwrap.fill(text, int(13 * fig.get_figwidth())),  # about 13 characters per inch at 8 pt
        title_fontsize=TICK_PT,
        alignment="center",
        frameon=False,
    )


def _half_line(ax: Axes) -> Line2D:
    return ax.axhline(0.5, color="0.35", lw=1.0, ls="--", zorder=1, label="win rate 0.5: no difference")


def plot_summary(
    summary: dict[str, Any],
    *,
    sides: Sequence[str] = ("rl", "hand"),
    labels: Sequence[str] | None = None,
    metrics: Sequence[str] = PAPER_METRICS,
    comparison: str | None = None,
    title: str = "",
) -> Figure:
    """Means (error bars: standard error of the mean over trials) of every metric per side, and the win
    rates of a comparison (value labels above their error bars; dashed line 0.5: no difference).

    Args:
        summary: :func:`torchslam.evaluation.evaluate`'s summary (or a ``metrics.json``).
        sides: keys of ``summary`` (``rl``, ``baseline``, ``hand``), drawn in their palette colours.
        labels: their names on the figure (default: ``rl`` -> learned, others as they are).
        comparison: key of ``summary["comparisons"]`` to draw (default: the first one).
    """
    labels = [side_name(s) for s in sides] if labels is None else [display(lab) for lab in labels]
    comps = summary.get("comparisons", {})
    comparison = comparison if comparison is not None else next(iter(comps), None)
    n = len(metrics) + (comparison is not None)
    rows = math.ceil(n / 3)
    fig = new_figure(3.1 * math.ceil(n / rows), 2.7 * rows + 1.4)
    axes = _grid(fig, n)
    x = np.arange(len(sides))
    colors = [side_color(s, i) for i, s in enumerate(sides)]
    sem_handle = None
    for ax, m in zip(axes, metrics):
        mean = [summary[s][m] for s in sides]
        sem = [summary[s]["sem"][m] for s in sides]
        bars = ax.bar(x, mean, yerr=sem, capsize=4, color=colors, width=0.65, error_kw=dict(elinewidth=1.0))
        sem_handle = sem_handle or bars.errorbar
        ax.set_xticks(x, labels)
        style_axes(ax, xlabel="controller [-]", ylabel=metric_label(m))
        ax.grid(axis="x", visible=False)
    handles: list = [Patch(color=c, label=lab) for c, lab in zip(colors, labels)]
    if sem_handle is not None:
        sem_handle.set_label(SEM_LEGEND)
        handles.append(sem_handle)
    notes = [SEM_NOTE, "bars: means"]
    if comparison is not None:
        ax = axes[-1]
        a, b = _comparison_sides(comparison)
        c = comps[comparison]
        w = np.array([c["win_rate"][m] for m in WIN_METRICS])
        e = np.array([c["win_rate_sem"][m] for m in WIN_METRICS])
        xw = np.arange(len(w))
        ax.bar(xw, w, yerr=e, capsize=4, width=0.65, color=side_color(a), error_kw=dict(elinewidth=1.0))
        handles.append(_half_line(ax))
        reach = (w + np.nan_to_num(e))[np.isfinite(w)]  # the tops of the error bars
        top = max(1.0, float(reach.max()) if reach.size else 1.0) + 0.16
        for i, (v, s) in enumerate(zip(w, e)):  # above the error bar's cap, never on it
            if not np.isfinite(v):
                continue  # an older metrics.json (mapped-only map metrics) has no all-n map win rates
            ax.annotate(
                f"{v:.2f}",
                (i, v + s),
                xytext=(0, 3),
                textcoords="offset points",
                ha="center",
                va="bottom",
                fontsize=TICK_PT,
                bbox=dict(boxstyle="square,pad=0.1", fc="white", ec="none", alpha=0.8),
            )
        ax.set_ylim(0, top)
        ax.set_yticks(np.linspace(0, 1, 5))
        ax.set_xticks(xw, [SHORT_NAMES.get(m, m) for m in WIN_METRICS])
        style_axes(ax, xlabel="metric (lower is better) [-]", ylabel=win_rate_label(comparison))
        ax.grid(axis="x", visible=False)
        notes += [f"win rate: fraction of trials where {a} ends strictly lower (better) than {b}", HALF_NOTE]
    _legend(fig, handles, notes, summary.get("trials"), ncols=len(handles))
    fig.suptitle(
        display(title) or f"{summary.get('trials', '?')} trials x {summary.get('waypoints', '?')} waypoints",
        fontsize=TITLE_PT,
    )
    return fig


def _dodge(xs: np.ndarray, i: int, n: int, logx: bool) -> np.ndarray:
    """``xs`` shifted for line ``i`` of ``n`` so that the error bars of lines at one x do not overlap:
    by 1.2 % of the axis span per line (a factor on a log axis)."""
    if n < 2 or len(xs) == 0:
        return xs
    k = i - 0.5 * (n - 1)
    if logx:
        span = np.log10(xs.max() / xs.min()) if xs.min() > 0 and xs.max() > xs.min() else 1.0
        return xs * 10 ** (0.012 * k * span)
    span = float(xs.max() - xs.min()) or max(abs(float(xs.max())), 1.0)
    return xs + 0.012 * k * span


def _xticks(ax: Axes, xs: np.ndarray, logx: bool) -> None:
    """Ticks at the swept values, written plainly (no ``3 x 10^0``)."""
    if logx:
        ax.set_xscale("log")
        ax.minorticks_off()
    vals = np.unique(xs)
    if len(vals) <= 8:
        ax.set_xticks(vals, [f"{v:g}" for v in vals])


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
    and the win rates of ``comparison`` (Fig. 3a/b over the landmark count, C3 over the noise ratio).

    ``xlabel`` without a ``[unit]`` (a count) is drawn with ``[-]``."""
    order = np.argsort(np.asarray(x, dtype=float))
    xs = np.asarray(x, dtype=float)[order]
    rows = [summaries[i] for i in order]
    labels = [side_name(s) for s in sides] if labels is None else [display(lab) for lab in labels]
    xlabel = with_unit(xlabel)
    n = len(metrics) + (comparison is not None)
    nrows = math.ceil(n / 3)
    fig = new_figure(3.3 * math.ceil(n / nrows), 2.8 * nrows + 1.4)
    axes = _grid(fig, n)
    handles: list = []
    for ax, m in zip(axes, metrics):
        for i, (s, lab) in enumerate(zip(sides, labels)):
            mean = np.array([r[s][m] for r in rows])
            sem = np.array([r[s]["sem"][m] for r in rows])
            h = ax.errorbar(
                _dodge(xs, i, len(sides), logx), mean, yerr=sem, marker=side_marker(s, i),
                color=side_color(s, i), label=lab, **_LINE,
            )  # fmt: skip
            if ax is axes[0]:
                handles.append(h)
        style_axes(ax, xlabel=xlabel, ylabel=metric_label(m))
        _xticks(ax, xs, logx)
    notes = [SEM_NOTE, "points: means"]
    if comparison is not None:
        ax = axes[-1]
        a, b = _comparison_sides(comparison)
        for i, m in enumerate(WIN_METRICS):
            w = np.array([r["comparisons"][comparison]["win_rate"][m] for r in rows])
            e = np.array([r["comparisons"][comparison]["win_rate_sem"][m] for r in rows])
            name = " ".join(SHORT_NAMES.get(m, m).split())
            handles.append(
                ax.errorbar(
                    _dodge(xs, i, len(WIN_METRICS), logx),
                    w,
                    yerr=e,
                    marker=OTHER_MARKERS[i],
                    color=OTHER_COLORS[i],
                    label=f"win rate: {name}",
                    **_LINE,
                )
            )
        handles.append(_half_line(ax))
        ax.set_ylim(0, 1.02)
        style_axes(ax, xlabel=xlabel, ylabel=win_rate_label(comparison))
        _xticks(ax, xs, logx)
        notes += [f"win rate: fraction of trials where {a} ends strictly lower (better) than {b}", HALF_NOTE]
    _legend(fig, handles, notes)
    if title:
        fig.suptitle(display(title), fontsize=TITLE_PT)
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
        t = res.per_trial
        d.update(
            side=side,
            landmarks=trials.landmarks[b].double().cpu().numpy(),
            waypoints=trials.waypoints[b, :N].double().cpu().numpy(),
            start=trials.true_pose[b].double().cpu().numpy(),
            landmark_est=final.landmarks[b].double().cpu().numpy(),
            mapped=final.initialized[b].cpu().numpy(),
            label=(
                f"final pose trace {t['pose_trace'][b]:.3g} m$^2$+rad$^2$\n"
                f"map trace {t['map_trace'][b]:.4g} m$^2$, map SSE {t['map_sse'][b]:.4g} m$^2$ (all n)"
            ),
        )
        if landmark_ellipses:
            L = final.num_landmarks
            d["landmark_cov"] = landmark_covariances(final.cov[b : b + 1], L)[0].double().cpu().numpy()
        out[key] = d
    return out


_NOISE_STYLES = (("-", "o"), ("--", "s"), (":", "^"), ("-.", "D"))


def plot_noise_sweep(
    rows: Sequence[dict[str, Any]],
    *,
    metrics: Sequence[str] = ("path_length_ratio", "max_abs_turn_rad"),
    title: str = "",
) -> Figure:
    """Fig. 1 / C3: ``metrics`` of the learned policy and the hand controller (their palette colours)
    against the noise ratio ``sigma_theta / sigma_trans``, one line style per ``sigma_trans``.

    Args:
        rows: evaluation summaries (``metrics.json``) holding ``config.effective.noise``.
    """
    noise = [r["config"]["effective"]["noise"] for r in rows]
    trans = sorted({n["sigma_trans"] for n in noise})
    fig = new_figure(3.6 * len(metrics), 4.2)
    axes = list(fig.subplots(1, len(metrics), squeeze=False)[0])
    handles: list = [
        Line2D([], [], color=side_color(s), lw=2.5, label=side_name(s))  # line style: sigma_trans
        for s in ("rl", "hand")
    ]
    for k, st in enumerate(trans):
        ls, mk = _NOISE_STYLES[k % len(_NOISE_STYLES)]
        handles.append(
            Line2D(
                [],
                [],
                color="0.3",
                ls=ls,
                marker=mk,
                lw=1.0,
                label=f"$\\sigma_\\mathrm{{trans}}$ = {st:g} m/m",
            )
        )
    ratios = []
    for ax, m in zip(axes, metrics):
        for k, st in enumerate(trans):
            ls, mk = _NOISE_STYLES[k % len(_NOISE_STYLES)]
            idx = [i for i, n in enumerate(noise) if n["sigma_trans"] == st]
            idx.sort(key=lambda i: noise[i]["sigma_theta"])
            ratio = np.array([noise[i]["sigma_theta"] / st for i in idx])
            ratios.extend(ratio)
            for j, side in enumerate(("rl", "hand")):
                mean = np.array([rows[i][side][m] for i in idx])
                sem = np.array([rows[i][side]["sem"][m] for i in idx])
                xd = _dodge(ratio, 2 * k + j, 2 * len(trans), logx=True)
                ax.errorbar(xd, mean, yerr=sem, ls=ls, marker=mk, color=side_color(side), **_LINE)
        style_axes(
            ax,
            xlabel="noise ratio $\\sigma_\\theta / \\sigma_\\mathrm{trans}$ [-]",
            ylabel=metric_label(m),
        )
        _xticks(ax, np.asarray(ratios), logx=True)
    _legend(
        fig,
        handles,
        [
            "$\\sigma_\\theta$: rotation noise [rad/rad]",
            "$\\sigma_\\mathrm{trans}$: translation noise [m/m]",
            SEM_NOTE,
            "points: means",
        ],
    )
    fig.suptitle(
        display(title) or "Fig. 1 / C3: path shape against the rotation-to-translation noise ratio",
        fontsize=TITLE_PT,
    )
    return fig
