#!/usr/bin/env python
"""Fig. 1 / claim C3: how the learned path shape depends on the rotation-to-translation noise ratio.

Three stages, each a Hydra multirun of the real scripts (``--dry-run`` prints the commands only):

    python train/sweep_c3.py train    --dir logs/paper/c3      # one one-step policy per noise setting
    python train/sweep_c3.py evaluate --dir logs/paper/c3      # each checkpoint vs hand, its own noise
    python train/sweep_c3.py collect  --dir logs/paper/c3 --out docs/figures/c3.png
    python train/sweep_c3.py all      --dir logs/paper/c3 --out docs/figures/c3.png

``train`` runs ``train/psdp.py -m experiment=paper_one_step noise.sigma_theta=... noise.sigma_trans=...``
into ``<dir>/train/<job>``; ``evaluate`` runs ``train/evaluate.py -m eval_experiment=c3
checkpoint=<dir>/train/0,<dir>/train/1,...`` into ``<dir>/eval/<job>`` (the noise of every evaluation is
inherited from its checkpoint); ``collect`` reads ``<dir>/eval/*/metrics.json`` and plots
``path_length_ratio`` and ``max_abs_turn_rad`` of the learned policy and the hand controller against
``sigma_theta / sigma_trans``, and prints them as a Markdown table. The paper's claim: high rotation noise
gives curved learned paths (ratio and turn far from the hand controller's), low rotation noise gives
paths close to the distance-optimal one.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SIGMA_THETA = "0.01,0.03,0.1,0.3,1.0"  # [rad/rad]
SIGMA_TRANS = "0.05"  # [m/m] (add e.g. 0.01,0.05,0.2 for a second axis)


def train_command(args: argparse.Namespace) -> list[str]:
    return [
        sys.executable,
        str(ROOT / "train" / "psdp.py"),
        "-m",
        f"experiment={args.experiment}",
        f"noise.sigma_theta={args.sigma_theta}",
        f"noise.sigma_trans={args.sigma_trans}",
        f"hydra.sweep.dir={args.dir / 'train'}",
        "hydra.sweep.subdir=${hydra.job.num}",
        *args.train_args,
    ]


def checkpoints(args: argparse.Namespace) -> list[Path]:
    found = sorted(
        (p.parent.parent for p in (args.dir / "train").glob("*/policy/manifest.json")),
        key=lambda p: (len(p.name), p.name),
    )
    if not found and not args.dry_run:
        raise SystemExit(f"error: --dir: no trained checkpoints under {args.dir / 'train'} (run 'train')")
    return found


def eval_command(args: argparse.Namespace) -> list[str]:
    ckpts = checkpoints(args) or [args.dir / "train" / "<job>"]
    bad = [str(c) for c in ckpts if "," in str(c)]
    if bad:
        raise SystemExit(f"error: --dir: checkpoint paths must not contain ',', got {bad[0]}")
    return [
        sys.executable,
        str(ROOT / "train" / "evaluate.py"),
        "-m",
        "eval_experiment=c3",
        "checkpoint=" + ",".join(str(c) for c in ckpts),
        f"seed={args.seed}",
        f"hydra.sweep.dir={args.dir / 'eval'}",
        "hydra.sweep.subdir=${hydra.job.num}",
        *args.eval_args,
    ]


def run(cmd: list[str], dry: bool) -> None:
    print(" ".join(f"'{c}'" if "$" in c else c for c in cmd))
    sys.stdout.flush()
    if not dry:
        r = subprocess.run(cmd, cwd=ROOT)
        if r.returncode != 0:
            raise SystemExit(r.returncode)


def collect(args: argparse.Namespace) -> None:
    from torchslam.plotting.evaluation import plot_noise_sweep

    rows = [json.loads(p.read_text()) for p in sorted((args.dir / "eval").glob("*/metrics.json"))]
    if not rows:
        raise SystemExit(f"error: --dir: no */metrics.json under {args.dir / 'eval'} (run 'evaluate')")
    rows.sort(
        key=lambda r: (
            r["config"]["effective"]["noise"]["sigma_trans"],
            r["config"]["effective"]["noise"]["sigma_theta"],
        )
    )
    print(
        "| sigma_theta | sigma_trans | ratio | rl path ratio | hand path ratio | rl max turn [rad] | "
        "hand max turn [rad] | win pose | trials |"
    )
    print("|" + " --- |" * 9)
    for r in rows:
        n = r["config"]["effective"]["noise"]
        rl, hand = r["rl"], r["hand"]
        print(
            f"| {n['sigma_theta']:g} | {n['sigma_trans']:g} | {n['sigma_theta'] / n['sigma_trans']:.3g} | "
            f"{rl['path_length_ratio']:.4f} +- {rl['sem']['path_length_ratio']:.2g} | "
            f"{hand['path_length_ratio']:.4f} | {rl['max_abs_turn_rad']:.3f} +- "
            f"{rl['sem']['max_abs_turn_rad']:.2g} | {hand['max_abs_turn_rad']:.3f} | "
            f"{r['win_rate']['pose_trace']:.3f} | {r['trials']} |"
        )
    if args.out is not None:
        fig = plot_noise_sweep(rows)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(args.out, dpi=args.dpi)
        print(f"wrote {args.out}")


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("stage", choices=("train", "evaluate", "collect", "all"))
    p.add_argument("--dir", type=Path, default=Path("logs/c3"), help="root of the sweep")
    p.add_argument("--sigma-theta", default=SIGMA_THETA, help="comma-separated [rad/rad]")
    p.add_argument("--sigma-trans", default=SIGMA_TRANS, help="comma-separated [m/m]")
    p.add_argument("--experiment", default="paper_one_step", help="training preset (conf/experiment/)")
    p.add_argument("--seed", type=int, default=1, help="eval seed (differs from the training seed 0)")
    p.add_argument("--train-args", nargs="*", default=[], help="extra overrides for train/psdp.py")
    p.add_argument("--eval-args", nargs="*", default=[], help="extra overrides for train/evaluate.py")
    p.add_argument("--out", type=Path, default=None, help="PNG, e.g. docs/figures/c3.png")
    p.add_argument("--dpi", type=int, default=110)
    p.add_argument("--dry-run", action="store_true", help="print the commands, run nothing")
    args = p.parse_args(argv)
    args.dir = args.dir.resolve()
    if args.stage in ("train", "all"):
        run(train_command(args), args.dry_run)
    if args.stage in ("evaluate", "all"):
        run(eval_command(args), args.dry_run)
    if args.stage in ("collect", "all") and not args.dry_run:
        collect(args)


if __name__ == "__main__":
    main()
