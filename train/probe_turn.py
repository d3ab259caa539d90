"""Filter consistency of the hand controller's point turn: rate-limited vs one odometry command.

    python train/probe_turn.py --trials 2000 --landmarks 0 10 --angles 0.3 1 2 3

One leg per trial: the hand controller turns by ``phi`` and drives 10 m, from the middle of the default
35 m world, with the default noise, sensor and filter. Each trial draws its own landmarks (uniform, the
same for both modes) and both modes share the noise stream. For each ``(landmarks, phi)`` it prints the
median and mean final pose-covariance trace, the fraction of trials where the single command ends with
the *lower* trace, the true position MSE, and the mean pose NEES (3 for a consistent filter; Bar-Shalom,
Li & Kirubarajan 2001, Sec. 5.4). Markdown table on stdout, optionally JSON.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import torch

from torchslam import initial_belief
from torchslam.config import build
from torchslam.config.sim import GROUPS
from torchslam.consistency import nees, pose_errors
from torchslam.ekf import POSE_DIM
from torchslam.noise import GroupedNoise

F64 = torch.float64


def probe(trials: int, num_landmarks: int, phi: float, seed: int, leg: float = 10.0) -> dict[str, float]:
    """Both hand-turn modes on the same ``trials`` legs; returns the printed statistics."""
    pose = torch.zeros(trials, 3, dtype=F64)
    pose[:, :2] = 17.5
    goal = pose[:, :2] + leg * torch.tensor([math.cos(phi), math.sin(phi)], dtype=F64)
    g = torch.Generator().manual_seed(seed)
    landmarks = torch.rand(trials, num_landmarks, 2, generator=g, dtype=F64) * 35.0
    P0 = build.pose_cov(GROUPS["filter"]())
    out: dict[str, float] = {}
    for mode in ("rate", "single"):
        groups = {name: GROUPS[name]() for name in ("noise", "sensor", "controller", "filter")}
        groups["controller"].hand_turn = mode
        sim = build.simulator(**groups)
        res = sim.leg(
            true_pose=pose,
            belief=initial_belief(pose, P0, num_landmarks),
            landmarks=landmarks,
            goal=goal,
            action=None,
            noise=GroupedNoise.independent(trials, seed + 1),
        )
        err = pose_errors(res.true_pose, res.belief.mean[:, :POSE_DIM])
        e2 = nees(err, res.belief.cov[:, :POSE_DIM, :POSE_DIM])
        out[f"{mode}_trace"] = res.pose_trace
        out[f"{mode}_trace_median"] = float(res.pose_trace.median())
        out[f"{mode}_trace_mean"] = float(res.pose_trace.mean())
        out[f"{mode}_pos_mse"] = float(err[:, :2].square().sum(-1).mean())
        out[f"{mode}_nees"] = float(e2.mean())
    out["single_lower_fraction"] = float((out.pop("single_trace") < out.pop("rate_trace")).double().mean())
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=2000)
    ap.add_argument("--landmarks", type=int, nargs="+", default=[0, 10])
    ap.add_argument("--angles", type=float, nargs="+", default=[0.3, 1.0, 2.0, 3.0], help="turns [rad]")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    if args.trials < 1:
        ap.error(f"--trials: must be >= 1, got {args.trials}")
    rows = []
    cols = (
        "rate_trace_median single_trace_median rate_trace_mean single_trace_mean single_lower_fraction "
        "rate_pos_mse single_pos_mse rate_nees single_nees"
    ).split()
    print("| landmarks | phi [rad] | " + " | ".join(cols) + " |")
    print("| --- " * (len(cols) + 2) + "|")
    for L in args.landmarks:
        for phi in args.angles:
            r = {"landmarks": L, "phi": phi, **probe(args.trials, L, phi, args.seed)}
            rows.append(r)
            print(f"| {L} | {phi:g} | " + " | ".join(f"{r[c]:.3g}" for c in cols) + " |")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
