"""Figure of a replay: true, estimated and dead-reckoning trajectories with the map; errors over time.

Uses matplotlib's object API with the Agg canvas (no pyplot state, no display needed).

Example:
    >>> fig = plot_replay(log, result)                      # doctest: +SKIP
    >>> fig.savefig("replay.png", dpi=120)                  # doctest: +SKIP
"""

from __future__ import annotations

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Ellipse

from ..datasets.log import SlamLog
from ..replay import ReplayResult
from ..types import LANDMARK_DIM, POSE_DIM

__all__ = ["plot_replay"]


def _ellipse(mean: np.ndarray, cov: np.ndarray, n_std: float, **kw) -> Ellipse:
    vals, vecs = np.linalg.eigh(0.5 * (cov + cov.T))
    vals = np.clip(vals, 0.0, None)
    angle = np.degrees(np.arctan2(vecs[1, 1], vecs[0, 1]))
    return Ellipse(mean, 2 * n_std * np.sqrt(vals[1]), 2 * n_std * np.sqrt(vals[0]), angle=angle, **kw)


def plot_replay(
    log: SlamLog, result: ReplayResult, *, title: str | None = None, n_std: float = 2.0
) -> Figure:
    """Two panels: the map (trajectories, landmarks with ``n_std`` ellipses) and errors over time.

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
    t_label = "time [s]" if log.step_times is not None else "step"

    fig = Figure(figsize=(13, 6), layout="constrained")
    FigureCanvasAgg(fig)
    ax_map, ax_err = fig.subplots(1, 2, width_ratios=(1.1, 1.0))

    # 1. map: trajectories and landmarks
    if log.true_poses is not None:
        ax_map.plot(log.true_poses[:, 0], log.true_poses[:, 1], color="k", lw=1.2, label="ground truth")
    ax_map.plot(dead[:, 0], dead[:, 1], color="tab:orange", lw=0.9, ls="--", label="dead reckoning")
    ax_map.plot(est[:, 0], est[:, 1], color="tab:blue", lw=1.0, label="EKF-SLAM estimate")
    ax_map.plot(*est[0, :2], "o", color="tab:green", ms=6, label="start")
    if log.true_landmarks is not None:
        ax_map.plot(
            log.true_landmarks[:, 0],
            log.true_landmarks[:, 1],
            "k*",
            ms=10,
            mfc="none",
            label="true landmarks",
        )
    lm = mean[POSE_DIM:].reshape(L, LANDMARK_DIM)
    ax_map.plot(lm[init, 0], lm[init, 1], "x", color="tab:red", ms=7, mew=1.5, label="estimated landmarks")
    for j in np.flatnonzero(init):
        i = POSE_DIM + LANDMARK_DIM * j
        ax_map.add_patch(
            _ellipse(lm[j], cov[i : i + 2, i : i + 2], n_std, fill=False, color="tab:red", lw=0.8, alpha=0.7)
        )
        ax_map.annotate(
            str(int(log.landmark_ids[j])), lm[j], textcoords="offset points", xytext=(4, 4), fontsize=7
        )
    ax_map.set_aspect("equal", adjustable="datalim")
    ax_map.set_xlabel("x [m]")
    ax_map.set_ylabel("y [m]")
    ax_map.set_title(f"trajectories and map ({n_std:g}-sigma landmark ellipses)")
    ax_map.grid(alpha=0.3)
    ax_map.legend(loc="best", fontsize=8)

    # 2. errors (with truth) and pose uncertainty over time
    if log.true_poses is not None:
        ok = np.isfinite(log.true_poses).all(axis=1)
        for traj, color, label in ((est, "tab:blue", "EKF-SLAM"), (dead, "tab:orange", "dead reckoning")):
            err = np.linalg.norm(traj[ok, :2] - log.true_poses[ok, :2], axis=1)
            ax_err.plot(t[ok], err, color=color, lw=0.9, label=f"{label} position error")
    ax_err.plot(
        t, pos_std, color="tab:purple", lw=0.9, ls=":", label="filter position std sqrt(var x + var y)"
    )
    seen = np.zeros(log.num_steps + 1, dtype=bool)
    seen[log.meas_step] = True
    ax_err.plot(t[seen], np.zeros(seen.sum()), "|", color="gray", ms=6, label="steps with readings")
    ax_err.set_xlabel(t_label)
    ax_err.set_ylabel("[m] (linear below 0.1, log above)")
    ax_err.set_yscale("symlog", linthresh=0.1)
    ax_err.set_title("position error and position uncertainty")
    ax_err.grid(alpha=0.3)
    ax_err.legend(loc="upper left", fontsize=8)
    if title:
        fig.suptitle(title)
    return fig
