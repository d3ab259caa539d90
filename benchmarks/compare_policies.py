#!/usr/bin/env python
"""One comparison of the learners over training seeds, on the same held-out trials (docs/comparison.md).

    .venv/bin/python benchmarks/compare_policies.py \\
        --side1 svm <run> <run> <run> --side1 gradient <run> <run> <run> --side1 "ppo (box)" <run> ... \\
        --side4 svm <run> ... --side4 gradient <run> ... [--world default] [--trials 300] [--seed 1]

Every ``--side1 NAME RUN [RUN ...]`` (one leg) and ``--side4 NAME RUN [RUN ...]`` (four legs) is one learner;
its runs are its training seeds (seed ``i`` of every learner is paired with seed ``i`` of ``svm``, the
reference, which every block must have and which needs at least as many runs as any other side). Run directories of
``train/psdp.py``, ``train/gradient.py`` and ``train/ppo.py``, all trained in the world of ``--world``
(``default``, the calibrated ``conf/*/default.yaml``, or ``short_range``; a run trained elsewhere is
refused). ``hand`` (the distance-optimal hand controller) is always a side. Four legs also run
``gradient (1-step, iterated)`` when both blocks have a ``gradient`` side: seed ``i`` of the one-leg actor
at every leg, against seed ``i`` of the four-leg one.

Per side: the mean over its training seeds of the per-seed means over the trials, with the standard error
over the seeds (over the trials when a side has one run); the win rates against the hand, and the paired
win rate, paired difference and sign test against ``svm`` (per seed pair; the table gives their mean, and
the largest p of the seed pairs); decision time; training wall time and simulated legs (from the runs'
manifests). The page goes to ``--out`` (this script owns it entirely) with the command that produced it;
``--json`` also writes every number, and keeps a block measured before from the same arguments and runs.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import common
import torch

from torchslam.config import build
from torchslam.config.sim import FilterConfig, WorldConfig
from torchslam.evaluation import TrialSettings, eval_seeds, evaluate, sample_trials
from torchslam.policy import Policy
from torchslam.runs import Checkpoint, flatten, run_legs

ROOT = Path(__file__).resolve().parents[1]
SIM_GROUPS = ("world", "noise", "sensor", "controller")  # a run's training config must match these
REFERENCE = "svm"  # every learner is paired with this side, seed by seed
ITERATED = "gradient (1-step, iterated)"
METRIC_NAMES = {"pose_trace": "pose", "map_trace": "map", "map_sse": "SSE"}


def command_args() -> list[str]:
    """This command's arguments without ``--legs`` (the page's command measures both blocks)."""
    out, skip = [], False
    for a in sys.argv[1:]:
        if a == "--legs" or a.startswith("--legs="):
            skip = a == "--legs"
            continue
        if skip and a.isdigit():
            continue
        skip = False
        out.append(a)
    return out


class Timed(Policy):
    """A policy whose ``decide`` calls are timed (seconds and decisions are counted)."""

    def __init__(self, inner: Policy) -> None:
        super().__init__(inner.classifiers, inner.actions, inner.window)
        self.inner, self.seconds, self.calls = inner, 0.0, 0

    def decide(self, t, belief, waypoints):
        t0 = time.perf_counter()
        out = self.inner.decide(t, belief, waypoints)
        self.seconds += time.perf_counter() - t0
        self.calls += 1
        return out


def open_run(path: str, world: dict, name: str) -> Checkpoint:
    """A checkpoint trained in ``world`` (``{group: config}``, the world named ``name``; refused otherwise:
    the comparison is of one world)."""
    c = Checkpoint.open(path, dtype=torch.float64)
    cfg = c.config or {}
    for group in SIM_GROUPS:
        default = flatten({group: dict(vars(world[group]))})
        got = flatten({group: cfg.get(group, {})})
        diff = [k for k in default if got.get(k) != default[k] and not isinstance(default[k], list)]
        if diff:
            raise SystemExit(f"error: {path}: trained outside the world --world {name} ({', '.join(diff)})")
    return c


def training_cost(c: Checkpoint) -> tuple[float | None, int]:
    """``(wall seconds, simulated legs)`` of a run: the legs of :func:`torchslam.runs.run_legs` (a warm
    start's included); the wall time of a gradient or PPO run plus its warm start's (``init_from``, or the
    PSDP run ``init_policy``; ``None`` for a run stopped early, which has none)."""
    m = c.manifest
    wall = m.get("wall_seconds")
    src = m.get("init_from") or m.get("init_policy")  # a warm start: the source run's cost counts too
    if src is not None:
        wall = None if wall is None or src.get("wall_seconds") is None else wall + src["wall_seconds"]
    return wall, run_legs(m)


def fingerprint(c: Checkpoint) -> str:
    """A run's policy files as they are now (their checksums): a kept block must be of the same policies."""
    steps = {t: v.get("sha256") for t, v in (c.manifest.get("steps") or {}).items()}
    return hashlib.sha256(json.dumps(steps, sort_keys=True).encode()).hexdigest()


def mean_se(values: list[float], trial_se: float | None = None) -> tuple[float, float]:
    """The mean of per-seed values and its standard error over the seeds (``trial_se`` for one seed)."""
    n = len(values)
    mean = sum(values) / n
    if n == 1:
        return mean, float("nan") if trial_se is None else trial_se
    var = sum((v - mean) ** 2 for v in values) / (n - 1)
    return mean, math.sqrt(var / n)


def won(c: dict[str, Any]) -> bool:
    """A paired comparison won on the pose trace: win rate above 0.5 and sign test p below 0.01."""
    return c["win_rate"]["pose_trace"] > 0.5 and c["sign_test_p"]["pose_trace"] < 0.01


def aggregate(summary: dict[str, Any], sides: dict[str, int]) -> dict[str, Any]:
    """Per side, over its seeds: ``{metric: [mean, se]}``, ``vs_hand`` / ``vs_svm`` win rates
    ``[mean, se]``, ``difference`` (side - svm) ``[mean, se]``, ``sign_test_p`` (the largest over the seed
    pairs), ``seed_pairs_won`` (pairs with win > 0.5 and p < 0.01: :func:`won`), ``seed_pairs_both`` (won
    with a negative paired difference as well), decision time."""
    out: dict[str, Any] = {}
    comp = summary["comparisons"]
    for side, n in sides.items():
        names = [f"{side}#{i}" for i in range(n)]
        row: dict[str, Any] = {"seeds": n}
        for m in METRIC_NAMES:
            row[m] = mean_se([summary[k][m] for k in names], summary[names[0]]["sem"][m])
        if side != "hand":
            vs = [comp[f"{k}_vs_hand#0"] for k in names]
            row["vs_hand"] = {
                m: mean_se([c["win_rate"][m] for c in vs], vs[0]["win_rate_sem"][m]) for m in METRIC_NAMES
            }
        paired = [] if side in (REFERENCE, ITERATED, "hand") else [("vs_svm", REFERENCE)]
        if side == "gradient" and f"gradient#0_vs_{ITERATED}#0" in comp:
            paired.append(("vs_iterated", ITERATED))
        for label, other in paired:
            cs = [comp[f"{side}#{i}_vs_{other}#{i}"] for i in range(n)]
            w = [c["win_rate"]["pose_trace"] for c in cs]
            d = [c["difference_mean"]["pose_trace"] for c in cs]
            p = [c["sign_test_p"]["pose_trace"] for c in cs]
            row[label] = {
                "win_rate": mean_se(w, cs[0]["win_rate_sem"]["pose_trace"]),
                "per_seed_win_rate": w,
                "difference": mean_se(d, cs[0]["difference_sem"]["pose_trace"]),
                "sign_test_p": max(p),
                "per_seed_p": p,
                "per_seed_difference": d,
                "seed_pairs_won": sum(won(c) for c in cs),
                "seed_pairs_both": sum(won(c) and x < 0 for c, x in zip(cs, d)),
            }
            if all("decided_win_rate" in c for c in cs):  # wins by more than NEAR_TIE_RTOL
                row[label]["decided_win_rate"] = mean_se([c["decided_win_rate"]["pose_trace"] for c in cs])
                row[label]["near_tie_rate"] = mean_se([c["near_tie_rate"]["pose_trace"] for c in cs])
        row["decision_ms_per_leg"] = sum(summary[k]["decision_ms_per_leg"] for k in names) / n
        out[side] = row
    return out


def _pm(v: list[float], fmt: str) -> str:
    mean, se = v
    return f"{mean:{fmt}}" + ("" if math.isnan(se) else f" ± {se:{fmt.lstrip('+')}}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    for legs in (1, 4):
        ap.add_argument(
            f"--side{legs}",
            action="append",
            nargs="+",
            default=[],
            metavar=("NAME", "RUN"),
            help=f"a learner of the {legs}-leg block and its run directories (one per training seed)",
        )
    ap.add_argument(
        "--world",
        choices=common.WORLDS,
        default="default",
        help="the world of the trials and of the runs: the Hydra groups noise/sensor/controller/actions=<world>",
    )
    ap.add_argument("--trials", type=int, default=300)
    ap.add_argument("--seed", type=int, default=1, help="eval seed (trials and noise derive from it)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "comparison.md")
    ap.add_argument(
        "--note", default="", help="a sentence for the page, after its description (e.g. the protocol's link)"
    )
    ap.add_argument(
        "--json",
        type=Path,
        default=None,
        help="write every number here; a block (1 or 4 legs) it already holds from the same arguments and "
        "runs is kept, not measured again",
    )
    ap.add_argument(
        "--legs",
        type=int,
        nargs="*",
        choices=(1, 4),
        default=[1, 4],
        help="the blocks to measure (default both); with no value, nothing is measured and the page is "
        "rewritten from the blocks --json holds for the same arguments",
    )
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    given: dict[int, dict[str, list[str]]] = {1: {}, 4: {}}
    for legs in (1, 4):
        for spec in getattr(args, f"side{legs}"):
            name, paths = spec[0], spec[1:]
            if not paths:
                raise SystemExit(f"error: --side{legs} {name}: no run directory given")
            if name in given[legs] or name in ("hand", ITERATED):
                raise SystemExit(f"error: --side{legs} {name}: a side of that name is already in the block")
            given[legs][name] = paths
        if given[legs]:
            if REFERENCE not in given[legs]:
                raise SystemExit(f"error: --side{legs}: the block needs a side {REFERENCE!r} (the reference)")
            counts = {k: len(v) for k, v in given[legs].items()}
            more = {k: n for k, n in counts.items() if n > counts[REFERENCE]}
            if more:
                raise SystemExit(
                    f"error: --side{legs}: a side has more runs than {REFERENCE!r} ({counts[REFERENCE]}), which "
                    f"pairs seed i with its seed i: {more}"
                )
    w = dict(common.world(args.world), world=WorldConfig())
    runs = {p: open_run(p, w, args.world) for b in given.values() for ps in b.values() for p in ps}
    sim = common.simulator(w)
    world = build.world_settings(w["world"])
    pose_cov = build.pose_cov(FilterConfig())

    def block_runs(legs: int) -> dict[str, list[str]]:
        """The runs a block's numbers depend on, by side."""
        out = dict(given[legs])
        if legs == 4 and "gradient" in given[1] and "gradient" in given[4]:
            out[ITERATED] = given[1]["gradient"][: len(given[4]["gradient"])]  # seed i against seed i
        return out

    meta = {  # what the numbers depend on: every argument but the blocks chosen and where the outputs go
        k: (str(v) if isinstance(v, Path) else v)
        for k, v in vars(args).items()
        if k not in ("legs", "out", "json", "note", "side1", "side4")  # a block keeps its own sides and runs
    }
    blocks: dict[int, dict[str, Any]] = {}
    if args.json is not None and args.json.is_file():
        old = json.loads(args.json.read_text())
        if old.get("arguments") == meta:
            for legs in (1, 4):
                kept = old.get(str(legs), {})
                same = kept.get("runs") == {
                    k: [fingerprint(runs[p]) for p in ps] for k, ps in block_runs(legs).items()
                }
                if kept and same and legs not in args.legs:
                    blocks[legs] = kept

    def write_page() -> None:
        """The page for the blocks measured so far (rewritten after every block)."""
        cmd = [".venv/bin/python", "benchmarks/compare_policies.py", *command_args()]
        lines = [
            "# Comparison of the learners",
            "",
            "Generated by (re-run it to regenerate this page):",
            "",
            "    " + " ".join(shlex.quote(a) for a in cmd),
            "",
            f"World `{args.world}`: {common.WORLD_NAMES[args.world]}; written on {time.strftime('%Y-%m-%d')}"
            + (
                " (rewritten from the numbers its `--json` file holds, measured by this command)"
                if not args.legs
                else ""
            )
            + f". {args.trials} held-out trials of eval seed {args.seed} (start states, landmarks, waypoints and "
            "noise derived from it; no choice of any learner was made on them), every side and every training "
            "seed on the same trials and noise. Each learner was trained at every training seed given; a cell is "
            "the mean over those seeds of the per-seed mean over the trials, ± its standard error over the seeds "
            "(over the trials when a side has one run). *Win vs hand*: fraction of trials with a strictly lower "
            "final value than the hand controller. *Vs svm*: seed i of a learner against seed i of PSDP-SVM on the "
            "same trials: the paired win rate of the final pose trace (the mean over the seed pairs, and each "
            "pair's), the paired difference (learner - svm; below 0 is a lower mean), and the two-sided sign test "
            "(the largest p of the seed pairs; `won` counts the pairs with win > 0.5 and p < 0.01, `both` those "
            "won with a paired difference below 0, a lower mean as well). *Decided win*: the fraction of trials "
            "won by more than 0.1 % of the larger final pose trace, and in brackets the fraction within it (near "
            "ties; `torchslam.evaluation.NEAR_TIE_RTOL`), means over the seed pairs: a learner that copies "
            "PSDP-SVM's actions to a rounding wins about half its trials by 1e-6 and passes the sign test, but "
            "decides none. Decision time: "
            "wall time of choosing the actions of one leg, per trial (batched over the trials, one thread). "
            "Training: the run's wall time on the shared 2-core machine and its simulated legs (PSDP: every action "
            "and the hand baseline on every training state, for every remaining leg; the others: the legs their "
            "runs count, validations included).",
            *(["", args.note] if args.note else []),
            "",
        ]
        for legs, s in sorted(blocks.items()):
            agg = s["aggregate"]
            lines += [f"## {legs} leg{'s' if legs > 1 else ''}", ""]
            lines += [
                "| side | seeds | pose trace | map trace | map SSE | win vs hand (pose / map / SSE) | "
                "win vs svm (pose; per seed) | - svm (pose; per seed) | sign test p (won / both) | "
                "decided win vs svm (near ties) | decision [ms/leg] | training [s] | simulated legs |",
                "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
            ]
            for side in s["sides"]:
                r = agg[side]
                vh = r.get("vs_hand")
                vs = r.get("vs_svm")
                cost = s["cost"].get(side)
                cells = [
                    side,
                    str(r["seeds"]),
                    _pm(r["pose_trace"], ".4f"),
                    _pm(r["map_trace"], ".2f"),
                    _pm(r["map_sse"], ".2f"),
                    "-" if vh is None else " / ".join(f"{vh[m][0]:.3f}" for m in METRIC_NAMES),
                    "-"
                    if vs is None
                    else f"{_pm(vs['win_rate'], '.3f')} ({', '.join(f'{x:.2f}' for x in vs['per_seed_win_rate'])})",
                    "-"
                    if vs is None
                    else f"{_pm(vs['difference'], '+.4f')} ({', '.join(f'{x:+.2f}' for x in vs['per_seed_difference'])})",
                    "-"
                    if vs is None
                    else f"{vs['sign_test_p']:.2g} ({vs['seed_pairs_won']} / {vs['seed_pairs_both']} of {r['seeds']})",
                    "-"
                    if vs is None or "decided_win_rate" not in vs
                    else f"{vs['decided_win_rate'][0]:.3f} ({vs['near_tie_rate'][0]:.3f})",
                    f"{r['decision_ms_per_leg']:.3f}",
                    "-" if cost is None or cost[0] is None else f"{cost[0]:.0f}",
                    "-" if cost is None else f"{cost[1]:,.0f}",
                ]
                lines.append("| " + " | ".join(cells) + " |")
            it = agg.get("gradient", {}).get("vs_iterated")
            if it is not None:
                lines += [
                    "",
                    f"Four-step gradient actor against the iterated one-step one (seed by seed), pose trace: win rate "
                    f"{_pm(it['win_rate'], '.3f')}, difference {_pm(it['difference'], '+.4f')}, sign test p "
                    f"{', '.join(f'{p:.2g}' for p in it['per_seed_p'])}.",
                ]
            lines.append("")
        lines += ["Runs (one per training seed, in the order paired):", ""]
        for legs in (1, 4):
            for side, ps in block_runs(legs).items():
                if legs in blocks or given[legs]:
                    lines.append(
                        f"* {legs} leg{'s' if legs > 1 else ''}, `{side}`: " + ", ".join(f"`{p}`" for p in ps)
                    )
        lines.append("")
        for legs in (1, 4):
            if given[legs] and legs not in blocks:
                lines += [f"(The {legs}-leg block had not been measured when this page was written.)", ""]
        args.out.write_text("\n".join(lines))
        print("\n".join(lines))

    for legs in (1, 4):
        if legs not in args.legs or not given[legs]:
            continue
        by_side = block_runs(legs)
        sides: dict[str, Policy | None] = {"hand#0": None}
        for side, ps in by_side.items():
            for i, p in enumerate(ps):
                sides[f"{side}#{i}"] = Timed(runs[p].policy)
        window = max(p.horizon for p in sides.values() if p is not None)
        trials = sample_trials(
            TrialSettings(args.trials, legs, window, world), pose_cov=pose_cov, seed=args.seed
        )
        pairs = [(k, "hand#0") for k in sides if k != "hand#0"]
        for side, ps in by_side.items():
            if side not in (REFERENCE, ITERATED):
                pairs += [(f"{side}#{i}", f"{REFERENCE}#{i}") for i in range(len(ps))]
        if ITERATED in by_side:
            pairs += [(f"gradient#{i}", f"{ITERATED}#{i}") for i in range(len(by_side[ITERATED]))]
        t0 = time.perf_counter()
        _, summary = evaluate(
            sim,
            sides,
            trials,
            num_legs=legs,
            noise_seed=eval_seeds(args.seed)["noise"],
            world_size=world.size,
            pairs=tuple(pairs),
        )
        print(f"{legs} leg(s): {time.perf_counter() - t0:.0f} s", file=sys.stderr)
        for k, p in sides.items():
            summary[k]["decision_ms_per_leg"] = (
                0.0 if p is None else 1e3 * p.seconds / max(1, p.calls * args.trials)
            )
        counts = {"hand": 1, **{side: len(ps) for side, ps in by_side.items()}}
        cost = {}
        for side, ps in by_side.items():
            c = [training_cost(runs[p]) for p in ps]
            walls = [x[0] for x in c]
            cost[side] = (None if None in walls else sum(walls) / len(walls), sum(x[1] for x in c) / len(c))
        blocks[legs] = {
            "sides": list(counts),
            "aggregate": aggregate(summary, counts),
            "cost": cost,
            "per_seed": {k: v for k, v in summary.items() if "#" in k},
            "comparisons": summary["comparisons"],
            "runs": {k: [fingerprint(runs[p]) for p in ps] for k, ps in by_side.items()},
        }
        write_page()
        if args.json is not None:
            args.json.write_text(
                json.dumps(
                    {"arguments": meta, **{str(k): v for k, v in blocks.items()}}, indent=1, default=float
                )
            )
    if not args.legs:
        if not blocks:
            raise SystemExit(
                f"error: --legs: nothing to measure and no block of these arguments in --json {args.json}"
            )
        write_page()


if __name__ == "__main__":
    main()
