#!/usr/bin/env python
"""Legs per second and peak memory of the rollout engine (``Simulator.leg``: spline, P-D tracker,
noisy motion and sensing, EKF-SLAM), and where its time goes.

    .venv/bin/python benchmarks/bench_rollout.py            # full table, updates docs/performance.md
    .venv/bin/python benchmarks/bench_rollout.py --quick    # seconds (CI)

The workload is PSDP's: ``S`` sampled start states (``torchslam.mdp.sample_start_states``, 10
landmarks, the 35 x 35 m world) times every action of the 160-action set, one leg each, in the world of
``--world`` (default ``default``: the calibrated ``conf/*/default.yaml``; ``short_range``: the pre-calibration
world of the older tables; docs/calibration.md), with
common random numbers within a state, simulated ``chunk`` legs per ``Simulator.leg`` call
(``psdp.chunk_size``, default 20,000). Every configuration runs in its own child process, so its
``ru_maxrss`` is its own; the table gives the RSS after set-up (imports, states) and the peak.

*Batch utilisation* is the mean number of control steps of a leg over the number of loop iterations
of its chunk (the longest leg). Without active-set compaction (``--compact-below 0``) finished legs stay
in the batch, masked, until the chunk ends; with it (the simulator's default ``compact_below``) the loop
gathers the running legs into a smaller working set whenever fewer than that fraction still run. The full
run adds a row with compaction off at the default chunk, so the two are compared in one run.

``--profile`` (on by default) runs one chunk under ``torch.profiler`` with the simulator's phases
(controller, motion, sensing, predict, update, noise) annotated by wrapping the instances' methods in
``record_function`` here; the library is not modified.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time

import common
import torch
from torch.profiler import ProfilerActivity, profile, record_function

from torchslam.config import build
from torchslam.config.sim import FilterConfig
from torchslam.mdp import sample_start_states
from torchslam.noise import GroupedNoise
from torchslam.world import WorldSettings


def setup(
    num_states: int,
    num_actions: int,
    dtype: torch.dtype,
    device: str,
    seed: int = 0,
    compact_below: float | None = None,
    world: str = "default",
):
    """The simulator of ``world`` (:data:`common.WORLDS`), its action set and ``num_states`` start states
    (PSDP's proposal). ``compact_below`` overrides the simulator's active-set compaction threshold
    (``None``: default)."""
    flt, w = FilterConfig(), common.world(world)
    sim = common.simulator(w, flt).to(device)
    if compact_below is not None:
        sim.compact_below = float(compact_below)
    actions = build.actions(w["actions"], num_actions).to(device=device, dtype=dtype)
    st = sample_start_states(
        num_states,
        num_waypoints=1,
        world=WorldSettings(),
        pose_cov=build.pose_cov(flt),
        generator=torch.Generator().manual_seed(seed),
    ).to(device=device, dtype=dtype)
    return sim, actions, st


def run_chunk(sim, actions, st, s0: int, s1: int, seed: int):
    """Legs of states ``s0..s1`` x every action; returns the :class:`LegResult`."""
    A = actions.shape[0]
    ns = s1 - s0
    pair = torch.arange(ns, device=actions.device)
    idx = s0 + pair.repeat_interleave(A)
    sub = st.index(idx)
    noise = GroupedNoise(pair.repeat_interleave(A), torch.Generator().manual_seed(seed), ns)
    return sim.leg(
        true_pose=sub.true_pose,
        belief=sub.belief,
        landmarks=sub.landmarks,
        goal=sub.waypoints[:, 0],
        action=actions.repeat(ns, 1),
        noise=noise,
    )


def child(cfg: dict) -> None:
    """One configuration in this (fresh) process; reports through :func:`common.child_result`."""
    common.set_threads(cfg["threads"])
    dtype = getattr(torch, cfg["dtype"])
    A, chunk = cfg["actions"], cfg["chunk"]
    per_chunk = max(1, chunk // A)
    num_states = cfg["states"]
    sim, actions, st = setup(
        num_states, A, dtype, cfg["device"], compact_below=cfg.get("compact_below"), world=cfg["world"]
    )
    cfg["compact_below"] = sim.compact_below
    setup_rss = common.current_rss_bytes()
    legs, steps_sum, iters, chunks = 0, 0, 0, 0
    with torch.no_grad():
        run_chunk(sim, actions, st, 0, 1, seed=99)  # warm-up
        t0 = time.perf_counter()
        for s0 in range(0, num_states, per_chunk):
            s1 = min(num_states, s0 + per_chunk)
            res = run_chunk(sim, actions, st, s0, s1, seed=s0)
            legs += res.steps.numel()
            steps_sum += int(res.steps.sum())
            iters += int(res.steps.max()) * res.steps.numel()
            chunks += 1
        if cfg["device"] != "cpu":
            torch.cuda.synchronize()
        sec = time.perf_counter() - t0
    out = dict(cfg, seconds=sec, legs=legs, steps=steps_sum, iters=iters, chunks=chunks, setup_rss=setup_rss)
    if cfg["device"] != "cpu":
        out["cuda_peak_bytes"] = torch.cuda.max_memory_allocated()
    common.child_result(out)


def annotate(sim, noise_cls) -> None:
    """Wrap the simulator's phases (instance attributes) in ``record_function`` ranges."""

    def wrap(obj, name, label):
        fn = getattr(obj, name)

        def wrapped(*a, **k):
            with record_function(label):
                return fn(*a, **k)

        setattr(obj, name, wrapped)

    wrap(sim.tracker, "step", "phase: controller.step")
    wrap(sim.tracker, "done", "phase: controller.done")
    wrap(sim.motion, "sample", "phase: motion.sample (truth)")
    wrap(sim.sensor, "sample", "phase: sensor.sample (truth)")
    wrap(sim.sensor, "visible", "phase: sensor.visible (truth)")
    wrap(sim.ekf, "step", "phase: ekf.step")  # fused predict + update; otherwise the two below, nested
    wrap(sim.ekf, "predict", "phase: ekf.predict")
    wrap(sim.ekf, "update", "phase: ekf.update")
    orig = noise_cls.draw

    def draw(self, *a, **k):
        with record_function("phase: noise.draw"):
            return orig(self, *a, **k)

    noise_cls.draw = draw


def where_the_time_goes(
    num_states: int,
    A: int,
    dtype: torch.dtype,
    device: str,
    top: int,
    compact_below: float | None = None,
    world: str = "default",
):
    """Profile one chunk; returns (phase rows, op rows, seconds, legs)."""
    sim, actions, st = setup(num_states, A, dtype, device, compact_below=compact_below, world=world)
    annotate(sim, GroupedNoise)
    with torch.no_grad():
        run_chunk(sim, actions, st, 0, 1, seed=99)
        with profile(activities=[ProfilerActivity.CPU]) as prof:
            t0 = time.perf_counter()
            res = run_chunk(sim, actions, st, 0, num_states, seed=0)
            sec = time.perf_counter() - t0
    ka = prof.key_averages()
    total_self = sum(e.self_cpu_time_total for e in ka)
    phases = sorted((e for e in ka if e.key.startswith("phase: ")), key=lambda e: -e.cpu_time_total)
    phase_rows = [
        [e.key[7:], e.count, e.cpu_time_total / 1e6, 100.0 * e.cpu_time_total / total_self] for e in phases
    ]
    ops = sorted((e for e in ka if not e.key.startswith("phase: ")), key=lambda e: -e.self_cpu_time_total)
    op_rows = [
        [f"`{e.key}`", e.count, e.self_cpu_time_total / 1e6, 100.0 * e.self_cpu_time_total / total_self]
        for e in ops[:top]
    ]
    steps = res.steps.float()
    return phase_rows, op_rows, sec, res.steps.numel(), float(steps.mean()), int(steps.max())


def main() -> None:
    p = common.add_world_option(common.parser(__doc__.split("\n")[0]))
    p.add_argument("--child", help=argparse_hidden())
    p.add_argument("--dtype", default="float32", choices=["float32", "float64"])
    p.add_argument("--actions", type=int, default=160)
    p.add_argument("--no-profile", action="store_true", help="skip the torch.profiler run")
    p.add_argument("--child-timeout", type=float, default=600.0, help="seconds per configuration")
    p.add_argument(
        "--compact-below",
        type=float,
        default=None,
        help="Simulator.compact_below for every row (default: the simulator's; 0 disables compaction)",
    )
    args = p.parse_args()
    if args.child:
        child(json.loads(args.child))
        return
    common.set_threads(args.threads)
    info = common.machine_info(args.threads, args.device, args.world)
    w = common.world(args.world)
    A = 8 if args.quick else args.actions
    base_states = 4 if args.quick else 125
    chunks = [32] if args.quick else [1600, 5000, 20000, 40000]
    default_chunk = 32 if args.quick else 20000
    cb = args.compact_below
    configs = [
        dict(chunk=c, threads=args.threads, states=max(base_states, c // A), compact_below=cb) for c in chunks
    ]
    # the same chunk without compaction, in the same run (skipped when every row already runs without it)
    off_cfg = dict(chunk=default_chunk, threads=args.threads, states=max(base_states, default_chunk // A))
    off_cfg["compact_below"] = 0.0
    if cb != 0.0:
        configs.append(off_cfg)
    # 1 vs 2 threads once, on one small chunk (two threads can be many times slower when other processes
    # load the CPU, so the comparison is kept short); the second 2-thread run lets OpenMP's idle threads
    # sleep instead of spin (OMP_WAIT_POLICY=PASSIVE, read when the child process starts)
    other = 2 if args.threads == 1 else 1
    thread_chunk = chunks[0]
    thread_cfgs = [
        dict(chunk=thread_chunk, threads=n, states=max(1, thread_chunk // A), env=env, compact_below=cb)
        for n, env in ((args.threads, ""), (other, ""), (other, "OMP_WAIT_POLICY=PASSIVE"))
    ]
    if not args.quick:
        configs += thread_cfgs

    rows, measured = [], {}
    for c in configs:
        cfg = dict(c, actions=A, dtype=args.dtype, device=args.device, world=args.world)
        env = dict([c["env"].split("=")]) if c.get("env") else None
        try:
            r = common.run_child(
                [sys.argv[0], "--child", json.dumps(cfg)], timeout=args.child_timeout, env=env
            )
        except subprocess.TimeoutExpired:
            rows.append(
                [
                    c["chunk"],
                    c["threads"],
                    c.get("env", ""),
                    "default" if c.get("compact_below") is None else c["compact_below"],
                    cfg["states"] * A,
                    "-",
                    f"> {args.child_timeout:.0f}",
                ]
                + ["-"] * 5
            )
            print(f"  chunk {c['chunk']:6d} threads {c['threads']}: timed out", flush=True)
            continue
        measured[(c["chunk"], c["threads"], c["states"], c.get("env", ""), c.get("compact_below"))] = r
        rate = r["legs"] / r["seconds"]
        rows.append(
            [
                r["chunk"],
                r["threads"],
                c.get("env") or "-",
                r["compact_below"],
                r["legs"],
                r["chunks"],
                r["seconds"],
                rate,
                r["steps"] / r["seconds"],
                r["steps"] / r["iters"],
                r["setup_rss"] / common.MIB,
                r["peak_rss_bytes"] / common.MIB,
            ]
        )
        print(
            f"  chunk {r['chunk']:6d} threads {r['threads']} compact_below {r['compact_below']}: "
            f"{rate:8.0f} legs/s",
            flush=True,
        )
    headers = [
        "chunk [legs]",
        "threads",
        "environment",
        "compact_below",
        "legs",
        "chunks",
        "seconds",
        "legs/s",
        "leg-steps/s",
        "batch utilisation",
        "RSS after set-up [MiB]",
        "peak RSS [MiB]",
    ]
    md = common.print_table(f"Simulator.leg, {A} actions, {args.dtype}", headers, rows)
    thr_line = ""
    if not args.quick:
        a, b, c = (
            measured.get((t["chunk"], t["threads"], t["states"], t["env"], t["compact_below"]))
            for t in thread_cfgs
        )
        if a is None or b is None or c is None:
            thr_line = f"1 vs 2 threads: a run timed out after {args.child_timeout:.0f} s (see the table)."
        else:
            rate = {k: v["legs"] / v["seconds"] for k, v in (("a", a), ("b", b), ("c", c))}
            thr_line = (
                f"1 vs 2 threads (last three rows, one chunk of {a['legs']} legs, load average at start "
                f"{info['load average at start']}): {args.threads} thread(s) ran "
                f"{rate['a'] / rate['b']:.2f}x the "
                f"legs/s of {other}; with `OMP_WAIT_POLICY=PASSIVE`, {other} threads ran "
                f"{rate['c'] / rate['b']:.2f}x the legs/s they ran without it and {rate['c'] / rate['a']:.2f}x "
                f"those of {args.threads}."
            )
    print(thr_line)
    compact_line = ""
    if cb != 0.0:
        on = measured.get((default_chunk, args.threads, off_cfg["states"], "", cb))
        off = measured.get((default_chunk, args.threads, off_cfg["states"], "", 0.0))
        if on is not None and off is not None:
            r_on, r_off = on["legs"] / on["seconds"], off["legs"] / off["seconds"]
            compact_line = (
                f"Active-set compaction (chunk {default_chunk}, same run): `compact_below` "
                f"{on['compact_below']} ran {r_on:,.0f} legs/s, compaction off {r_off:,.0f} legs/s "
                f"({r_on / r_off:.2f}x)."
            )
    print(compact_line)

    prof_md = ""
    if not args.no_profile:
        ns = base_states if args.quick else default_chunk // A
        phase_rows, op_rows, sec, legs, mean_steps, max_steps = where_the_time_goes(
            ns, A, getattr(torch, args.dtype), args.device, top=15, compact_below=cb, world=args.world
        )
        pm = common.print_table(
            "phases (cpu time incl. children)", ["phase", "calls", "seconds", "% of total"], phase_rows
        )
        om = common.print_table("top ops (self cpu time)", ["op", "calls", "seconds", "% of total"], op_rows)
        prof_md = (
            f"### Where the time goes\n\n`torch.profiler` over one chunk of {legs:,} legs ({ns} states x {A} "
            f"actions, {args.dtype}, {args.threads} thread(s)): {sec:.1f} s under the profiler, "
            f"{max_steps} loop iterations for a mean of {mean_steps:.1f} control steps per leg "
            f"(utilisation {mean_steps / max_steps:.2f}). Phases are the simulator's calls, wrapped in "
            "`record_function` by the benchmark (time includes the ops they run; the loop's own "
            "bookkeeping in `Simulator.leg` is the rest).\n\n"
            + pm
            + "\n\nTop aten ops by self CPU time:\n\n"
            + om
        )

    if not args.no_write:
        body = (
            "## Rollout engine (`benchmarks/bench_rollout.py`)\n\n"
            + common.info_block(info)
            + f"\n\nPSDP's workload: sampled start states x {A} actions, one spline leg each (the world "
            f"above, `--world {args.world}`: 10 landmarks, 35 x 35 m, {w['sensor'].max_range:g} m sensor, "
            f"{w['controller'].dt:g} s control step, {w['controller'].max_steps}-step cap), "
            "`Simulator.leg` on `chunk` legs at a time under `torch.no_grad`. Each row is a fresh child "
            "process (its own `ru_maxrss`). *leg-steps/s* counts control steps of unfinished legs; "
            "*batch utilisation* is that over the loop iterations of the chunk (its longest leg); "
            "*compact_below* is `Simulator.compact_below` (active-set compaction: the loop gathers the "
            "running legs into a smaller working set when fewer than that fraction of it still run; 0: "
            "finished legs stay in the batch, masked).\n\n"
            + md
            + "\n\n"
            + thr_line
            + ("\n\n" + compact_line if compact_line else "")
            + "\n\n"
            + prof_md
        )
        common.write_section(args.out, "bench_rollout", body)


def argparse_hidden() -> str:
    import argparse

    return argparse.SUPPRESS


if __name__ == "__main__":
    main()
