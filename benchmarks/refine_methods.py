#!/usr/bin/env python
"""How often decision-time refinement improves its starting action, by method and setting.

    .venv/bin/python benchmarks/refine_methods.py --checkpoint <one-step run> [--world default] [--states 100]
        [--seed 7] [--no-write]

The starting actions are the checkpoint's on ``--states`` one-leg states of the *development* seed
``--seed`` (``torchslam.evaluation.sample_trials``; 7 by default: not the evaluation seed 1, not the
training seed 0), so the settings chosen from this table were not chosen on the comparison's trials. For
every row, ``torchslam.refine.refine_actions`` refines every state's starting action in its own belief
worlds (the same worlds and noise for every row with the same number of draws): the fraction of states
whose objective (the mean end-of-leg pose trace over the draws) it strictly lowered, the mean gain, and
the wall time of the whole batch (one thread). The table replaces the section between
``<!-- refine_methods:start -->`` and ``<!-- refine_methods:end -->`` of ``docs/differentiable.md``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import common
import torch

from torchslam.config import build
from torchslam.config.sim import FilterConfig, WorldConfig
from torchslam.evaluation import TrialSettings, sample_trials
from torchslam.refine import DecisionSettings, refine_actions
from torchslam.runs import Checkpoint

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "differentiable.md"
ROWS = (  # (method, steps, lr, draws, trial steps)
    ("adam", 5, 0.05, 4, 1),
    ("adam", 5, 0.02, 4, 1),
    ("adam", 5, 0.05, 16, 1),
    ("adam", 5, 0.02, 16, 1),
    ("linesearch", 3, 0.05, 4, 7),
    ("linesearch", 5, 0.05, 4, 7),
    ("linesearch", 5, 0.05, 4, 3),
    ("linesearch", 5, 0.05, 16, 7),
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--checkpoint", required=True, help="a one-step run directory (its actions are the starts)"
    )
    ap.add_argument("--world", choices=common.WORLDS, default="default", help="the simulated world")
    ap.add_argument("--states", type=int, default=100)
    ap.add_argument(
        "--seed", type=int, default=7, help="development seed of the states (not an evaluation seed)"
    )
    ap.add_argument("--out", type=Path, default=DOC)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    if not args.no_write:
        common.require_section(args.out, "refine_methods")
    torch.set_num_threads(1)
    w = common.world(args.world)
    sim = common.simulator(w)
    world = build.world_settings(WorldConfig())
    box = build.action_box(w["actions"])
    policy = Checkpoint.open(args.checkpoint, dtype=torch.float64).policy
    trials = sample_trials(
        TrialSettings(args.states, 1, 1, world), pose_cov=build.pose_cov(FilterConfig()), seed=args.seed
    )
    start = policy.act(1, trials.belief.pose, trials.waypoints)
    rows = []
    for method, steps, lr, draws, backtrack in ROWS:
        s = DecisionSettings(
            steps=steps, lr=lr, draws=draws, method=method, backtrack=backtrack, world_size=world.size, seed=3
        )
        t0 = time.perf_counter()
        with torch.enable_grad():
            r = refine_actions(
                sim,
                trials.belief,
                trials.waypoints[:, 0],
                start,
                box=box,
                settings=s,
                key=(args.seed, "refine"),
            )
        seconds = time.perf_counter() - t0
        improved = float((r.best_objective < r.start_objective).double().mean())
        gain = float((r.start_objective - r.best_objective).mean())
        trial = str(backtrack) if method == "linesearch" else "-"
        rows.append(
            (method, steps, lr, draws, trial, f"{100 * improved:.0f} %", f"{gain:.3f}", f"{seconds:.0f}")
        )
        print(rows[-1], file=sys.stderr, flush=True)
    cmd = common.command_line()
    headers = ["method", "steps", "lr", "draws", "trial steps", "improved", "mean gain", "seconds"]
    body = "\n".join(
        [
            f"Measured by `{cmd}` on {time.strftime('%Y-%m-%d')} in world `{args.world}` "
            f"({common.WORLD_NAMES[args.world]}): {args.states} one-leg states of development seed {args.seed}, "
            "the starting actions the checkpoint's; seconds: the whole batch on the shared 2-core machine.",
            "",
            common.table(headers, rows),
        ]
    )
    print(body)
    if not args.no_write:
        common.write_section(args.out, "refine_methods", body)


if __name__ == "__main__":
    main()
