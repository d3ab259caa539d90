"""Figure of a replay: true, estimated and dead-reckoning trajectories with the map; errors over time.

Uses matplotlib's object API with the Agg canvas (no pyplot state, no display needed); colours, names and
font sizes: :mod:`torchslam.plotting.style`.

Example:
    >>> fig = plot_replay(log, result)                      # doctest: +SKIP
    >>> fig.savefig("replay.png", dpi=150)                  # doctest: +SKIP
"""

from __future__ import annotations

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Ellipse

from ..datasets.log import SlamLog
from ..replay import ReplayResult
from ..types import LANDMARK_DIM, POSE_DIM
from .style import HANDLER_MAP, OKABE_ITO, TICK_PT, TITLE_PT, new_figure, style_axes

__all__ = ["plot_replay"]

TRUTH_COLOR = OKABE_ITO["black"]
ESTIMATE_COLOR = OKABE_ITO["sky_blue"]
DEAD_RECKONING_COLOR = OKABE_ITO["orange"]
LANDMARK_COLOR = OKABE_ITO["reddish_purple"]  # as in the trajectory figures


def _ellipse(mean: np.ndarray, cov: np.ndarray, n_std: float, **kw) -> Ellipse:
    vals, vecs = np.linalg.eigh(0.5 * (cov + cov.T))
    vals = np.clip(vals, 0.0, None)
    angle = np.degrees(np.arctan2(vecs[1, 1], vecs[0, 1]))
    return Ellipse(mean, 2 * n_std * np.sqrt(vals[1]), 2 * n_std * np.sqrt(vals[0]), angle=angle, **kw)


def _legend_below(ax: Axes, ncols: int) -> None:
    """The axes' legend under its x label, outside the data (constrained layout keeps room for it)."""
    ax.legend(
        loc="upper center",
        bbox_to_anchor=(0.5, -0.14),
        ncols=ncols,
        fontsize=TICK_PT,
        frameon=False,
        handler_map=HANDLER_MAP,
    )


def plot_replay(
    log: SlamLog, result: ReplayResult, *, title: str | None = None, n_std: float = 2.0
) -> Figure:
    """Two panels: the map (trajectories, landmarks with ``n_std`` ellipses) and errors over time, each
    with its legend below it.

    Args:
        log: the replayed log (its truth, if any, is drawn).
        result: the output of :func:`torchslam.replay.replay`.
        title: figure title.
        n_std: size of the landmark covariance ellipses [std].

    Returns:
        A :class:`matplotlib.figure.Figure` on an Agg canvas.
    """
    est = result.poses.detach().cpu().numpy()
    dead = result.dead_reckoning.detach().cpu().numpy()
    pos_var = result.pose_covs[:, 0, 0] + result.pose_covs[:, 1, 1]
    pos_std = pos_var.clamp_min(0).sqrt().detach().cpu().numpy()  # [m]
    mean = result.final.mean[0].detach().cpu().numpy()
    cov = result.final.cov[0].detach().cpu().numpy()
    init = result.final.initialized[0].cpu().numpy()
    L = log.num_landmarks
    t = log.step_times if log.step_times is not None else np.arange(log.num_steps + 1, dtype=np.float64)
    t_label = "time [s]" if log.step_times is not None else "step [-]"

    fig = new_figure(13.0, 6.8)
    ax_map, ax_err = fig.subplots(1, 2, width_ratios=(1.1, 1.0))

    # 1. map: trajectories and landmarks
    if log.true_poses is not None:
        ax_map.plot(log.true_poses[:, 0], log.true_poses[:, 1], color=TRUTH_COLOR, lw=1.3, label="true path")
    ax_map.plot(dead[:, 0], dead[:, 1], color=DEAD_RECKONING_COLOR, lw=1.2, ls="--", label="dead reckoning")
    ax_map.plot(est[:, 0], est[:, 1], color=ESTIMATE_COLOR, lw=1.5, label="EKF-SLAM estimate")
    ax_map.plot(*est[0, :2], "o", color="k", mfc="white", mew=1.2, ms=7, label="start")
    if log.true_landmarks is not None:
        ax_map.plot(
            log.true_landmarks[:, 0],
            log.true_landmarks[:, 1],
            "*",
            color=TRUTH_COLOR,
            ms=11,
            mfc="none",
            label="true landmark",
        )
    lm = mean[POSE_DIM:].reshape(L, LANDMARK_DIM)
    ax_map.plot(
        lm[init, 0], lm[init, 1], "x", color=LANDMARK_COLOR, ms=7, mew=1.5, label="landmark estimate (id)"
    )
    for k, j in enumerate(np.flatnonzero(init)):
        i = POSE_DIM + LANDMARK_DIM * j
        ax_map.add_patch(
            _ellipse(
                lm[j], cov[i : i + 2, i : i + 2], n_std, fill=False, ec=LANDMARK_COLOR, lw=0.9,
                label=f"landmark {n_std:g}-sigma ellipse" if k == 0 else "_nolegend_",
            )
        )  # fmt: skip
        ax_map.annotate(
            str(int(log.landmark_ids[j])), lm[j], textcoords="offset points", xytext=(4, 4), fontsize=TICK_PT
        )
    ax_map.set_aspect("equal", adjustable="datalim")
    ax_map.margins(0.05)
    style_axes(ax_map, xlabel="x [m]", ylabel="y [m]", title="trajectories and map")
    _legend_below(ax_map, ncols=3)

    # 2. errors (with truth) and pose uncertainty over time
    if log.true_poses is not None:
        ok = np.isfinite(log.true_poses).all(axis=1)
        for traj, color, label in (
            (est, ESTIMATE_COLOR, "EKF-SLAM"),
            (dead, DEAD_RECKONING_COLOR, "dead reckoning"),
        ):
            err = np.linalg.norm(traj[ok, :2] - log.true_poses[ok, :2], axis=1)
            ax_err.plot(t[ok], err, color=color, lw=1.1, label=f"{label} position error")
    ax_err.plot(
        t, pos_std, color="k", lw=1.1, ls=":", label="filter position std $\\sqrt{\\sigma_x^2 + \\sigma_y^2}$"
    )
    seen = np.zeros(log.num_steps + 1, dtype=bool)
    seen[log.meas_step] = True
    ax_err.plot(t[seen], np.zeros(seen.sum()), "|", color="0.5", ms=6, label="steps with readings")
    ax_err.set_yscale("symlog", linthresh=0.1)
    style_axes(
        ax_err,
        xlabel=t_label,
        ylabel="position error, position std [m]",
        title="position error and uncertainty (y: linear below 0.1 m, log above)",
    )
    _legend_below(ax_err, ncols=2)
    if title:
        fig.suptitle(title, fontsize=TITLE_PT + 1)
    return fig
