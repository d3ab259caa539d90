#!/usr/bin/env python
"""One Markdown table from ``train/evaluate.py`` runs of several learners against one baseline.

    .venv/bin/python benchmarks/learner_table.py <eval dir> [<eval dir> ...]

Every evaluation directory holds a ``metrics.json`` of ``checkpoint=<learner> baseline=<reference>`` on
the same trials (same eval seed, trials and legs: refused otherwise). A row per learner: its mean final
pose trace +- SE, its win rate against the hand controller, the paired difference, win rate and sign test
against the baseline, and its run's training wall time and simulated legs (``torchslam.runs.run_legs``);
then a row each for the baseline and the hand controller.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from torchslam.runs import read_manifest, run_legs


def cost(path: str) -> tuple[str, str]:
    _, m = read_manifest(path)
    wall = m.get("wall_seconds")
    return ("-" if wall is None else f"{wall:.0f}"), f"{run_legs(m):,}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("evals", nargs="+", type=Path)
    a = ap.parse_args()
    ms = [json.loads((e / "metrics.json").read_text()) for e in a.evals]
    key = {json.dumps([m["seeds"]["eval"], m["trials"], m["waypoints"]]) for m in ms}
    if len(key) != 1:
        raise SystemExit("error: the evaluations were not run on the same trials (eval seed, trials, legs)")
    m0 = ms[0]
    print(f"{m0['trials']} trials x {m0['waypoints']} leg(s), eval seed {m0['seeds']['eval']}\n")
    print(
        "| side | pose trace | win vs hand | - baseline (paired) | win vs baseline | sign test p | training [s] | legs |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for e, m in zip(a.evals, ms):
        c, h = m["comparisons"]["rl_vs_baseline"], m["comparisons"]["rl_vs_hand"]
        s = m["sides"]["rl"]
        wall, legs = cost(s["checkpoint"])
        print(
            f"| {s['policy']} (`{e.name}`) | {m['rl']['pose_trace']:.4f} ± {m['rl']['sem']['pose_trace']:.4f} | "
            f"{h['win_rate']['pose_trace']:.3f} | {c['difference_mean']['pose_trace']:+.4f} ± "
            f"{c['difference_sem']['pose_trace']:.4f} | {c['win_rate']['pose_trace']:.3f} | "
            f"{c['sign_test_p']['pose_trace']:.3g} | {wall} | {legs} |"
        )
    b = m0["sides"]["baseline"]
    wall, legs = cost(b["checkpoint"])
    bh = m0["comparisons"]["baseline_vs_hand"]["win_rate"]["pose_trace"]
    print(
        f"| baseline: {b['policy']} | {m0['baseline']['pose_trace']:.4f} ± {m0['baseline']['sem']['pose_trace']:.4f} "
        f"| {bh:.3f} | - | - | - | {wall} | {legs} |"
    )
    print(
        f"| hand | {m0['hand']['pose_trace']:.4f} ± {m0['hand']['sem']['pose_trace']:.4f} | - | - | - | - | - | - |"
    )


if __name__ == "__main__":
    main()
