#!/usr/bin/env python
"""A narrow corridor pulls learned paths towards the start-goal line (Kollar & Roy Sec. IV-D; docs/differentiable.md).

    .venv/bin/python benchmarks/corridor_figure.py --free <run> --corridor <run trained with
        reward.corridor_width=w> [--world short_range] [--trials 200] [--seed 1] [--out docs/figures/corridor.png]

Both policies drive one leg of the same held-out trials (eval seed ``--seed``; same noise) in the world of
``--world`` (default ``short_range``, the pre-calibration world the figure and the numbers of
``docs/differentiable.md`` were measured in; ``default``: the calibrated ``conf/*/default.yaml``;
docs/calibration.md); the figure draws the true paths of the first ``--draw`` trials with the corridor of the second run's
width around each start-goal line, and the script prints, for both, the mean largest distance from the
line and the fraction of legs outside the corridor over all ``--trials`` trials (and the hand
controller's, for reference).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import common
import numpy as np
import torch

from torchslam.config import build
from torchslam.config.sim import FilterConfig, WorldConfig
from torchslam.evaluation import TrialSettings, eval_seeds, evaluate, sample_trials
from torchslam.runs import Checkpoint

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--free", required=True, help="run directory trained without a corridor")
    ap.add_argument("--corridor", required=True, help="run directory trained with reward.corridor_width")
    ap.add_argument(
        "--world",
        choices=common.WORLDS,
        default="short_range",
        help="simulated world: the Hydra groups noise/sensor/controller/actions=<world> (default short_range, "
        "the pre-calibration world of docs/differentiable.md's corridor numbers; docs/calibration.md)",
    )
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--draw", type=int, default=6)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "figures" / "corridor.png")
    args = ap.parse_args()
    torch.set_num_threads(1)
    free, corr = (Checkpoint.open(p, dtype=torch.float64) for p in (args.free, args.corridor))
    width = float(corr.config["reward"]["corridor_width"])
    w = common.world(args.world)
    sim = common.simulator(w)
    world = build.world_settings(WorldConfig())
    trials = sample_trials(
        TrialSettings(args.trials, 1, 1, world), pose_cov=build.pose_cov(FilterConfig()), seed=args.seed
    )
    sides = {"free": free.policy, "corridor": corr.policy, "hand": None}
    results, summary = evaluate(
        sim,
        sides,
        trials,
        num_legs=1,
        noise_seed=eval_seeds(args.seed)["noise"],
        world_size=world.size,
        record=True,
        pairs=(("corridor", "free"),),
        corridor_width=width,
    )
    lines = [
        f"corridor width {width} m, {args.trials} one-leg trials of eval seed {args.seed}, world {args.world}:"
    ]
    for k in sides:
        s = summary[k]
        lines.append(
            f"  {k:8s} mean largest distance from the line {s['max_line_distance']:.3f} m, legs outside "
            f"{s['corridor_violation_trials']:.3f}, pose trace {s['pose_trace']:.4f}, path ratio "
            f"{s['path_length_ratio']:.3f}"
        )
    print("\n".join(lines))

    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    from torchslam.plotting.style import SIDE_COLORS

    colors = {
        "free": SIDE_COLORS["baseline"],
        "corridor": SIDE_COLORS["learned"],
        "hand": SIDE_COLORS["hand"],
    }
    n = min(args.draw, args.trials)
    cols = 3
    rows = (n + cols - 1) // cols
    fig = Figure(figsize=(3.3 * cols, 3.1 * rows + 0.6))
    axes = fig.subplots(rows, cols, squeeze=False)
    start = trials.true_pose[:, :2].numpy()
    goal = trials.waypoints[:, 0].numpy()
    for b, ax in enumerate(axes.flat):
        if b >= n:
            ax.set_visible(False)
            continue
        a, g = start[b], goal[b]
        d = (g - a) / np.linalg.norm(g - a)
        nrm = np.array([-d[1], d[0]]) * width / 2
        band = np.array([a + nrm, g + nrm, g - nrm, a - nrm])
        ax.fill(band[:, 0], band[:, 1], color="0.85", label=f"corridor ({width:g} m)")
        for k in sides:
            p = results[k].legs[0].trajectory.true_pose[:, b, :2].numpy()
            labels = {"free": "learned, no corridor", "corridor": "learned with corridor", "hand": "hand"}
            style = {"free": "-", "corridor": "--", "hand": ":"}[k]  # dashed over solid: equal paths show
            ax.plot(p[:, 0], p[:, 1], style, color=colors[k], lw=1.5, label=labels[k])
        ax.plot(*a, "k^", ms=6)
        ax.plot(*g, "k*", ms=9)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(f"trial {b}", fontsize=9)
        ax.set_xlabel("x [m]", fontsize=8)
        ax.set_ylabel("y [m]", fontsize=8)
        ax.tick_params(labelsize=8)
    h, lab = axes.flat[0].get_legend_handles_labels()
    fig.legend(h, lab, loc="lower center", ncol=4, fontsize=8, frameon=False)
    fig.suptitle(
        f"True paths of one leg (start ^, goal *): PSDP policy trained without and with a {width:g} m corridor",
        fontsize=9,
    )
    fig.subplots_adjust(bottom=0.12, top=0.9, wspace=0.3, hspace=0.35)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=150)
    cmd = common.command_line()
    print(f"wrote {args.out} ({cmd})")


if __name__ == "__main__":
    main()
