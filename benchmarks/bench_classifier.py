#!/usr/bin/env python
"""Classifier inference latency (SVM ``predict_torch`` and the MLP) and the latency of one policy
decision (features -> spline action).

    .venv/bin/python benchmarks/bench_classifier.py            # full table, updates docs/performance.md
    .venv/bin/python benchmarks/bench_classifier.py --quick    # seconds (CI)

The SVMs are fitted like PSDP's (RBF, C = 5, gamma = 0.2, unstandardised features) on 1,000 states
drawn from PSDP's proposal (robot-frame range and bearing of the next waypoint, 2 features) with

* ``noisy-160``: labels uniform over the 160 actions. This is the realistic case for the paper's
  ``m2 = 1``: a real one-step PSDP step at ``m1 = 125`` kept 122 of its 125 states as support vectors,
  reproduced only 37 % of its own labels and had 56 distinct labels, so at ``m1 = 1000`` nearly every
  state is a support vector and most of the 160 actions occur;
* ``noisy-20``: labels uniform over 20 actions (a smaller one-vs-one problem: cost grows with the
  number of classes squared).

The MLP is the default ``[128, 128]`` network (trained briefly: its inference cost does not depend on
training). Inference runs in float32, the simulation dtype. Each large-batch measurement runs in a
child process (its own ``ru_maxrss``); the SVM is evaluated ``--rows-per-call`` rows at a time, as
PSDP's rollouts call it on one chunk of legs (``psdp.chunk_size`` = 20,000). The action set and the
spline tracker of the decision are those of ``--world`` (default ``default``: the calibrated ``conf/*/default.yaml``; ``short_range``: the pre-calibration
world of the older tables; docs/calibration.md).
"""

from __future__ import annotations

import json
import sys
import time

import common
import numpy as np
import torch

from torchslam.config import build
from torchslam.config.sim import FilterConfig
from torchslam.controller import SplineTracker
from torchslam.mdp import sample_start_states, waypoint_features
from torchslam.policy import MLPClassifier, Policy, SVMClassifier
from torchslam.world import WorldSettings


def states(n: int, seed: int):
    return sample_start_states(  # no landmark slots: only the pose and the waypoints are needed
        n,
        num_waypoints=1,
        world=WorldSettings(num_landmarks=0),
        pose_cov=build.pose_cov(FilterConfig()),
        generator=torch.Generator().manual_seed(seed),
    )


def make_classifier(kind: str, n_train: int, num_actions: int, epochs: int):
    """``(classifier, fit seconds, description)`` for ``svm-<classes>`` or ``mlp``."""
    st = states(n_train, seed=0)
    X = waypoint_features(st.belief.pose, st.waypoints).numpy()
    rng = np.random.default_rng(0)
    if kind == "mlp":
        y = rng.integers(0, num_actions, n_train)
        clf = MLPClassifier(num_actions, epochs=epochs)
    else:
        classes = int(kind.split("-")[1])
        y = rng.choice(rng.permutation(num_actions)[:classes], n_train)
        clf = SVMClassifier()
    t0 = time.perf_counter()
    clf.fit(X, y)
    fit_s = time.perf_counter() - t0
    if kind == "mlp":
        desc = f"MLP {list(clf.hidden)}, {num_actions} outputs"
    else:
        desc = f"SVM, {len(clf.classes)} classes, {clf.num_support_vectors} support vectors"
    return clf, fit_s, desc


def predict_rows(clf, X: torch.Tensor, rows_per_call: int) -> torch.Tensor:
    if isinstance(clf, SVMClassifier):
        return torch.cat([clf.predict_torch(x) for x in X.split(rows_per_call)])
    return clf.predict_torch(X)


def child(cfg: dict) -> None:
    """Large-batch inference of one classifier in this fresh process."""
    common.set_threads(cfg["threads"])
    clf, _, _ = make_classifier(cfg["kind"], cfg["n_train"], cfg["actions"], cfg["epochs"])
    st = states(cfg["rows"], seed=1)
    X = waypoint_features(st.belief.pose, st.waypoints).float()
    predict_rows(clf, X[:16], cfg["rows_per_call"])  # warm-up (torch tables, dtype casts)
    base = common.current_rss_bytes()
    t0 = time.perf_counter()
    labels = predict_rows(clf, X, cfg["rows_per_call"])
    sec = time.perf_counter() - t0
    assert labels.shape == (cfg["rows"],)
    common.child_result(dict(cfg, seconds=sec, rss_before=base))


def latency(fn, repeats: int) -> float:
    """Median seconds of ``fn()`` over ``repeats`` calls (after one warm-up)."""
    fn()
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def main() -> None:
    p = common.add_world_option(common.parser(__doc__.split("\n")[0]))
    p.add_argument("--child", help=__import__("argparse").SUPPRESS)
    p.add_argument("--rows", type=int, default=160_000, help="states of the large-batch measurement")
    p.add_argument("--rows-per-call", type=int, default=20_000, help="SVM rows per predict_torch call")
    args = p.parse_args()
    if args.child:
        child(json.loads(args.child))
        return
    common.set_threads(args.threads)
    info = common.machine_info(args.threads, args.device, args.world)
    if args.quick:
        n_train, A, kinds, rows, epochs, reps = 64, 8, ["svm-8", "mlp"], 2000, 2, 20
    else:
        n_train, A, kinds, rows, epochs, reps = 1000, 160, ["svm-160", "svm-20", "mlp"], args.rows, 5, 200
    w = common.world(args.world)
    acts = build.actions(w["actions"], A).float()
    tracker = SplineTracker(build.controller_params(w["controller"]))
    one = states(1, seed=2)
    pose1, wps1 = one.belief.pose.float(), one.waypoints.float()

    rows_out, decisions = [], {}
    for kind in kinds:
        clf, fit_s, desc = make_classifier(kind, n_train, A, epochs)
        X1 = waypoint_features(pose1, wps1)
        t_one = latency(lambda clf=clf, X1=X1: clf.predict_torch(X1), reps)
        policy = Policy([clf], acts)
        t_dec = latency(lambda policy=policy: policy.act(1, pose1, wps1), reps)

        def plan(policy=policy):
            return tracker.start(pose1, wps1[:, 0], policy.act(1, pose1, wps1))

        t_plan = latency(plan, reps)
        decisions[kind] = (t_dec, t_plan, desc)
        cfg = dict(
            kind=kind,
            n_train=n_train,
            actions=A,
            epochs=epochs,
            rows=rows,
            rows_per_call=args.rows_per_call,
            threads=args.threads,
        )
        r = common.run_child([sys.argv[0], "--child", json.dumps(cfg)], timeout=1800)
        rows_out.append(
            [
                desc,
                fit_s,
                1e3 * t_one,
                1e3 * t_dec,
                1e3 * t_plan,
                rows,
                r["seconds"],
                1e6 * r["seconds"] / rows,
                r["rss_before"] / common.MIB,
                r["peak_rss_bytes"] / common.MIB,
            ]
        )
        print(f"  {desc}: one state {1e3 * t_one:.3f} ms, {rows} states {r['seconds']:.2f} s", flush=True)
    headers = [
        "classifier",
        "fit [s]",
        "1 state [ms]",
        "1 policy decision [ms]",
        "decision + spline path [ms]",
        "states",
        "batch [s]",
        "per state [us]",
        "RSS before [MiB]",
        "peak RSS [MiB]",
    ]
    md = common.print_table(f"Classifier inference ({A} actions, float32)", headers, rows_out)

    # the target: one policy decision <= 1 ms (the realistic SVM and the MLP)
    svm_kind = "svm-8" if args.quick else "svm-160"
    src = "bench_classifier" + (" (--quick)" if args.quick else "")
    t_svm, t_mlp = decisions[svm_kind][0], decisions["mlp"][0]
    targets = [
        [
            "one policy decision (features -> spline action)",
            "<= 1 ms",
            f"SVM {1e3 * t_svm:.2f} ms ({decisions[svm_kind][2]}); MLP {1e3 * t_mlp:.2f} ms",
            f"SVM {common.status(t_svm, 1e-3, higher_is_better=False)}, "
            f"MLP {common.status(t_mlp, 1e-3, higher_is_better=False)}",
            src,
        ]
    ]
    print("\n" + "\n".join(" | ".join(t) for t in targets))
    if not args.no_write:
        body = (
            "## Classifier inference (`benchmarks/bench_classifier.py`)\n\n"
            + common.info_block(info)
            + f"\n\nClassifiers fitted as PSDP fits them (SVM: RBF, C = 5, gamma = 0.2, unstandardised; MLP: "
            f"`[128, 128]`) on {n_train:,} states from PSDP's proposal (range and bearing of the next "
            "waypoint), inference in float32. Labels: `noisy-160` uniform over the 160 actions "
            "(realistic for `m2 = 1`: a real PSDP "
            "step at `m1 = 125` kept 122 of 125 states as support vectors, reproduced 37 % of its own "
            "labels, 56 distinct), `noisy-20` over 20 actions. *1 state*: `predict_torch` on one feature "
            "row; *1 policy decision*: `Policy.act` (features from the pose and waypoints, classifier, "
            "action lookup); *+ spline path*: also `SplineTracker.start` (the sampled spline the leg "
            f"follows). Medians over {reps} calls. The batch column runs in a child process; the SVM is "
            f"called {args.rows_per_call:,} rows at a time (what one PSDP chunk asks for).\n\n" + md
        )
        common.write_section(args.out, "bench_classifier", body)
        common.update_targets(args.out, targets)


if __name__ == "__main__":
    main()
