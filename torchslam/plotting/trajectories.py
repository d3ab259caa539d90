"""Learned-vs-hand trajectory figures (Kollar & Roy Figs. 1 and 4). Plotting only: takes arrays, returns
a matplotlib Figure (Agg, no display needed)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.patches import Ellipse  # noqa: E402


def covariance_ellipse(mean: np.ndarray, cov: np.ndarray, nsigma: float = 2.0, **kw) -> Ellipse:
    """``nsigma`` ellipse of a 2-D Gaussian."""
    vals, vecs = np.linalg.eigh(0.5 * (cov + cov.T))
    vals = np.clip(vals, 0.0, None)
    angle = np.degrees(np.arctan2(vecs[1, 1], vecs[0, 1]))
    return Ellipse(mean, 2 * nsigma * np.sqrt(vals[1]), 2 * nsigma * np.sqrt(vals[0]), angle=angle, **kw)


def plot_episode_pairs(
    episodes: list[dict[str, dict[str, np.ndarray]]],
    *,
    size: float,
    titles: tuple[str, str] = ("learned", "hand"),
    ellipse_every: int = 0,
) -> Figure:
    """One row per episode, two columns (learned, hand).

    Each episode is ``{"learned": d, "hand": d}`` with ``d`` holding ``true (T, 3)``, ``est (T, 3)``,
    ``pose_cov (T, 3, 3)``, ``landmarks (L, 2)``, ``waypoints (K, 2)``, ``start (3,)`` and optionally
    ``landmark_est (L, 2)``, ``landmark_cov (L, 2, 2)``, ``mapped (L,)``, ``label`` (text under the title).
    """
    n = len(episodes)
    fig, axes = plt.subplots(n, 2, figsize=(9, 4.2 * n), squeeze=False)
    for r, ep in enumerate(episodes):
        for c, key in enumerate(("learned", "hand")):
            ax = axes[r, c]
            d = ep[key]
            ax.plot(d["landmarks"][:, 0], d["landmarks"][:, 1], "k^", ms=5, label="landmark")
            if "landmark_est" in d:
                m = d.get("mapped", np.ones(len(d["landmark_est"]), bool))
                ax.plot(d["landmark_est"][m, 0], d["landmark_est"][m, 1], "m+", ms=7, label="mapped")
                if "landmark_cov" in d:
                    for j in np.flatnonzero(m):
                        ax.add_patch(
                            covariance_ellipse(
                                d["landmark_est"][j], d["landmark_cov"][j], fill=False, color="m", lw=0.8
                            )
                        )
            ax.plot(d["true"][:, 0], d["true"][:, 1], "b-", lw=1.5, label="true")
            ax.plot(d["est"][:, 0], d["est"][:, 1], "g--", lw=1.0, label="estimate")
            if ellipse_every > 0:
                for k in range(0, len(d["est"]), ellipse_every):
                    ax.add_patch(
                        covariance_ellipse(
                            d["est"][k, :2], d["pose_cov"][k, :2, :2], fill=False, color="g", lw=0.6
                        )
                    )
            wp = d["waypoints"]
            ax.plot(wp[:, 0], wp[:, 1], "r*", ms=10, label="waypoint")
            for k, (x, y) in enumerate(wp):
                ax.annotate(str(k + 1), (x, y), textcoords="offset points", xytext=(4, 4), color="r")
            s = d["start"]
            ax.arrow(s[0], s[1], 0.8 * np.cos(s[2]), 0.8 * np.sin(s[2]), width=0.08, color="k")
            ax.set_xlim(-1, size + 1)
            ax.set_ylim(-1, size + 1)
            ax.set_aspect("equal")
            ax.set_title(titles[c] + (f"\n{d['label']}" if "label" in d else ""), fontsize=9)
            if r == 0 and c == 0:
                ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    return fig


def figure_to_array(fig: Figure) -> np.ndarray:
    """``(H, W, 3)`` uint8 RGB rendering of ``fig`` (for TensorBoard ``add_image``)."""
    fig.canvas.draw()
    rgba = np.asarray(fig.canvas.buffer_rgba())
    return rgba[..., :3].copy()
