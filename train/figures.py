#!/usr/bin/env python
"""The paper's figures from evaluation runs (``train/evaluate.py``); exact commands in docs/results.md.

    python train/figures.py figure=fig3 sweep=logs/paper/eval_fig3 out=docs/figures/fig3.png    # Fig. 3, C1/C2
    python train/figures.py figure=summary run=logs/paper/eval_fig5a out=docs/figures/fig5a.png # Fig. 5a, C4
    python train/figures.py figure=summary run=logs/paper/eval_fig5b out=docs/figures/fig5b.png # Fig. 5b, C5
    python train/figures.py figure=c6 run=logs/paper/eval_c6 out=docs/figures/c6.png            # C6
    python train/figures.py figure=fig4 checkpoint=logs/paper/four_step seed=1 trial=0 \
        out=docs/figures/fig4.png                                                               # Fig. 4, C8
    python train/figures.py figure=timing runs=[logs/paper/one_step,logs/paper/four_step]       # C7
    python train/figures.py figure=claims runs=[logs/claims/default,logs/claims/short_range] \
        out=docs/claims_table.md                       # the claims table, one column per claims.sh directory

``fig3``, ``summary`` and ``c6`` only read ``metrics.json`` files and print the numbers they plot as a
Markdown table. ``map_trace`` / ``map_sse`` are over all n landmarks (an unseen one at the world's prior),
``*_mapped`` over the mapped ones (docs/evaluation.md); an older ``metrics.json`` (before commit 57beae6) holds
only the mapped ones under the plain names, and is read with them moved to ``*_mapped`` (all-n: NaN).
``fig4`` simulates: it evaluates the checkpoint (with its training config) on the trials
of ``train/evaluate.py ... seed=<seed> eval.trials=<trials> eval.waypoints=4`` (same trials, same noise)
and draws trial ``trial`` learned vs hand with pose and landmark covariance ellipses. Fig. 1 / C3 is
``train/sweep_c3.py``.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import hydra
import numpy as np
import torch
from hydra.utils import to_absolute_path
from omegaconf import DictConfig, OmegaConf

from torchslam.config import build, cli, tools

tools.register()

METRIC_COLUMNS = (
    "pose_trace",
    "map_trace",
    "map_sse",
    "map_trace_mapped",
    "map_sse_mapped",
    "path_length_ratio",
    "max_abs_turn_rad",
    "turn_per_m",
)
ALL_N = ("map_trace", "map_sse")  # their mapped-only variants are <name>_mapped


def _from_mapped_only(d: Any) -> None:
    """In place: every dict holding ``map_trace`` but no ``map_trace_mapped`` gets its map values moved to
    the ``*_mapped`` keys and NaN (or NaN lists) under the all-n names."""
    if not isinstance(d, dict):
        return
    if "map_trace" in d and "map_trace_mapped" not in d:
        for k in ALL_N:
            if k in d:
                v = d[k + "_mapped"] = d[k]
                d[k] = [float("nan")] * len(v) if isinstance(v, list) else float("nan")
    for k, v in d.items():
        if k != "config":
            _from_mapped_only(v)


def read_metrics(path: Path) -> dict[str, Any]:
    """One ``metrics.json``; an older one (no ``win_rate.map_trace_mapped``) is converted
    by :func:`_from_mapped_only`, with a note on stderr."""
    m = json.loads(path.read_text())
    if "map_trace" in m.get("win_rate", {}) and "map_trace_mapped" not in m["win_rate"]:
        print(f"note: {path}: map metrics over mapped landmarks only (an older file)", file=sys.stderr)
        _from_mapped_only(m)
    return m


def load_metrics(run: Path) -> dict[str, Any]:
    path = run / "metrics.json" if run.is_dir() else run
    if not path.is_file():
        raise build.ConfigError(f"run: no metrics.json in {run}")
    return read_metrics(path)


def sweep_metrics(runs: Path) -> list[dict[str, Any]]:
    """Every job's metrics.json of an evaluation multirun directory (sorted by path)."""
    found = sorted(runs.glob("*/metrics.json"))
    if not found:
        raise build.ConfigError(f"sweep: no */metrics.json under {runs}")
    return [read_metrics(p) for p in found]


def side_row(m: dict[str, Any], side: str) -> str:
    s = m[side]
    # "-": a key an older evaluation did not write (e.g. turn_per_m in the oldest files)
    cells = [f"{s[k]:.4g} +- {s['sem'][k]:.2g}" if k in s else "-" for k in METRIC_COLUMNS]
    return f"| {side} | " + " | ".join(cells) + f" | {s['capped_legs']} |"


def print_summary(m: dict[str, Any]) -> None:
    sides = [s for s in ("rl", "baseline", "hand") if s in m]
    print(f"{m['trials']} trials x {m['waypoints']} waypoints, iterate={m['iterate']}")
    print("| side | " + " | ".join(METRIC_COLUMNS) + " | capped legs |")
    print("|" + " --- |" * (len(METRIC_COLUMNS) + 2))
    for s in sides:
        print(side_row(m, s))
    print("\n| comparison | " + " | ".join(f"win rate {k} (sign-test p)" for k in m["win_rate"]) + " |")
    print("|" + " --- |" * (len(m["win_rate"]) + 1))
    for name, c in m["comparisons"].items():
        cells = [f"{c['win_rate'][k]:.3f} ({c['sign_test_p'][k]:.2g})" for k in m["win_rate"]]
        print(f"| {name} | " + " | ".join(cells) + " |")


def save(fig, out: Path, dpi: int) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    print(f"wrote {out}")


def cmd_summary(args: SimpleNamespace) -> None:
    from torchslam.plotting.evaluation import plot_summary

    m = load_metrics(args.run)
    print_summary(m)
    sides = [s for s in ("rl", "baseline", "hand") if s in m]
    labels = [{"rl": "learned", "baseline": "baseline"}.get(s, s) for s in sides]
    fig = plot_summary(m, sides=sides, labels=labels, comparison=args.comparison, title=args.title)
    save(fig, args.out, args.dpi)


def cmd_c6(args: SimpleNamespace) -> None:
    m = load_metrics(args.run)
    if "rl_vs_baseline" not in m["comparisons"]:
        raise build.ConfigError(f"run: {args.run} was not evaluated with baseline=<checkpoint>")
    args.comparison = args.comparison or "rl_vs_baseline"
    cmd_summary(args)
    c = m["comparisons"]["rl_vs_baseline"]
    print("\npaired difference rl - baseline (mean +- sem):")
    for k in METRIC_COLUMNS:
        if k in c["difference_mean"]:
            print(f"  {k}: {c['difference_mean'][k]:.4g} +- {c['difference_sem'][k]:.2g}")


def cmd_fig3(args: SimpleNamespace) -> None:
    from torchslam.plotting.evaluation import plot_sweep

    rows = sweep_metrics(args.runs)
    x = [r["config"]["effective"]["world"]["num_landmarks"] for r in rows]
    order = np.argsort(x)
    print(
        "| landmarks | trials | rl pose trace | hand pose trace | rl map trace | hand map trace | "
        "win pose | win map | win SSE | win map (mapped) | win SSE (mapped) |"
    )
    print("|" + " --- |" * 11)
    for i in order:
        r = rows[i]
        w = r["win_rate"]
        print(
            f"| {x[i]} | {r['trials']} | {r['rl']['pose_trace']:.4g} | {r['hand']['pose_trace']:.4g} | "
            f"{r['rl']['map_trace']:.4g} | {r['hand']['map_trace']:.4g} | {w['pose_trace']:.3f} | "
            f"{w['map_trace']:.3f} | {w['map_sse']:.3f} | {w['map_trace_mapped']:.3f} | "
            f"{w['map_sse_mapped']:.3f} |"
        )
    fig = plot_sweep(
        x,
        rows,
        xlabel="number of landmarks",
        labels=("learned", "hand"),
        metrics=("pose_trace", "map_trace", "map_sse"),
        title=args.title or "Fig. 3: one-step policy vs hand controller",
    )
    save(fig, args.out, args.dpi)


def cmd_fig4(args: SimpleNamespace) -> None:

    from torchslam.config.evaluate import effective_sim_config
    from torchslam.evaluation import TrialSettings, eval_seeds, evaluate, sample_trials
    from torchslam.plotting.evaluation import episode_pair
    from torchslam.plotting.trajectories import plot_episode_pairs
    from torchslam.policy.io import PolicyFileError
    from torchslam.runs import Checkpoint

    torch.set_num_threads(args.num_threads)
    try:
        ckpt = Checkpoint.open(args.checkpoint, dtype=torch.float64)
    except PolicyFileError as e:
        raise build.ConfigError(f"checkpoint: {e}") from None
    policy = ckpt.policy
    if not 0 <= args.trial < args.trials:
        raise build.ConfigError(f"trial: must be in [0, trials = {args.trials}), got {args.trial}")
    if ckpt.training_seed == args.seed:
        raise build.ConfigError(f"seed: {args.seed} equals the checkpoint's training seed")
    cfg = effective_sim_config(ckpt.config, {})
    sim = build.simulator(**{g: cfg[g] for g in ("noise", "sensor", "controller", "filter")})
    world = build.world_settings(cfg["world"])
    settings = TrialSettings(trials=args.trials, waypoints=args.waypoints, window=policy.horizon, world=world)
    trials = sample_trials(settings, pose_cov=build.pose_cov(cfg["filter"]), seed=args.seed)
    t0 = time.perf_counter()
    results, summary = evaluate(
        sim,
        {"rl": policy, "hand": None},
        trials,
        num_legs=args.waypoints,
        noise_seed=eval_seeds(args.seed)["noise"],
        world_size=world.size,
        iterate=args.iterate,
        record=True,
    )
    b = args.trial
    print(f"simulated {args.trials} trials in {time.perf_counter() - t0:.1f} s; trial {b}:")
    for side in ("rl", "hand"):
        vals = ", ".join(f"{k} {results[side].per_trial[k][b]:.4g}" for k in METRIC_COLUMNS)
        print(f"  {side}: {vals}")
    ep = episode_pair(trials, results, b, landmark_ellipses=True)
    fig = plot_episode_pairs(
        [ep],
        size=world.size,
        titles=(f"learned, horizon {policy.horizon} (trial {b})", "hand"),
        ellipse_every=args.ellipse_every,
    )
    save(fig, args.out, args.dpi)


def cmd_timing(args: SimpleNamespace) -> None:
    from torchslam.mdp import waypoint_features
    from torchslam.runs import Checkpoint

    torch.set_num_threads(1)
    print(
        "| run | horizon | m1 | actions | wall [s] | simulation [s] | SVM fit [s] (max step) | "
        "classify one state [ms] |"
    )
    print("|" + " --- |" * 8)
    for run in args.runs:
        ckpt = Checkpoint.open(run, dtype=torch.float64)
        man, pol = ckpt.manifest, ckpt.policy
        steps = man.get("steps", {}).values()
        sim_s = sum(s["seconds"]["simulation"] for s in steps)
        fit_s = max((s["seconds"]["fit"] for s in steps), default=float("nan"))
        pose = torch.zeros(1, 3, dtype=torch.float64)
        wps = torch.tensor([[[5.0 + 2.0 * k, 3.0] for k in range(pol.horizon)]], dtype=torch.float64)
        feats = waypoint_features(pose, wps)
        times = []
        for _ in range(50):
            t0 = time.perf_counter()
            pol.classifiers[0].predict_torch(feats)
            times.append(time.perf_counter() - t0)
        print(
            f"| {run} | {man['horizon']} | {man['config']['psdp']['m1']} | {man['num_actions']} | "
            f"{man.get('wall_seconds', float('nan')):.0f} | {sim_s:.0f} | {fit_s:.2f} | "
            f"{1e3 * float(np.median(times)):.2f} |"
        )


def claims_runs(root: Path) -> Any:
    """One world's ``scripts/claims.sh`` directory as a :class:`torchslam.claims.WorldRuns` (what is
    missing stays empty)."""
    from torchslam.claims import WorldRuns

    if not root.is_dir():
        raise build.ConfigError(f"runs: no directory {root}")

    def one(p: Path) -> dict[str, Any] | None:
        return read_metrics(p) if p.is_file() else None

    def manifest(p: Path) -> dict[str, Any] | None:
        return json.loads(p.read_text()) if p.is_file() else None

    fig3 = {}
    for p in sorted((root / "eval_fig3").glob("*/metrics.json")):
        m = read_metrics(p)
        fig3[int(m["config"]["effective"]["world"]["num_landmarks"])] = m
    return WorldRuns(
        fig3=fig3,
        fig5a=one(root / "eval_fig5a" / "metrics.json"),
        fig5b=one(root / "eval_fig5b" / "metrics.json"),
        c6=one(root / "eval_c6" / "metrics.json"),
        c3=[read_metrics(p) for p in sorted((root / "c3" / "eval").glob("*/metrics.json"))],
        one_step=manifest(root / "one_step" / "policy" / "manifest.json"),
        four_step=manifest(root / "four_step" / "policy" / "manifest.json"),
    )


def cmd_claims(args: SimpleNamespace) -> None:
    """The claims table of docs/results.md from one ``scripts/claims.sh`` directory per world."""
    from torchslam.claims import table

    runs, commands = {}, {}
    for d in args.runs:
        if d.name in runs:
            raise build.ConfigError(f"runs: two directories named {d.name!r}: the columns are named by them")
        runs[d.name] = claims_runs(d)
        cmd = d / "command.txt"  # written by claims.sh
        commands[d.name] = cmd.read_text().strip() if cmd.is_file() else "(unknown: no command.txt)"
    text = table(runs, commands)
    print(text)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")


FIGURES = {"summary": "run", "c6": "run", "fig3": "sweep", "fig4": "checkpoint", "timing": "runs"}
FIGURES["claims"] = "runs"


def draw(cfg: DictConfig) -> None:
    """The figure (or table) ``cfg.figure`` asks for; paths relative to the launch directory."""
    c = OmegaConf.to_object(cfg)
    if c.figure not in FIGURES:
        raise build.ConfigError(f"figure: must be one of {', '.join(FIGURES)}, got {c.figure}")
    need = FIGURES[c.figure]
    if not getattr(c, need):
        raise build.ConfigError(f"{need}: required for figure={c.figure}")
    if c.figure not in ("timing", "claims") and not c.out:
        raise build.ConfigError(
            f"out: required for figure={c.figure} (a PNG, e.g. docs/figures/{c.figure}.png)"
        )

    def path(p: str | None) -> Path | None:
        return None if p is None else Path(to_absolute_path(p))

    args = SimpleNamespace(**vars(c))
    args.run, args.checkpoint, args.out = path(c.run), path(c.checkpoint), path(c.out)
    args.runs = [path(p) for p in c.runs] if c.figure in ("timing", "claims") else path(c.sweep)
    cmds = {"summary": cmd_summary, "c6": cmd_c6, "fig3": cmd_fig3, "fig4": cmd_fig4, "timing": cmd_timing}
    cmds["claims"] = cmd_claims
    cmds[c.figure](args)


@hydra.main(version_base="1.3", config_path="../conf", config_name="figures")
def main(cfg: DictConfig) -> None:
    with cli.one_line_errors():
        draw(cfg)


if __name__ == "__main__":
    cli.refuse_bad_choices(sys.argv[1:], Path(__file__).resolve().parents[1] / "conf", "figures")
    main()
