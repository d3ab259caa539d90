#!/usr/bin/env python
"""One comparison of every decision rule on the same held-out trials (docs/comparison.md).

    .venv/bin/python benchmarks/compare_policies.py --svm1 <run> --mlp1 <run> --grad1 <run> \\
        --svm4 <run> --mlp4 <run> --grad4 <run> [--world short_range] [--trials 300] [--out docs/comparison.md]

Sides, in the world of ``--world`` (the Hydra groups ``noise``, ``sensor``, ``controller``, ``actions`` =
``short_range``, the pre-calibration world ``docs/comparison.md`` was measured in and the default, or
``default``, the calibrated ``conf/*/default.yaml``; docs/calibration.md; a run trained in another world
is refused), one leg and four legs on the trials of eval seed 1
(``torchslam.evaluation.sample_trials``; nothing here was tuned on them):

* ``hand``: the distance-optimal hand controller;
* ``svm``, ``mlp``: PSDP with the paper's SVM / with the MLP classifier (horizon 1 for one leg, 4 for
  four legs);
* ``gradient``: the gradient-trained actor (``train/gradient.py``);
* ``svm+refine``: the SVM's action refined at decision time (``torchslam.refine``);
* ``oracle``: the best of the 160 actions simulated at decision time in belief worlds;
* ``ppo (box)``, ``ppo (discrete)``: PPO runs (``train/ppo.py``, optional ``--ppo-box1`` ... ``--ppo-discrete4``),
  each also compared with ``svm`` (paired win rate and sign test).

Four legs also run ``gradient (1-step, iterated)``: the one-leg actor applied at every leg, for the sign
test of the four-step actor against it. The table goes to ``--out`` (a Markdown page that this script
owns entirely) with the command that produced it; ``--json`` also writes every number.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shlex
import sys
import time
from pathlib import Path

import common
import torch

from torchslam.config import build
from torchslam.config.sim import FilterConfig, WorldConfig
from torchslam.evaluation import TrialSettings, eval_seeds, evaluate, sample_trials
from torchslam.noise import derive_seed
from torchslam.policy import Policy
from torchslam.refine import DecisionSettings, OraclePolicy, RefinedPolicy
from torchslam.runs import Checkpoint, flatten

ROOT = Path(__file__).resolve().parents[1]
SIM_GROUPS = ("world", "noise", "sensor", "controller")  # a run's training config must match these
PPO_SIDES = {"ppo (box)": "ppo_box", "ppo (discrete)": "ppo_discrete"}  # side -> run option (less legs)
PPO_RUNS = tuple(f"{k}{legs}" for legs in (1, 4) for k in PPO_SIDES.values())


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


def training_cost(c: Checkpoint) -> tuple[float, int]:
    """``(wall seconds, simulated legs)`` of a run: PSDP values ``A`` actions and the hand controller on
    ``m1 m2`` states per step, each for ``T - t + 1`` legs; a gradient run counts its own, plus its warm
    start's (``init_from``)."""
    m = c.manifest
    if "simulated_legs" in m:  # a gradient run; one stopped early has no wall time
        wall, legs = m.get("wall_seconds"), int(m["simulated_legs"])
        src = m.get("init_from")  # a warm start: the source run's cost counts too
        if src is not None:
            wall = None if wall is None or src.get("wall_seconds") is None else wall + src["wall_seconds"]
            legs += int(src["simulated_legs"] or 0)
        return wall, legs
    p, T = m["config"]["psdp"], int(m["horizon"])
    legs = sum((T - t + 1) * (p["num_actions"] + 1) * p["m1"] * p["m2"] for t in range(1, T + 1))
    return m["wall_seconds"], legs


def fingerprint(c: Checkpoint) -> str:
    """A run's policy files as they are now (their checksums): a kept block must be of the same policies."""
    return hashlib.sha256(json.dumps(c.manifest.get("steps"), sort_keys=True).encode()).hexdigest()


def refit_mlp(svm: Checkpoint) -> Policy:
    """PSDP-MLP from a PSDP-SVM run's saved data: every step's MLP classifier (the ``policy=mlp`` defaults)
    fitted on the step's features and action values. The values of step ``t < T`` were simulated with the
    SVM's ``pi_{t+1..T}``, so this is PSDP's data with the MLP as the classifier, not a separate PSDP run."""
    from torchslam.config.psdp import MLPPolicyConfig
    from torchslam.policy import MLPClassifier
    from torchslam.psdp import fit_classifier
    from torchslam.runs import step_data

    p = MLPPolicyConfig()
    A = int(svm.policy.actions.shape[0])

    def make(t: int) -> MLPClassifier:
        kw = dict(hidden=tuple(p.hidden), epochs=p.epochs, lr=p.lr, batch_size=p.batch_size)
        return MLPClassifier(A, **kw, weight_decay=p.weight_decay, seed=derive_seed(0, "mlp", t))

    data = step_data(svm.path)
    clfs = [fit_classifier(make, t, d["features"], d["values"]) for t, d in sorted(data.items())]
    return Policy(clfs, svm.policy.actions)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    for k in ("svm1", "mlp1", "grad1", "svm4", "mlp4", "grad4"):
        ap.add_argument(
            f"--{k}",
            required=k != "mlp4",
            help="run directory"
            + (
                "; without it, MLP classifiers re-fitted on the --svm4 run's saved PSDP data"
                if k == "mlp4"
                else ""
            ),
        )
    ap.add_argument(
        "--world",
        choices=common.WORLDS,
        default="short_range",
        help="the world of the trials and of the runs: the Hydra groups noise/sensor/controller/actions=<world> "
        "(default short_range, the pre-calibration world docs/comparison.md was measured in)",
    )
    ap.add_argument("--trials", type=int, default=300)
    ap.add_argument("--seed", type=int, default=1, help="eval seed (trials and noise derive from it)")
    ap.add_argument("--refine-steps", type=int, default=5)
    ap.add_argument("--refine-lr", type=float, default=0.05)
    ap.add_argument("--refine-draws", type=int, default=4)
    ap.add_argument("--refine-method", choices=("linesearch", "adam"), default="linesearch")
    ap.add_argument("--refine-backtrack", type=int, default=7)
    ap.add_argument("--oracle-draws", type=int, default=2)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "comparison.md")
    ap.add_argument(
        "--json",
        type=Path,
        default=None,
        help="write every number here; a block (1 or 4 legs) it already holds from the same arguments is kept, "
        "not measured again",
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
    for k in PPO_RUNS:
        ap.add_argument(
            f"--{k.replace('_', '-')}", dest=k, help="a train/ppo.py run directory (optional side)"
        )
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    given = [
        k
        for k in ("svm1", "mlp1", "grad1", "svm4", "mlp4", "grad4", *PPO_RUNS)
        if getattr(args, k) is not None
    ]
    w = dict(common.world(args.world), world=WorldConfig())
    runs = {k: open_run(getattr(args, k), w, args.world) for k in given}
    refit = None
    if "mlp4" not in runs and 4 in args.legs:
        t0 = time.perf_counter()
        refit = refit_mlp(runs["svm4"])
        refit_seconds = time.perf_counter() - t0
    sim = common.simulator(w)
    world = build.world_settings(w["world"])
    pose_cov = build.pose_cov(FilterConfig())
    box = build.action_box(w["actions"])
    actions = build.actions(w["actions"], 160)
    refine = DecisionSettings(
        steps=args.refine_steps,
        lr=args.refine_lr,
        draws=args.refine_draws,
        method=args.refine_method,
        backtrack=args.refine_backtrack,
        world_size=world.size,
        seed=derive_seed(args.seed, "refine"),
    )
    oracle = DecisionSettings(
        draws=args.oracle_draws, world_size=world.size, seed=derive_seed(args.seed, "oracle")
    )
    blocks, report = {}, {}

    def block_runs(legs: int) -> list[str]:
        """The runs a block's numbers depend on."""
        ppo = [k for k in PPO_RUNS if k.endswith(str(legs)) and k in runs]
        return (
            ["svm1", "mlp1", "grad1", *ppo]
            if legs == 1
            else ["svm1", "grad1", "svm4", "grad4", *(["mlp4"] if "mlp4" in runs else []), *ppo]
        )

    def side_cost(k: str, legs: int) -> tuple[float | None, int | None]:
        """``(training wall seconds, simulated legs)`` of side ``k`` of the block of ``legs``."""
        run_key = {"svm": "svm", "mlp": "mlp", "gradient": "grad", "svm+refine": "svm", **PPO_SIDES}.get(k)
        if k == "gradient (1-step, iterated)":
            return training_cost(runs["grad1"])
        if k == "mlp" and legs == 4 and refit is not None:  # the SVM run's simulation, then the fits
            wall, n = training_cost(runs["svm4"])
            return wall + refit_seconds, n
        if run_key is not None:
            return training_cost(runs[run_key + str(legs)])
        return (0.0, 0) if k == "oracle" else (None, None)

    # what the numbers depend on: every argument but the blocks chosen and where the outputs go
    meta = {
        k: (str(v) if isinstance(v, Path) else v)
        for k, v in vars(args).items()
        if k not in ("legs", "out", "json")
    }
    if args.json is not None and args.json.is_file():
        old = json.loads(args.json.read_text())
        if old.get("arguments") == meta:
            for legs in (1, 4):
                kept = old.get(str(legs), {})
                same = kept.get("runs") == {k: fingerprint(runs[k]) for k in block_runs(legs)}
                if kept and same and legs not in args.legs:
                    blocks[legs] = (old[str(legs)]["sides"], old[str(legs)])
                    report[legs] = old[str(legs)]

    def write_page() -> None:
        """The page for the blocks measured so far (rewritten after every block)."""
        lines = [
            "# Comparison of the decision rules",
            "",
            "Generated by (re-run it to regenerate this page):",
            "",
            "    "
            + " ".join(
                shlex.quote(a)
                for a in [".venv/bin/python", "benchmarks/compare_policies.py", *command_args()]
            ),
            "",
            f"World `{args.world}`: {common.WORLD_NAMES[args.world]}; written on {time.strftime('%Y-%m-%d')}"
            + (
                " (rewritten from the numbers its `--json` file holds, measured by this command)"
                if not args.legs
                else " (its blocks were measured by separate runs of it with `--legs 1` and `--legs 4`, the same numbers)"
                if len(blocks) > 1 and set(args.legs) != {1, 4}
                else ""
            )
            + ". "
            f"{args.trials} held-out trials of eval seed {args.seed} "
            "(start states, landmarks, waypoints and noise derived from it; no choice of any learner was made on "
            "them), every side on the same trials and noise. Means with one standard error; win rates: fraction "
            "of trials with a strictly lower final value than the hand controller. Decision time: wall time of "
            "choosing the actions of one leg, per trial (batched over the trials, one thread). Training cost: "
            "the run's wall time on the shared 2-core machine and its simulated legs (PSDP: every action and the "
            "hand baseline on every training state, for every remaining leg).",
            "",
        ]
        for legs, (sides, s) in sorted(blocks.items()):
            lines += [f"## {legs} leg{'s' if legs > 1 else ''}", ""]
            lines += [
                "| side | pose trace | map trace | map SSE | win pose | win map | win SSE | decision [ms/leg] | training [s] | simulated legs |",
                "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
            ]
            for k in sides:
                m, e = s[k], s[k]["sem"]
                w = s["comparisons"].get(f"{k}_vs_hand", {}).get("win_rate", {})
                wall, n = s[k]["training_seconds"], s[k]["simulated_legs"]
                cells = [
                    k,
                    f"{m['pose_trace']:.4f} ± {e['pose_trace']:.4f}",
                    f"{m['map_trace']:.2f} ± {e['map_trace']:.2f}",
                    f"{m['map_sse']:.2f} ± {e['map_sse']:.2f}",
                    *(f"{w[x]:.3f}" if w else "-" for x in ("pose_trace", "map_trace", "map_sse")),
                    f"{m['decision_ms_per_leg']:.3f}",
                    "-" if wall is None else f"{wall:.0f}",
                    "-" if n is None else f"{n:,}",
                ]
                lines.append("| " + " | ".join(cells) + " |")
            c = s["comparisons"]["gradient_vs_svm"]
            lines += [
                "",
                f"* gradient - svm, pose trace: {c['difference_mean']['pose_trace']:+.4f} ± "
                f"{c['difference_sem']['pose_trace']:.4f} (win rate {c['win_rate']['pose_trace']:.3f}, sign test "
                f"p = {c['sign_test_p']['pose_trace']:.3g}).",
                f"* svm+refine: refinement lowered its starting action's objective (on its own belief-world draws) "
                f"for {100 * s['refinement_improved_fraction']:.1f} % of the decisions (mean gain "
                f"{s['refinement_mean_gain']:.4f}; {args.refine_method}, {args.refine_steps} steps, lr "
                f"{args.refine_lr}, {args.refine_draws} draws"
                + (f", {args.refine_backtrack} trial steps" if args.refine_method == "linesearch" else "")
                + ").",
            ]
            for side in PPO_SIDES:
                if f"{side}_vs_svm" in s["comparisons"]:
                    c = s["comparisons"][f"{side}_vs_svm"]
                    lines.append(
                        f"* {side} - svm, pose trace: {c['difference_mean']['pose_trace']:+.4f} ± "
                        f"{c['difference_sem']['pose_trace']:.4f} (win rate {c['win_rate']['pose_trace']:.3f}, "
                        f"sign test p = {c['sign_test_p']['pose_trace']:.3g})."
                    )
            if legs == 4:
                c = s["comparisons"]["gradient_vs_gradient (1-step, iterated)"]
                lines.append(
                    f"* four-step gradient actor vs the iterated one-step one, pose trace: win rate "
                    f"{c['win_rate']['pose_trace']:.3f}, difference {c['difference_mean']['pose_trace']:+.4f} ± "
                    f"{c['difference_sem']['pose_trace']:.4f}, sign test p = {c['sign_test_p']['pose_trace']:.3g}."
                )
            lines.append("")

        def describe(k: str) -> str:
            m = runs[k].manifest
            if m.get("complete"):
                return f"* `{k}`: `{getattr(args, k)}`"
            it = (m.get("trainer_state") or {}).get("iteration")
            return (
                f"* `{k}`: `{getattr(args, k)}` (stopped at its checkpoint of iteration {it} of "
                f"{m['config'].get('gradient', {}).get('iterations')}: not complete, no wall time recorded)"
            )

        lines += ["Runs:", ""] + [describe(k) for k in runs]
        if "mlp4" not in runs:
            lines.append(
                "* `mlp`, 4 legs: MLP classifiers (the `policy=mlp` defaults) re-fitted on the saved PSDP data of "
                "the `svm4` run (its values of step t < 4 were simulated with the SVM's later steps); training "
                "cost: that run's plus the fits"
            )
        lines.append("")
        for legs in (1, 4):
            if legs not in blocks:
                lines += [f"(The {legs}-leg block had not been measured when this page was written.)", ""]
        args.out.write_text("\n".join(lines))
        print("\n".join(lines))

    for legs, h in ((1, "1"), (4, "4")):
        if legs not in args.legs:
            continue
        pol = {k: runs[k + h].policy for k in ("svm", "mlp", "grad") if k + h in runs}
        if "mlp" not in pol:
            pol["mlp"] = refit
        sides = {
            "hand": None,
            "svm": Timed(pol["svm"]),
            "mlp": Timed(pol["mlp"]),
            "gradient": Timed(pol["grad"]),
            "svm+refine": Timed(RefinedPolicy(pol["svm"], sim, refine, box)),
            "oracle": Timed(OraclePolicy(runs["svm1"].policy, sim, oracle, actions)),
        }
        if legs == 4:
            sides["gradient (1-step, iterated)"] = Timed(runs["grad1"].policy)
        for side, key in PPO_SIDES.items():
            if key + h in runs:
                sides[side] = Timed(runs[key + h].policy)
        window = max(p.horizon for p in sides.values() if p is not None)
        trials = sample_trials(
            TrialSettings(args.trials, legs, window, world), pose_cov=pose_cov, seed=args.seed
        )
        pairs = tuple((k, "hand") for k in sides if k != "hand")
        if legs == 4:
            pairs += (("gradient", "gradient (1-step, iterated)"), ("gradient", "svm"))
        else:
            pairs += (("gradient", "svm"),)
        pairs += tuple((k, "svm") for k in PPO_SIDES if k in sides)
        t0 = time.perf_counter()
        results, summary = evaluate(
            sim,
            sides,
            trials,
            num_legs=legs,
            noise_seed=eval_seeds(args.seed)["noise"],
            world_size=world.size,
            pairs=pairs,
        )
        print(f"{legs} leg(s): {time.perf_counter() - t0:.0f} s", file=sys.stderr)
        ref = sides["svm+refine"].inner
        improved = torch.cat([(r.best_objective < r.start_objective) for r in ref.history]).double()
        summary["refinement_improved_fraction"] = float(improved.mean())
        summary["refinement_mean_gain"] = float(
            torch.cat([r.start_objective - r.best_objective for r in ref.history]).mean()
        )
        for k, p in sides.items():
            summary[k]["decision_ms_per_leg"] = (
                0.0 if p is None else 1e3 * p.seconds / max(1, p.calls * args.trials)
            )
        summary["sides"] = list(sides)
        for k in sides:
            summary[k]["training_seconds"], summary[k]["simulated_legs"] = side_cost(k, legs)
        summary["runs"] = {k: fingerprint(runs[k]) for k in block_runs(legs)}
        blocks[legs] = (list(sides), summary)
        report[legs] = summary
        write_page()
        if args.json is not None:
            args.json.write_text(json.dumps({"arguments": meta, **report}, indent=1, default=float))
    if not args.legs:
        if not blocks:
            raise SystemExit(
                f"error: --legs: nothing to measure and no block of these arguments in --json {args.json}"
            )
        write_page()


if __name__ == "__main__":
    main()
