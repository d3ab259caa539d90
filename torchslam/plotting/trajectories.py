"""Learned-vs-hand trajectory figures (Kollar & Roy Figs. 1 and 4). Plotting only: takes arrays, returns
a matplotlib Figure (Agg canvas, no display needed). Colours, names and font sizes:
:mod:`torchslam.plotting.style`."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Ellipse, Rectangle

from .style import (
    HANDLER_MAP,
    OKABE_ITO,
    TICK_PT,
    TITLE_PT,
    display,
    new_figure,
    side_color,
    side_name,
    style_axes,
)

NSIGMA = 2.0  # [std] size of every covariance ellipse
MARGIN = 0.05  # [-] of the world size: the axes reach this far beyond the world box and the data
ELLIPSE_REACH = 0.15  # [-] of the world size: how far beyond the box an ellipse may widen the axes
LANDMARK_COLOR = OKABE_ITO["reddish_purple"]
POSE_ELLIPSE_COLOR = "0.55"


def covariance_ellipse(mean: np.ndarray, cov: np.ndarray, nsigma: float = 2.0, **kw) -> Ellipse:
    """``nsigma`` ellipse of a 2-D Gaussian."""
    vals, vecs = np.linalg.eigh(0.5 * (cov + cov.T))
    vals = np.clip(vals, 0.0, None)
    angle = np.degrees(np.arctan2(vecs[1, 1], vecs[0, 1]))
    return Ellipse(mean, 2 * nsigma * np.sqrt(vals[1]), 2 * nsigma * np.sqrt(vals[0]), angle=angle, **kw)


def _mapped(d: dict) -> np.ndarray:
    return np.asarray(d.get("mapped", np.ones(len(d["landmark_est"]), bool)), bool)


def axis_limits(episodes: list[dict[str, dict[str, np.ndarray]]], size: float, ellipse_every: int) -> tuple:
    """``(lo, hi)`` [m] of both axes of every panel: the world box ``[0, size]``, every path, landmark and
    waypoint, and the covariance ellipses up to :data:`ELLIPSE_REACH` beyond the box, with a margin of
    :data:`MARGIN` (the same square on every panel, so that panels compare at one scale)."""
    pts, reach = [np.array([[0.0, 0.0], [size, size]])], []
    for ep in episodes:
        for d in ep.values():
            pts += [d["true"][:, :2], d["est"][:, :2], d["landmarks"], d["waypoints"], d["start"][None, :2]]
            if "landmark_est" in d:
                m = _mapped(d)
                pts.append(d["landmark_est"][m])
                if "landmark_cov" in d:
                    sd = np.sqrt(np.clip(np.diagonal(d["landmark_cov"][m], axis1=1, axis2=2), 0, None))
                    reach += [d["landmark_est"][m] - NSIGMA * sd, d["landmark_est"][m] + NSIGMA * sd]
            if ellipse_every > 0:
                k = slice(0, None, ellipse_every)
                sd = np.sqrt(np.clip(np.diagonal(d["pose_cov"][k, :2, :2], axis1=1, axis2=2), 0, None))
                reach += [d["est"][k, :2] - NSIGMA * sd, d["est"][k, :2] + NSIGMA * sd]
    xy = np.concatenate([p.reshape(-1, 2) for p in pts])
    if reach:
        r = np.clip(np.concatenate(reach), -ELLIPSE_REACH * size, (1 + ELLIPSE_REACH) * size)
        xy = np.concatenate((xy, r))
    xy = xy[np.isfinite(xy).all(axis=1)]
    lo, hi = float(xy.min()), float(xy.max())
    pad = MARGIN * max(hi - lo, size)
    return lo - pad, hi + pad


def _legend_rank(label: str, s: str) -> int:
    """Legend order: paths, pose ellipses, start, waypoints, landmarks (true, estimated, ellipses), box."""
    checks = (
        ("true path", 0), ("estimated path", 1), ("pose ", 2), ("start pose", 3), ("waypoint", 4),
        ("landmark estimate", 6), (f"landmark {s}", 7), ("landmark", 5), ("world boundary", 8),
    )  # fmt: skip
    return next((rank for prefix, rank in checks if label.startswith(prefix)), len(checks))


def plot_episode_pairs(
    episodes: list[dict[str, dict[str, np.ndarray]]],
    *,
    size: float,
    titles: tuple[str, str] = ("learned", "hand"),
    ellipse_every: int = 0,
) -> Figure:
    """One row per episode, two columns (learned, hand), inside the world box ``[0, size]^2`` [m] drawn
    with a margin; one figure legend below the panels (ellipses included).

    Each episode is ``{"learned": d, "hand": d}`` with ``d`` holding ``true (T, 3)``, ``est (T, 3)``,
    ``pose_cov (T, 3, 3)``, ``landmarks (L, 2)``, ``waypoints (K, 2)``, ``start (3,)`` and optionally
    ``landmark_est (L, 2)``, ``landmark_cov (L, 2, 2)``, ``mapped (L,)``, ``label`` (text under the title),
    ``side`` (the evaluation's side key, for its colour; default: the column's name).
    Pose 2-sigma ellipses every ``ellipse_every`` steps (0: none), landmark 2-sigma ellipses if given.
    """
    n = len(episodes)
    legend_h = 1.1  # [in] the legend's strip below the panels
    fig = new_figure(9.0, 4.6 * n + legend_h)
    # panels and legend in two subfigures: an "outside" figure legend would break the layout of
    # fixed-aspect panels (matplotlib 3.11 puts the titles of the top row off the canvas)
    top, bottom = fig.subfigures(2, 1, height_ratios=(4.6 * n, legend_h))
    axes = top.subplots(n, 2, squeeze=False)
    lo, hi = axis_limits(episodes, size, ellipse_every)
    s = f"{NSIGMA:g}-sigma"
    handles: dict = {}  # legend label -> artist
    for r, ep in enumerate(episodes):
        for c, key in enumerate(("learned", "hand")):
            ax = axes[r, c]
            d = ep[key]
            side = d.get("side", key)
            ax.add_patch(
                Rectangle(
                    (0, 0),
                    size,
                    size,
                    fill=False,
                    ec="0.6",
                    lw=0.8,
                    label=f"world boundary ({size:g} m x {size:g} m)",
                )
            )
            ax.plot(
                d["landmarks"][:, 0], d["landmarks"][:, 1], "^", mfc="none", mec="k", ms=5.5, label="landmark"
            )
            if "landmark_est" in d:
                m = _mapped(d)
                est = d["landmark_est"]
                ax.plot(
                    est[m, 0], est[m, 1], "+", color=LANDMARK_COLOR, ms=8, mew=1.4, label="landmark estimate"
                )
                if "landmark_cov" in d:
                    # the legend names the ellipses even where no landmark is mapped yet
                    proxy = Ellipse((0, 0), 1, 1, fill=False, ec=LANDMARK_COLOR, lw=0.9)
                    handles.setdefault(f"landmark {s} ellipse", proxy)
                    for j in np.flatnonzero(m):
                        ax.add_patch(
                            covariance_ellipse(
                                est[j],
                                d["landmark_cov"][j],
                                NSIGMA,
                                fill=False,
                                ec=LANDMARK_COLOR,
                                lw=0.9,
                            )
                        )
            if ellipse_every > 0:
                for i, k in enumerate(range(0, len(d["est"]), ellipse_every)):
                    ax.add_patch(
                        covariance_ellipse(
                            d["est"][k, :2],
                            d["pose_cov"][k, :2, :2],
                            NSIGMA,
                            fill=False,
                            ec=POSE_ELLIPSE_COLOR,
                            lw=0.6,
                            label=f"pose {s} ellipse (every {ellipse_every} steps)"
                            if i == 0
                            else "_nolegend_",
                        )
                    )
            ax.plot(
                d["true"][:, 0], d["true"][:, 1], "-", color=side_color(side), lw=1.8,
                label=f"true path, {side_name(side)}",
            )  # fmt: skip
            ax.plot(d["est"][:, 0], d["est"][:, 1], "--", color="k", lw=1.0, label="estimated path")
            wp = d["waypoints"]
            ax.plot(
                wp[:, 0], wp[:, 1], "*", mfc=OKABE_ITO["yellow"], mec="k", mew=0.8, ms=13,
                label="waypoint (visit order)",
            )  # fmt: skip
            for k, (x, y) in enumerate(wp):
                ax.annotate(
                    str(k + 1), (x, y), textcoords="offset points", xytext=(6, 5), fontsize=TICK_PT,
                    fontweight="bold",
                )  # fmt: skip
            st = d["start"]
            arrow = 0.025 * size  # [m]
            ax.arrow(
                st[0], st[1], arrow * np.cos(st[2]), arrow * np.sin(st[2]), width=0.004 * size,
                head_width=0.016 * size, color="k", label="start pose",
            )  # fmt: skip
            ax.set_xlim(lo, hi)
            ax.set_ylim(lo, hi)
            ax.set_aspect("equal")
            style_axes(ax, xlabel="x [m]", ylabel="y [m]")
            title = display(titles[c]) + (f"\n{d['label']}" if "label" in d else "")
            ax.set_title(title, fontsize=TITLE_PT if "label" not in d else TICK_PT + 1)
    for ax in axes.ravel():
        for h in [*ax.patches, *ax.lines]:
            lab = h.get_label()
            if lab and not lab.startswith("_"):
                handles.setdefault(lab, h)
    keys = sorted(handles, key=lambda k: _legend_rank(k, s))
    bottom.legend(
        [handles[k] for k in keys],
        keys,
        loc="center",
        ncols=3,
        fontsize=TICK_PT,
        frameon=False,
        handler_map=HANDLER_MAP,
    )
    return fig


def figure_to_array(fig: Figure) -> np.ndarray:
    """``(H, W, 3)`` uint8 RGB rendering of ``fig`` (for TensorBoard ``add_image``)."""
    fig.canvas.draw()
    rgba = np.asarray(fig.canvas.buffer_rgba())
    return rgba[..., :3].copy()
