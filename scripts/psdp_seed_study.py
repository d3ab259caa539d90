#!/usr/bin/env python
"""The table and the paired-by-seed rule of a PSDP candidate study over training seeds.

    .venv/bin/python scripts/psdp_seed_study.py logs/psdp_b0b4 --ids B0 B4 --seeds 54 55 56 57 58 59 60 61

The study directory holds ``<id>/s<seed>/{one,four,val_c6}`` per candidate and training seed (the
drivers of docs/research/2026-12-25-psdp-budget-seeds.md and 2026-12-25-psdp-b0-b4-confirmation.md):
``val_c6/metrics.json`` is ``train/evaluate.py eval_experiment=c6`` of the four-step run against the
iterated one-step run of the same candidate and seed. Score of a run: the mean of its pose-trace and
map-trace win rates (``comparisons.rl_vs_baseline.win_rate``: strict, a tie is no win). The rule, over the seeds
every candidate finished: the paired difference of each candidate to the first (``--ids``' first, the
default) per seed, its mean and standard error ``sd / sqrt(n)``, and whether mean > 2 SE, with the
candidate's mean pose and map win rates. Prints markdown; reads only, writes nothing.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path


def run_row(root: Path, cid: str, seed: int) -> dict | None:
    """The numbers of one (candidate, seed), or ``None`` when its evaluation has not finished."""
    d = root / cid / f"s{seed}"
    metrics = d / "val_c6" / "metrics.json"
    if not metrics.is_file():
        return None
    c = json.loads(metrics.read_text())["comparisons"]["rl_vs_baseline"]
    four = json.loads((d / "four" / "policy" / "manifest.json").read_text())
    one = json.loads((d / "one" / "policy" / "manifest.json").read_text())

    def chosen(manifest: dict) -> str:
        cells = []
        for _, step in sorted(manifest["steps"].items(), key=lambda kv: -int(kv[0])):  # t = T .. 1
            sel = step.get("selection") or {}
            p = sel.get("params")
            if sel.get("fallback"):
                cells.append("const")
            elif p is None:  # no search: the configured classifier
                cells.append("fixed")
            else:
                cells.append("(" + ", ".join(f"{v}" for v in p.values()) + ")")
        return " ".join(cells)

    pose, mp = c["win_rate"]["pose_trace"], c["win_rate"]["map_trace"]
    return {
        "pose": pose,
        "pose_p": c["sign_test_p"]["pose_trace"],
        "map": mp,
        "map_p": c["sign_test_p"]["map_trace"],
        "score": (pose + mp) / 2,
        "chosen": chosen(four),
        "one": chosen(one),
        "train_s": (one["wall_seconds"], four["wall_seconds"]),
    }


def mean_se(xs: list[float]) -> tuple[float, float]:
    """Mean and standard error (sample sd / sqrt(n); 0 for n < 2)."""
    n = len(xs)
    m = sum(xs) / n
    if n < 2:
        return m, 0.0
    return m, math.sqrt(sum((x - m) ** 2 for x in xs) / (n - 1) / n)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("root", type=Path)
    p.add_argument("--ids", nargs="+", required=True, help="candidates; the first is the reference")
    p.add_argument("--seeds", nargs="+", type=int, required=True)
    p.add_argument("--min-seeds", type=int, default=1, help="the rule decides only with this many seeds")
    args = p.parse_args()
    rows = {(i, s): run_row(args.root, i, s) for i in args.ids for s in args.seeds}
    print(
        "| id | seed | 4-step vs iterated: pose win (p) | map win (p) | score | chosen (params; const: the fallback) t=4..1 | one-step | train s (one, four) |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for i in args.ids:
        for s in args.seeds:
            r = rows[(i, s)]
            if r is None:
                print(f"| {i} | {s} | not run | | | | | |")
                continue
            print(
                f"| {i} | {s} | {r['pose']:.3f} ({r['pose_p']:.2g}) | {r['map']:.3f} ({r['map_p']:.2g}) | {r['score']:.3f} "
                f"| {r['chosen']} | {r['one']} | {r['train_s'][0]:.0f}, {r['train_s'][1]:.0f} |"
            )
    seeds = [s for s in args.seeds if all(rows[(i, s)] is not None for i in args.ids)]
    print(f"\nSeeds every candidate finished: {seeds}\n")
    if not seeds:
        return
    ref = args.ids[0]
    print(
        f"| id | mean score | mean pose win | mean map win | paired difference to {ref} (SE) | > 2 SE, pose and map > 0.5 |"
    )
    print("| --- | --- | --- | --- | --- | --- |")
    for i in args.ids:
        score = mean_se([rows[(i, s)]["score"] for s in seeds])[0]
        pose = mean_se([rows[(i, s)]["pose"] for s in seeds])[0]
        mp = mean_se([rows[(i, s)]["map"] for s in seeds])[0]
        d, se = mean_se([rows[(i, s)]["score"] - rows[(ref, s)]["score"] for s in seeds])
        if i == ref:
            verdict = "-"
        elif len(seeds) < args.min_seeds:
            verdict = f"no decision (n = {len(seeds)} < {args.min_seeds})"
        else:
            verdict = "yes" if d > 2 * se and pose > 0.5 and mp > 0.5 else "no"
        print(f"| {i} | {score:.3f} | {pose:.3f} | {mp:.3f} | {d:+.3f} ({se:.3f}) | {verdict} |")


if __name__ == "__main__":
    main()
