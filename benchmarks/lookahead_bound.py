#!/usr/bin/env python
"""How much can look-ahead at leg 1 buy over the iterated one-step gradient actor? (docs/differentiable.md)

    .venv/bin/python benchmarks/lookahead_bound.py --grad1 <one-step gradient run> [--grad4 <four-step run> ...]
        [--world default] [--states 400] [--draws 16] [--seed 2] [--no-write]

The multi-step bound of :mod:`torchslam.bounds` (claim C6; docs/calibration.md) with the one-step rule of
legs ``2..4`` replaced by the trained one-step actor of ``--grad1`` (the policy a four-step gradient
actor is compared with): on ``--states`` training-distribution states with 4 waypoints (PSDP's proposal
distribution, stream ``(--seed, "lookahead-states")``; the default seed 2 is neither the training seed 0
nor the evaluation seed 1), every one of the 160 PSDP actions, the one-step actor's own action and the
first action of every ``--grad4`` run start leg 1 in ``--draws`` draws (common random numbers within a
draw), and legs 2-4 follow the one-step actor (:func:`torchslam.bounds.actor_multistep_values`).
Reported, as win rates over the iterated one-step actor after 4 legs (ties half) and mean pose trace:
the per-draw oracle, the world-aware choice, the look-ahead policy of the 4 waypoints' features (kernel
smoothing, leave-one-out, bandwidth chosen on the choosing half of the draws), one action for all
states (all scored on the other half, :func:`torchslam.bounds.multistep_bounds`), and the ``--grad4``
runs' first actions (nothing chosen: all draws). The table replaces the section between
``<!-- lookahead_bound:start -->`` and ``<!-- lookahead_bound:end -->`` of ``docs/research/2026-12-17-lookahead-bound.md``.

Cost: ``states x draws x (163 + K) x 4`` legs (400 x 16 x 164 x 4 = 4.2 M, about 12-15 min on one core).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import common
import numpy as np
import torch

import torchslam
from torchslam.bounds import actor_multistep_values, multistep_bounds
from torchslam.config import build
from torchslam.config.sim import FilterConfig, WorldConfig
from torchslam.mdp import sample_start_states
from torchslam.noise import derive_seed

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "research" / "2026-12-17-lookahead-bound.md"
T = 4


def first_actor(run: str):
    """The first step of a gradient run as a callable of the 4 waypoints' features."""
    steps = torchslam.load_policy(run).classifiers
    a = steps[0]
    if not hasattr(a, "in_dim"):
        raise SystemExit(f"error: {run}: not a gradient-trained run (its steps are {type(a).__name__})")
    return lambda x: a(x[:, : a.in_dim]).to(x.dtype)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grad1", required=True, help="the one-step gradient run that drives legs 2-4")
    ap.add_argument(
        "--grad4", nargs="*", default=[], help="four-step gradient runs whose first action is valued"
    )
    ap.add_argument("--world", choices=common.WORLDS, default="default")
    ap.add_argument("--states", type=int, default=400)
    ap.add_argument("--draws", type=int, default=16)
    ap.add_argument("--seed", type=int, default=2)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", type=Path, default=DOC)
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    if args.seed == 1:
        raise SystemExit("error: --seed: 1 is the evaluation seed; choose another (default 2)")
    if args.states < 2 or args.draws < 2:
        raise SystemExit(f"error: --states, --draws: need >= 2 each, got {args.states}, {args.draws}")
    if not args.no_write:
        common.require_section(args.out, "lookahead_bound")
    torch.set_num_threads(args.threads)
    w = common.world(args.world)
    sim = common.simulator(w)
    world = build.world_settings(WorldConfig())
    actions = build.actions(w["actions"], 160)
    g = torch.Generator().manual_seed(derive_seed(args.seed, "lookahead-states"))
    states = sample_start_states(
        args.states, num_waypoints=T, world=world, pose_cov=build.pose_cov(FilterConfig()), generator=g
    ).to(dtype=torch.float32)
    one = first_actor(args.grad1)
    others = [first_actor(r) for r in args.grad4]
    t0 = time.perf_counter()
    v = actor_multistep_values(
        sim, [one] * T, actions, states, args.draws, seed=args.seed, world=world, others=tuple(others)
    )
    seconds = time.perf_counter() - t0
    A = actions.shape[0]
    b = multistep_bounds(v.values[:, :, : A + 1], np.full(args.states, A), v.features, v.start)
    base = v.values[:, :, A]
    rows = [
        ("per-draw oracle (knows the noise)", b["per_draw_oracle"], b["trace_per_draw_oracle"], "D_2"),
        ("world-aware (knows the landmarks)", b["world_aware"], b["trace_world_aware"], "D_2"),
        (
            f"look-ahead: the 4 waypoints' features (h = {b['look_ahead_bandwidth']:g})",
            b["look_ahead"],
            b["trace_look_ahead"],
            "D_2",
        ),
        ("one action for every state", b["one_action"], b["trace_one_action"], "D_2"),
        ("the iterated one-step actor", b["iterated_one_step"], b["trace_iterated_one_step"], "D_2"),
    ]
    for k, run in enumerate(args.grad4):
        col = v.values[:, :, A + 1 + k]
        win = float(((col > base) + 0.5 * (col == base)).mean())
        rows.append((f"first action of `{run}`", win, float((v.start[:, None] - col).mean()), "all"))
    cmd = common.command_line()
    lines = [
        f"Measured by `{cmd}` on {time.strftime('%Y-%m-%d')} in world `{args.world}` "
        f"({common.WORLD_NAMES[args.world]}); {args.states} training-distribution states of seed {args.seed} "
        f"with 4 waypoints, {args.draws} draws each, {A} actions + the actor's own + {len(others)} learned "
        f"first action(s) per draw, legs 2-4 by the one-step actor of `{args.grad1}`; "
        f"{v.values.size * T:,} legs, {seconds:.0f} s on the shared 2-core machine, {v.capped_legs} capped.",
        "",
        "| first action at leg 1 | win rate over the iterated one-step actor (4 legs, ties half) | "
        "mean pose trace after 4 legs | scored on |",
        "| --- | --- | --- | --- |",
    ]
    lines += [f"| {name} | {win:.3f} | {tr:.4f} | {on} |" for name, win, tr, on in rows]
    lines.append("")
    lines.append(
        f"The look-ahead policy changes the first action in {100 * (1 - b['look_ahead_same_first']):.1f} % of "
        "the states; its win rate by bandwidth: "
        + ", ".join(f"{h:g}: {x:.3f}" for h, x in b["look_ahead_by_h"].items())
        + "."
    )
    table = "\n".join(lines)
    print(table)
    if not args.no_write:
        common.write_section(args.out, "lookahead_bound", table)


if __name__ == "__main__":
    main()
