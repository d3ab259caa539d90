#!/usr/bin/env python
"""How PSDP's cost grows with m1, the number of actions, the horizon and the number of landmarks.

    .venv/bin/python benchmarks/bench_scaling.py            # full table, updates docs/performance.md
    .venv/bin/python benchmarks/bench_scaling.py --quick    # seconds (CI)

Kollar & Roy state the cost as ``O(n (n + 1) / 2 * a * m1 * m2)`` legs for horizon ``n``, ``a``
actions, ``m1`` states and ``m2`` rollouts (our count adds one hand-controller leg per (state, rollout)
for the baseline: ``a + 1``). Small configurations around a base one vary one axis at a time; each runs
``PSDP.train`` (SVM, float32) in its own child process, the fastest of three runs. ``psdp.chunk_size``
is one base chunk (``m1 * a`` legs of the base), so every configuration runs full chunks and the time
should follow the leg count; the fitted exponent of simulation time against predicted legs along each axis is then
about 1. The landmark count is not in the formula: it sets the cost per leg (the state has ``3 + 2L``
entries, the covariance ``(3 + 2L)^2``), shown as seconds per leg. The simulator is that of ``--world``
(default ``default``: the calibrated ``conf/*/default.yaml``; ``short_range``: the pre-calibration
world of the older tables; docs/calibration.md).
"""

from __future__ import annotations

import json
import math
import sys

import bench_psdp
import common


def slope(xs: list[float], ys: list[float]) -> float:
    """Least-squares slope of log(y) against log(x)."""
    lx, ly = [math.log(x) for x in xs], [math.log(y) for y in ys]
    mx, my = sum(lx) / len(lx), sum(ly) / len(ly)
    den = sum((a - mx) ** 2 for a in lx)
    return sum((a - mx) * (b - my) for a, b in zip(lx, ly)) / den if den > 0 else float("nan")


def main() -> None:
    p = common.add_world_option(common.parser(__doc__.split("\n")[0]))
    p.add_argument("--child", help=__import__("argparse").SUPPRESS)
    args = p.parse_args()
    if args.child:
        cfg = json.loads(args.child)
        common.set_threads(cfg["threads"])
        runs = [bench_psdp.run_psdp(cfg) for _ in range(cfg["repeats"])]  # the fastest of a few (noise)
        common.child_result(min(runs, key=lambda r: sum(s["sim"] for s in r["steps"])))
        return
    common.set_threads(args.threads)
    info = common.machine_info(args.threads, args.device, args.world)
    if args.quick:
        base = dict(m1=8, actions=4, num_landmarks=10, horizon=1)
        axes = {"horizon": [1, 2]}
    else:
        base = dict(m1=40, actions=16, num_landmarks=10, horizon=1)
        axes = {
            "m1": [40, 80, 160],
            "actions": [16, 32, 64],
            "horizon": [1, 2, 3],
            "num_landmarks": [5, 10, 20, 30],
        }
    chunk = base["m1"] * base["actions"]

    cache: dict[tuple, dict] = {}

    def measure(cfg: dict) -> dict:
        key = tuple(sorted(cfg.items()))
        if key not in cache:
            full = dict(cfg, m2=1, chunk_size=chunk, policy="svm", dtype="float32", threads=args.threads)
            full["world"] = args.world
            full["repeats"] = 1 if args.quick else 3
            r = common.run_child([sys.argv[0], "--child", json.dumps(full)], timeout=1800)
            r["sim"] = sum(s["sim"] for s in r["steps"])
            r["legs"] = bench_psdp.legs(cfg["horizon"], cfg["m1"], 1, cfg["actions"])
            cache[key] = r
            print(
                f"  m1={cfg['m1']} A={cfg['actions']} L={cfg['num_landmarks']} T={cfg['horizon']}: "
                f"{r['legs']} legs, sim {r['sim']:.2f} s, wall {r['wall']:.2f} s",
                flush=True,
            )
        return cache[key]

    b = measure(base)
    rows, fits = [], []
    for axis, values in axes.items():
        pts = []
        for v in values:
            cfg = dict(base, **{axis: v})
            r = measure(cfg)
            T, A, m1 = cfg["horizon"], cfg["actions"], cfg["m1"]
            paper_count = T * (T + 1) // 2 * A * m1
            pts.append((r["legs"], r["sim"], v, r["sim"] / r["legs"]))
            rows.append(
                [
                    axis,
                    m1,
                    A,
                    cfg["num_landmarks"],
                    T,
                    paper_count,
                    r["legs"],
                    r["wall"],
                    r["sim"],
                    1e3 * r["sim"] / r["legs"],
                    r["legs"] / b["legs"],
                    r["sim"] / b["sim"],
                    r["peak_rss_bytes"] / common.MIB,
                    sum(st.get("capped", 0) for st in r["steps"]),
                ]
            )
        if len(pts) > 1:
            if axis == "num_landmarks":
                fits.append([axis, "seconds per leg vs L", slope([q[2] for q in pts], [q[3] for q in pts])])
            else:
                fits.append(
                    [
                        axis,
                        "simulation seconds vs predicted legs",
                        slope([q[0] for q in pts], [q[1] for q in pts]),
                    ]
                )
    headers = [
        "axis",
        "m1",
        "actions",
        "L",
        "T",
        "n(n+1)/2 a m1 m2",
        "legs (+ hand)",
        "wall [s]",
        "simulation [s]",
        "ms per leg",
        "legs / base",
        "simulation / base",
        "peak RSS [MiB]",
        "legs at the step cap",
    ]
    md = common.print_table("PSDP scaling", headers, rows)
    fm = common.print_table("fitted log-log exponents", ["axis", "fit", "exponent"], fits)
    if not args.no_write:
        body = (
            "## Scaling of PSDP (`benchmarks/bench_scaling.py`)\n\n"
            + common.info_block(info)
            + "\n\nOne axis at a time around the base configuration (m1 = "
            f"{base['m1']}, {base['actions']} actions, L = {base['num_landmarks']}, T = {base['horizon']}, "
            f"m2 = 1), `PSDP.train` with the SVM in the world of `--world {args.world}` (above), float32, `chunk_size` = {chunk} legs (one base chunk, so "
            "every run fills its chunks), one child process per configuration, the fastest of "
            f"{1 if args.quick else 3} runs (the machine is shared). The paper's cost is "
            "`n(n+1)/2 a m1 m2` legs; we also run one hand-controller leg per (state, rollout) per leg "
            "level (`a + 1`). A fitted exponent of 1 along m1, actions and T means simulation time grows "
            "as the predicted leg count; L is not in the count and sets the cost per leg. A leg that runs to "
            "the step cap (`controller.max_steps`, last column) keeps the loop going for hundreds of steps "
            "on a batch of one, which can dominate a small run's seconds.\n\n" + md + "\n\n" + fm
        )
        common.write_section(args.out, "bench_scaling", body)


if __name__ == "__main__":
    main()
