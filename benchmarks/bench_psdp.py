#!/usr/bin/env python
"""Wall time and peak memory of PSDP (``torchslam.psdp.PSDP.train``), broken into simulation,
classifier fit and classifier inference.

    .venv/bin/python benchmarks/bench_psdp.py                          # paper scale (m1=1000, T=1, 4)
    .venv/bin/python benchmarks/bench_psdp.py --m1 125 --horizons 1 4  # medium, extrapolated to it
    .venv/bin/python benchmarks/bench_psdp.py --quick                  # m1=16, 8 actions, T=1 and 2 (seconds)

Each horizon runs in its own child process (its own ``ru_maxrss``): the simulator of ``--world`` (default ``default``: the calibrated ``conf/*/default.yaml``; ``short_range``: the pre-calibration
world of the older tables; docs/calibration.md; 10 landmarks, 35 x 35 m in
both), the default SVM (RBF, C = 5, gamma = 0.2),
float32 simulation, ``m2 = 1``, ``psdp.chunk_size = 20,000`` legs. The phases are PSDP's own
accounting: ``StepData.sim_seconds`` and ``StepData.inference_seconds`` per step, and the fit seconds
the ``on_step`` callback receives. This is ``PSDP.train`` only: ``train/psdp.py`` adds cross-validation
(``psdp.cv_folds`` refits per step), policy files, TensorBoard and example episodes on top.

Legs simulated: ``sum_t (T - t + 1) * m1 * m2 * (A + 1) = T (T + 1) / 2 * m1 * m2 * (A + 1)`` (every
action plus the hand-controller baseline). Classifier rows inferred: ``sum_t (T - t) * m1 * m2 * (A + 1)``.

When ``m1`` or the action count is not the paper's, the script extrapolates to the paper's scale,
clearly labelled: simulation seconds per leg times the paper's leg count (valid when the measured run
fills its chunks: ``m1 * A >= chunk_size``, e.g. ``m1 = 125``); inference and fit from a probe SVM of
the paper's size (1,000 states, labels uniform over the 160 actions, as realistic for ``m2 = 1``, see
``bench_classifier``) timed in a child process on one chunk of rows; peak memory as the measured peak
of the T = 1 run (one full chunk) plus the RSS the probe's inference of one chunk added.
"""

from __future__ import annotations

import json
import sys
import time

import common
import numpy as np
import torch

from torchslam.config import build
from torchslam.config.psdp import PSDPConfig, SVMPolicyConfig
from torchslam.config.sim import FilterConfig
from torchslam.mdp import sample_start_states, waypoint_features
from torchslam.policy import MLPClassifier, SVMClassifier
from torchslam.psdp import PSDP, PSDPSettings
from torchslam.world import WorldSettings

PAPER = dict(m1=1000, m2=1, actions=160)
PAPER_HORIZONS = (1, 4)
WOULD = {"met": "meet", "missed": "miss"}


def legs(T: int, m1: int, m2: int, A: int) -> int:
    return T * (T + 1) // 2 * m1 * m2 * (A + 1)


def inferred_rows(T: int, m1: int, m2: int, A: int) -> int:
    return T * (T - 1) // 2 * m1 * m2 * (A + 1)


def make_factory(policy: str, A: int):
    p = SVMPolicyConfig()
    if policy == "svm":
        return lambda t: SVMClassifier(C=p.C, gamma=p.gamma, standardize=p.standardize)
    return lambda t: MLPClassifier(A, seed=t)


def run_psdp(cfg: dict) -> dict:
    """PSDP.train for one configuration (``cfg["world"]``: :data:`common.WORLDS`); per-step phase
    seconds, peak RSS is the caller's."""
    flt, w = FilterConfig(), common.world(cfg.get("world", "default"))
    sim = common.simulator(w, flt)
    A = cfg["actions"]
    settings = PSDPSettings(
        horizon=cfg["horizon"],
        m1=cfg["m1"],
        m2=cfg["m2"],
        chunk_size=cfg["chunk_size"],
        world=WorldSettings(num_landmarks=cfg.get("num_landmarks", WorldSettings.num_landmarks)),
        seed=cfg.get("seed", 0),
    )
    steps: list[dict] = []

    def on_step(data, clf, fit_s):
        steps.append(
            dict(
                t=data.t,
                sim=data.sim_seconds,
                inference=data.inference_seconds,
                fit=fit_s,
                distinct=int(len(np.unique(data.labels))),
                support_vectors=int(getattr(clf, "num_support_vectors", 0)),
                capped=int(data.capped_legs),
            )
        )

    learner = PSDP(
        sim,
        build.actions(w["actions"], A),
        settings,
        pose_cov=build.pose_cov(flt),
        make_classifier=make_factory(cfg["policy"], A),
        dtype=getattr(torch, cfg["dtype"]),
    )
    setup_rss = common.current_rss_bytes()
    t0 = time.perf_counter()
    learner.train(on_step)
    wall = time.perf_counter() - t0
    return dict(cfg, wall=wall, steps=steps, setup_rss=setup_rss)


def child(cfg: dict) -> None:
    common.set_threads(cfg["threads"])
    common.child_result(run_psdp(cfg))


def probe_paper_classifier(policy: str, rows: int) -> dict:
    """Fit and inference cost of a paper-size classifier (1,000 states, labels uniform over 160 actions):
    fit seconds, inference seconds per row and the RSS its inference of ``rows`` rows (one chunk of legs,
    one ``predict_torch`` call as in a rollout) adds. Run in a child process."""
    st = sample_start_states(
        PAPER["m1"] + rows,
        num_waypoints=1,
        world=WorldSettings(num_landmarks=0),  # only the pose and the waypoints are needed
        pose_cov=build.pose_cov(FilterConfig()),
        generator=torch.Generator().manual_seed(0),
    )
    X = waypoint_features(st.belief.pose, st.waypoints)
    y = np.random.default_rng(0).integers(0, PAPER["actions"], PAPER["m1"])
    clf = make_factory(policy, PAPER["actions"])(1)
    t0 = time.perf_counter()
    clf.fit(X[: PAPER["m1"]].numpy(), y)
    fit_s = time.perf_counter() - t0
    Xq = X[PAPER["m1"] :].float()
    clf.predict_torch(Xq[:8])
    rss_before = common.current_rss_bytes()
    t0 = time.perf_counter()
    clf.predict_torch(Xq)
    per_row = (time.perf_counter() - t0) / rows
    k = len(getattr(clf, "classes", range(PAPER["actions"])))
    return dict(
        fit=fit_s,
        per_row=per_row,
        classes=k,
        support_vectors=int(getattr(clf, "num_support_vectors", 0)),
        rss_before=rss_before,
    )


def main() -> None:
    p = common.add_world_option(common.parser(__doc__.split("\n")[0]))
    p.add_argument("--child", help=__import__("argparse").SUPPRESS)
    p.add_argument("--probe", help=__import__("argparse").SUPPRESS)
    p.add_argument("--m1", type=int, default=PAPER["m1"])
    p.add_argument("--m2", type=int, default=PAPER["m2"])
    p.add_argument("--actions", type=int, default=PAPER["actions"])
    p.add_argument("--horizons", type=int, nargs="+", default=[1, 4])
    p.add_argument("--chunk-size", type=int, default=PSDPConfig().chunk_size)
    p.add_argument("--policy", choices=["svm", "mlp"], default="svm")
    p.add_argument("--dtype", choices=["float32", "float64"], default="float32")
    args = p.parse_args()
    if args.child:
        child(json.loads(args.child))
        return
    if args.probe:
        cfg = json.loads(args.probe)
        common.set_threads(cfg["threads"])
        common.child_result(probe_paper_classifier(cfg["policy"], cfg["rows"]))
        return
    common.set_threads(args.threads)
    if args.quick:
        args.m1, args.actions, args.horizons = 16, 8, [1, 2]
    info = common.machine_info(args.threads, args.device, args.world)
    paper = (args.m1, args.m2, args.actions) == (PAPER["m1"], PAPER["m2"], PAPER["actions"])
    m1, m2, A = args.m1, args.m2, args.actions

    rows, runs = [], {}
    for T in args.horizons:
        cfg = dict(
            m1=m1,
            m2=m2,
            actions=A,
            horizon=T,
            chunk_size=args.chunk_size,
            policy=args.policy,
            dtype=args.dtype,
            threads=args.threads,
            world=args.world,
        )
        r = common.run_child([sys.argv[0], "--child", json.dumps(cfg)], timeout=4 * 3600)
        runs[T] = r
        sim = sum(s["sim"] for s in r["steps"])
        inf = sum(s["inference"] for s in r["steps"])
        fit = sum(s["fit"] for s in r["steps"])
        n_legs = legs(T, m1, m2, A)
        rows.append(
            [
                T,
                m1,
                A,
                n_legs,
                r["wall"],
                sim,
                inf,
                fit,
                r["wall"] - sim - inf - fit,
                n_legs / sim,
                r["peak_rss_bytes"] / common.MIB,
                " / ".join(str(s["distinct"]) for s in r["steps"]),
                " / ".join(str(s["support_vectors"]) for s in r["steps"]),
            ]
        )
        print(
            f"  T={T}: wall {r['wall']:.1f} s (sim {sim:.1f}, inference {inf:.2f}, fit {fit:.2f})", flush=True
        )
    headers = [
        "T",
        "m1",
        "actions",
        "legs",
        "wall [s]",
        "simulation [s]",
        "inference [s]",
        "fit [s]",
        "other [s]",
        "legs/s (simulation)",
        "peak RSS [MiB]",
        "distinct labels (t=T..1)",
        "support vectors (t=T..1)",
    ]
    md = common.print_table(f"PSDP.train, m1={m1}, m2={m2}, {A} actions, {args.policy}", headers, rows)

    # paper-scale numbers: measured, or extrapolated from this run
    src = "bench_psdp" + (" (--quick)" if args.quick else "")
    ext_md, targets = "", []
    paper_rows = {}
    if paper:
        for T, r in runs.items():
            paper_rows[T] = dict(wall=r["wall"], rss=r["peak_rss_bytes"], kind="measured")
    elif not args.quick:
        probe = common.run_child(
            [
                sys.argv[0],
                "--probe",
                json.dumps(dict(policy=args.policy, rows=args.chunk_size, threads=args.threads)),
            ]
        )
        probe["extra_rss"] = max(0, probe["peak_rss_bytes"] - probe["rss_before"])
        ext = []
        # simulation seconds per leg; the simulation memory of one full chunk is the peak of the
        # smallest-horizon run (T = 1 has no inference)
        pooled = sum(sum(st["sim"] for st in r["steps"]) for r in runs.values()) / sum(
            legs(T, m1, m2, A) for T in runs
        )

        def per_leg(T: int) -> float:  # the run of the same horizon where there is one
            r = runs.get(T)
            return pooled if r is None else sum(st["sim"] for st in r["steps"]) / legs(T, m1, m2, A)

        base_rss = runs[min(runs)]["peak_rss_bytes"]
        for T in PAPER_HORIZONS:
            P_legs = legs(T, PAPER["m1"], PAPER["m2"], PAPER["actions"])
            P_rows = inferred_rows(T, PAPER["m1"], PAPER["m2"], PAPER["actions"])
            sim_p, inf_p, fit_p = per_leg(T) * P_legs, probe["per_row"] * P_rows, probe["fit"] * T
            rss_p = base_rss + (probe["extra_rss"] if T > 1 else 0)
            paper_rows[T] = dict(wall=sim_p + inf_p + fit_p, rss=rss_p, kind=f"extrapolated from m1={m1}")
            ext.append([T, P_legs, sim_p, P_rows, inf_p, fit_p, sim_p + inf_p + fit_p, rss_p / common.GIB])
        probe_desc = (
            f"probe classifier: {args.policy}, {probe['classes']} classes"
            + (f", {probe['support_vectors']} support vectors" if probe["support_vectors"] else "")
            + f"; fit {probe['fit']:.2f} s, inference {1e6 * probe['per_row']:.0f} us per row"
        )
        ext_md = (
            f"\n\n**Extrapolated to the paper's scale** (m1 = 1000, m2 = 1, 160 actions; not measured): "
            f"simulation at the seconds per leg measured above for the same horizon (pooled over the "
            "measured horizons otherwise); inference and fit from a "
            f"{probe_desc}; peak RSS = the T = {min(runs)} run's peak (simulation of one chunk) + what the "
            f"probe's inference of one chunk ({args.chunk_size:,} rows, one `predict_torch` call) added to "
            f"its process's RSS ({probe['extra_rss'] / common.GIB:.2f} GiB, only where T > 1).\n\n"
            + common.table(
                [
                    "T",
                    "legs",
                    "simulation [s]",
                    "rows inferred",
                    "inference [s]",
                    "fit [s]",
                    "wall [s]",
                    "peak RSS [GiB]",
                ],
                ext,
            )
        )
        print(ext_md)
    for T, goal, label in ((1, 60.0, "one-step"), (4, 600.0, "four-step")):
        pr = paper_rows.get(T)
        if pr is None:
            measured, st = "not measured", "not measured"
        elif pr["kind"] == "measured":
            measured, st = (
                f"{pr['wall'] / 60:.1f} min",
                common.status(pr["wall"], goal, higher_is_better=False),
            )
        else:
            measured = f"not measured; {pr['kind']}: {pr['wall'] / 60:.1f} min"
            verdict = WOULD[common.status(pr["wall"], goal, higher_is_better=False)]
            st = f"not measured (extrapolated: would {verdict})"
        targets.append([f"paper-scale {label} PSDP wall time", f"<= {goal / 60:.0f} min", measured, st, src])
    if paper_rows:
        worst = max(paper_rows.values(), key=lambda r: r["rss"])
        kinds = {r["kind"] for r in paper_rows.values()}
        rss = f"{worst['rss'] / common.GIB:.2f} GiB (T={max(paper_rows, key=lambda t: paper_rows[t]['rss'])})"
        if kinds == {"measured"}:
            targets.append(
                [
                    "paper-scale PSDP peak RSS",
                    "<= 4 GiB",
                    rss,
                    common.status(worst["rss"] / common.GIB, 4.0, higher_is_better=False),
                    src,
                ]
            )
        else:
            st = common.status(worst["rss"] / common.GIB, 4.0, higher_is_better=False)
            targets.append(
                [
                    "paper-scale PSDP peak RSS",
                    "<= 4 GiB",
                    f"not measured; {worst['kind']}: {rss}",
                    f"not measured (extrapolated: would {WOULD[st]})",
                    src,
                ]
            )
    elif not args.quick:
        targets.append(["paper-scale PSDP peak RSS", "<= 4 GiB", "not measured", "not measured", src])
    if targets:
        print("\n" + "\n".join(" | ".join(t) for t in targets))

    if not args.no_write:
        name = "bench_psdp" if paper else ("bench_psdp_quick" if args.quick else f"bench_psdp_m1_{m1}_a{A}")
        title = "paper scale" if paper else ("--quick" if args.quick else f"m1 = {m1}, {A} actions")
        body = (
            f"## PSDP wall time and memory, {title} (`benchmarks/bench_psdp.py`)\n\n"
            + common.info_block(info)
            + "\n\n`PSDP.train` only (no cross-validation, policy files or TensorBoard: `train/psdp.py` adds "
            f"those), the simulator of `--world {args.world}` (above), SVM policy unless stated, float32 "
            f"simulation, chunk {args.chunk_size:,} legs; one child process per horizon (its own `ru_maxrss`). Phase "
            "seconds are PSDP's own (`StepData.sim_seconds`, `.inference_seconds`, the fit seconds of "
            "`on_step`); *other* is the rest (state sampling, features, labels). Legs include the "
            "hand-controller baseline.\n\n" + md + ext_md
        )
        common.write_section(args.out, name, body)
        if targets and not args.quick:
            common.update_targets(args.out, targets)


if __name__ == "__main__":
    main()
