#!/usr/bin/env python
"""Legs per second of the whole-leg compiled pass (``torchslam.leg_pass``) against today's default path
(the torch loop of ``Simulator.leg`` with the compiled filter step), side by side in one run, on 1 and 2
threads; with ``--psdp``, the four-step PSDP run (``train/psdp.py policy=svm horizon=4``) on both paths,
its wall time and the shares of simulation and SVM inference.

    .venv/bin/python benchmarks/bench_leg_pass.py            # legs/s table, updates docs/performance.md
    .venv/bin/python benchmarks/bench_leg_pass.py --psdp     # + the four-step PSDP run on both paths (~8 min)
    .venv/bin/python benchmarks/bench_leg_pass.py --quick    # seconds (CI)

The workload is PSDP's (``bench_rollout``'s): ``--states`` sampled start states x the 160-action set, one
spline leg each, common random numbers within a state, float32, in the world of ``--world`` (default
``default``, the calibrated world), ``psdp.chunk_size`` = 20,000 legs per call. Each row is a fresh child
process; every child runs ``--repeats`` chunks (each on its own noise seed) and reports the fastest, and
the rows alternate between the paths so that a change in the machine's load hits both. The pass and the
torch loop run on the same draws: the table gives the fraction of legs whose step count is the same on
both (float32: a leg can end a step earlier or later where its goal test sits at a rounding).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import bench_rollout
import common
import torch

ROOT = Path(__file__).resolve().parents[1]
PATHS = {"torch": "torch loop (compiled filter step)", "pass": "whole-leg pass"}


def child(cfg: dict) -> None:
    """One path x thread count in this (fresh) process; reports through :func:`common.child_result`."""
    common.set_threads(cfg["threads"])
    A, ns = cfg["actions"], cfg["states"]
    sim, actions, st = bench_rollout.setup(ns, A, torch.float32, cfg["device"], world=cfg["world"])
    sim.whole_leg = cfg["path"] == "pass"
    best, steps = None, []
    with torch.no_grad():
        bench_rollout.run_chunk(sim, actions, st, 0, 1, seed=99)  # warm-up (and the kernel's load)
        for r in range(cfg["repeats"]):
            t0 = time.perf_counter()
            res = bench_rollout.run_chunk(sim, actions, st, 0, ns, seed=r)
            if cfg["device"] != "cpu":
                torch.cuda.synchronize()
            sec = time.perf_counter() - t0
            best = sec if best is None else min(best, sec)
            steps.append(res.steps.cpu().tolist())
    common.child_result(dict(cfg, seconds=best, legs=ns * A, steps=steps))


def psdp_run(whole: bool, quick: bool, threads: int, device: str) -> dict:
    """``train/psdp.py policy=svm horizon=4`` (quick: a tiny two-step run) on one path; its manifest's
    wall, simulation and inference seconds and peak RSS."""
    with tempfile.TemporaryDirectory() as tmp:
        args = ["policy=svm", "horizon=2" if quick else "horizon=4", f"num_threads={threads}"]
        if quick:
            args += ["psdp.m1=16", "psdp.num_actions=8", "psdp.cv_folds=2", "example_episodes=0"]
        args += [f"device={device}", f"filter.whole_leg={str(whole).lower()}", f"hydra.run.dir={tmp}"]
        t0 = time.perf_counter()
        r = subprocess.run(
            [sys.executable, str(ROOT / "train" / "psdp.py"), *args],
            cwd=ROOT,
            capture_output=True,
            text=True,
            check=False,
        )
        total = time.perf_counter() - t0
        if r.returncode != 0:
            raise RuntimeError(f"train/psdp.py {' '.join(args)} failed:\n{r.stderr[-3000:]}")
        m = json.loads((Path(tmp) / "policy" / "manifest.json").read_text())
    sec = {k: sum(st["seconds"][k] for st in m["steps"].values()) for k in ("simulation", "inference")}
    return dict(
        args=" ".join(a for a in args if not a.startswith(("hydra.", "filter.whole_leg"))),
        wall=m["wall_seconds"],
        process=total,
        peak_rss_mib=m.get("peak_rss_mib"),
        **sec,
    )


def target_rows(results: dict, runs: dict | None, world: str, base_threads: int = 1) -> list[list[str]]:
    """The rows of the targets table (docs/performance.md) this run measured (``TARGETS_HEADER`` columns)."""
    rate = {k: r["legs"] / r["seconds"] for k, r in results.items()}
    rows = []
    if ("torch", 1) in rate and ("pass", 1) in rate:
        x = rate[("pass", 1)] / rate[("torch", 1)]
        rows.append(
            [
                f"whole-leg pass vs today's default path, legs/s, 1 thread, {world} world",
                ">= 4x",
                f"{x:.2f}x ({rate[('pass', 1)]:,.0f} vs {rate[('torch', 1)]:,.0f} legs/s, one run)",
                common.status(x, 4.0, higher_is_better=True),
                "bench_leg_pass",
            ]
        )
    if ("pass", 1) in rate and ("pass", 2) in rate:
        x = rate[("pass", 2)] / rate[("pass", 1)]
        rows.append(
            [
                "whole-leg pass, 2 threads vs 1",
                ">= 1.8x",
                f"{x:.2f}x (shared machine, load average at start in the section)",
                common.status(x, 1.8, higher_is_better=True),
                "bench_leg_pass",
            ]
        )
    r, torch_run = (runs or {}).get(("pass", base_threads)), (runs or {}).get(("torch", base_threads))
    if r is not None:
        rows.append(
            [
                f"four-step PSDP (`policy=svm horizon=4`) wall time, {world} world, 1 thread",
                "<= 60 s",
                f"{r['wall']:.0f} s (simulation {r['simulation']:.0f} s, SVM inference {r['inference']:.0f} s;"
                f" torch loop {torch_run['wall']:.0f} s in the same run)"
                if torch_run is not None
                else f"{r['wall']:.0f} s",
                common.status(r["wall"], 60.0, higher_is_better=False),
                "bench_leg_pass",
            ]
        )
        two = runs.get(("pass", 2))
        if two is not None and base_threads == 1:
            x, xp = r["wall"] / two["wall"], r["process"] / two["process"]
            rows.append(
                [
                    "four-step PSDP, 2 threads vs 1 (training wall)",
                    ">= 1.8x",
                    f"{x:.2f}x ({r['wall']:.0f} vs {two['wall']:.0f} s; process wall {xp:.2f}x)",
                    common.status(x, 1.8, higher_is_better=True),
                    "bench_leg_pass",
                ]
            )
        share = r["inference"] / r["wall"]
        rows.append(
            [
                "SVM inference share of the four-step PSDP run",
                "<= 20 %",
                f"{100 * share:.0f} %",
                common.status(share, 0.2, higher_is_better=False),
                "bench_leg_pass",
            ]
        )
    return rows


def main() -> None:
    p = common.parser(__doc__.split("\n")[0])
    p.set_defaults(world="default")
    p.add_argument(
        "--world", choices=common.WORLDS, default="default", help="simulated world (default: default)"
    )
    p.add_argument("--child", help=bench_rollout.argparse_hidden())
    p.add_argument("--states", type=int, default=125, help="start states (x 160 actions: 20,000 legs)")
    p.add_argument("--repeats", type=int, default=3, help="chunks per row; the fastest is reported")
    p.add_argument("--thread-counts", type=int, nargs="+", default=[1, 2])
    p.add_argument("--psdp", action="store_true", help="also the four-step PSDP run on both paths")
    args = p.parse_args()
    if args.child:
        child(json.loads(args.child))
        return
    info = common.machine_info(args.threads, args.device, args.world)
    A = 8 if args.quick else 160
    ns = 4 if args.quick else args.states
    repeats = 1 if args.quick else args.repeats
    threads = [1] if args.quick else args.thread_counts
    paths = ["torch", "pass"] if args.device == "cpu" else ["torch"]  # the pass is CPU-only
    results = {}
    for n in threads:
        for path in paths:
            cfg = dict(
                path=path,
                threads=n,
                actions=A,
                states=ns,
                repeats=repeats,
                device=args.device,
                world=args.world,
            )
            r = common.run_child([sys.argv[0], "--child", json.dumps(cfg)], timeout=1800)
            results[(path, n)] = r
            print(f"  {PATHS[path]:36s} threads {n}: {r['legs'] / r['seconds']:9.0f} legs/s", flush=True)
    rows = []
    for (path, n), r in results.items():
        base = results.get(("torch", n))
        one = results.get((path, 1))
        same = "-"
        if path == "pass" and base is not None:
            a = [s for rep in base["steps"] for s in rep]
            b = [s for rep in r["steps"] for s in rep]
            same = f"{sum(x == y for x, y in zip(a, b)) / len(a):.4f}"
        rate = r["legs"] / r["seconds"]
        rows.append(
            [
                PATHS[path],
                n,
                r["legs"],
                r["seconds"],
                rate,
                f"{rate / (base['legs'] / base['seconds']):.2f}x" if base is not None else "-",
                f"{rate / (one['legs'] / one['seconds']):.2f}x" if one is not None else "-",
                same,
                r["peak_rss_bytes"] / common.MIB,
            ]
        )
    headers = [
        "path",
        "threads",
        "legs",
        "seconds (fastest chunk)",
        "legs/s",
        "vs torch loop, same threads",
        "vs 1 thread, same path",
        "same step count",
        "peak RSS [MiB]",
    ]
    md = common.print_table(f"Simulator.leg, {A} actions, float32, {args.world} world", headers, rows)
    psdp_md, runs = "", {}
    if args.psdp:
        # every path at --threads, then the pass at the other thread counts (keyed by (path, threads))
        jobs = [(path, args.threads) for path in paths]
        if "pass" in paths and not args.quick:
            jobs += [("pass", n) for n in threads if n != args.threads]
        for path, n in jobs:
            runs[(path, n)] = r = psdp_run(path == "pass", args.quick, n, args.device)
            print(f"  PSDP, {PATHS[path]}, {n} thread(s): {r['wall']:.1f} s wall", flush=True)
        base_torch = runs.get(("torch", args.threads))
        prow = []
        for (path, n), r in runs.items():
            base = runs[(path, args.threads)]
            prow.append(
                [
                    PATHS[path],
                    n,
                    r["wall"],
                    r["process"],
                    r["simulation"],
                    f"{100 * r['simulation'] / r['wall']:.0f} %",
                    r["inference"],
                    f"{100 * r['inference'] / r['wall']:.0f} %",
                    r["peak_rss_mib"],
                    f"{base_torch['wall'] / r['wall']:.2f}x" if base_torch is not None else "-",
                    f"{base['wall'] / r['wall']:.2f}x",
                ]
            )
        pm = common.print_table(
            f"train/psdp.py {runs[(paths[0], args.threads)]['args']}",
            [
                "path",
                "threads",
                "training wall [s]",
                "process wall [s]",
                "simulation [s]",
                "share",
                "SVM inference [s]",
                "share",
                "peak RSS [MiB]",
                "vs torch loop",
                f"vs {args.threads} thread(s), same path",
            ],
            prow,
        )
        psdp_md = (
            "\n\n### The four-step PSDP run on both paths\n\n"
            f"`python train/psdp.py {runs[(paths[0], args.threads)]['args']} filter.whole_leg=true|false` (training wall, "
            "simulation and inference seconds from its `policy/manifest.json`, summed over the steps; process "
            "wall: the command's, with start-up and files), the runs one after the other in this run (the pass "
            "also at `num_threads` = the other thread counts):\n\n" + pm
        )
    if not args.no_write:
        body = (
            "## Whole-leg compiled pass (`benchmarks/bench_leg_pass.py`)\n\n"
            + common.info_block(info)
            + "\n\nThe whole-leg pass (`torchslam/leg_pass.py`, `torchslam/csrc/leg_pass.cpp`: one C++ loop per "
            "filter over its leg, filters in parallel) against today's default path (the torch loop of "
            "`Simulator.leg`, compiled filter step), on PSDP's workload (bench_rollout's, one chunk of "
            f"{ns} states x {A} actions), the fastest of {repeats} chunk(s) per row, each row a fresh "
            "process. The machine is shared with other jobs: compare the ratios of this one run, not the "
            "absolute numbers across runs.\n\n" + md + psdp_md
        )
        common.write_section(args.out, "bench_leg_pass", body)
        if not args.quick and args.device == "cpu":
            common.update_targets(
                args.out, target_rows(results, runs if args.psdp else None, args.world, args.threads)
            )


if __name__ == "__main__":
    main()
