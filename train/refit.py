"""Re-fit a PSDP run's classifiers from its saved step data and compare labellings and classifiers.

    python train/refit.py logs/psdp/<run> --labels argmax smoothed --classifiers svm svm_std mlp_soft

Reads ``policy/data_<t>.npz`` (each checked against its SHA-256 in the manifest; written by ``train/psdp.py`` with ``psdp.save_data=true``) and, for
every (step, labelling, classifier), runs K-fold cross-validation on the step's own training states:
labels are derived from the training folds only, and the held-out states score the fitted classifier
by their *raw* rollout values. Prints a table (markdown) and optionally writes it as JSON. No simulation
and no test trials are involved, so it is a fair way to choose training settings.

Caveat: the data of step ``t < T`` was valued with the run's own ``pi_{t+1..T}``; re-fitting step ``t``
under other settings does not revalue it (run ``train/psdp.py`` again for that).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from torchslam.labels import BANDWIDTH_GRID, make_labels, smoothed_values
from torchslam.policy import MLPClassifier, SVMClassifier
from torchslam.policy.io import PolicyFileError
from torchslam.psdp import cross_validate
from torchslam.runs import step_data

CLASSIFIERS = {
    "svm": lambda A, g: SVMClassifier(C=5.0, gamma=0.2),  # the paper's
    "svm_std": lambda A, g: SVMClassifier(C=5.0, gamma=g, standardize=True),
    "mlp": lambda A, g: MLPClassifier(A, hidden=(128, 128), epochs=100, seed=0),
    "mlp_soft": lambda A, g: MLPClassifier(A, hidden=(128, 128), epochs=100, soft_labels=True, seed=0),
}


def win_bound(X, values, hand, grid=BANDWIDTH_GRID) -> list[dict]:
    """How often a policy of the features alone can beat the hand controller on these states.

    Smooths the win indicator ``[V(s, a) > V_hand(s)]`` over neighbouring states instead of the value
    and reports, per bandwidth, the leave-one-out fraction of states where the chosen action beats the
    hand controller, next to the per-draw oracle ``max_a V(s, a) > V_hand(s)`` (which sees the draw).
    """
    n = len(X)
    wins = (values > hand[:, None]).astype(np.float64)
    rows = []
    for h in grid:
        y = smoothed_values(X, wins, h, leave_one_out=True).argmax(1)
        rows.append({"bandwidth": h, "loo_win_fraction": float(wins[np.arange(n), y].mean())})
    oracle = float((values.max(1) > hand).mean())
    return [dict(r, oracle_win_fraction=oracle) for r in rows]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path, help="a train/psdp.py run directory")
    ap.add_argument("--steps", type=int, nargs="*", help="steps t to study (default: all saved)")
    ap.add_argument("--labels", nargs="+", default=["argmax", "smoothed"], choices=["argmax", "smoothed"])
    ap.add_argument("--bandwidth", type=float, default=0.0, help="smoothed labels: h (0 = leave-one-out)")
    ap.add_argument("--classifiers", nargs="+", default=["svm", "svm_std"], choices=sorted(CLASSIFIERS))
    ap.add_argument("--gamma", type=float, nargs="+", default=[0.2], help="gamma(s) of svm_std")
    ap.add_argument("--folds", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, help="also write the rows here")
    ap.add_argument("--win-bound", action="store_true", help="also print the win-indicator bound (win_bound)")
    args = ap.parse_args(argv)

    if args.folds < 2:
        print(f"error: --folds: must be >= 2, got {args.folds}", file=sys.stderr)
        return 2
    try:
        data = step_data(args.run)  # every data file verified against its checksum in the manifest
    except PolicyFileError as e:
        print(f"error: run: {e}", file=sys.stderr)
        return 2
    if not data:
        print(f"error: run: no finished step in {args.run}", file=sys.stderr)
        return 2
    rows = []
    for t, d in data.items():
        if args.steps and t not in args.steps:
            continue
        X, values, hand = d["features"], d["values"], d["hand_values"]
        n, A = values.shape
        base = {
            "t": t,
            "states": n,
            "value_best_mean": float(values.max(1).mean()),
            "value_hand_mean": float(hand.mean()),
        }
        for labels in args.labels:
            y, h = make_labels(X, values, labels, args.bandwidth)
            for name in args.classifiers:
                for g in args.gamma if name == "svm_std" else [None]:
                    t0 = time.perf_counter()
                    res = cross_validate(
                        lambda t, name=name, A=A, g=g: CLASSIFIERS[name](A, g),
                        t,
                        X,
                        values,
                        hand,
                        folds=args.folds,
                        seed=args.seed,
                        labels=labels,
                        bandwidth=args.bandwidth,
                    )
                    cv = {
                        "cv_value_policy_mean": res["value_policy_mean"],
                        "cv_policy_beats_hand_fraction": res["policy_beats_hand_fraction"],
                        "cv_distinct_predictions": res["distinct_predictions"],
                    }
                    rows.append(
                        {
                            **base,
                            "labels": labels,
                            "bandwidth": h,
                            "distinct_labels": int(len(np.unique(y))),
                            "value_label_mean": float(values[np.arange(n), y].mean()),
                            "classifier": name if g is None else f"{name} (gamma={g:g})",
                            **cv,
                            "seconds": time.perf_counter() - t0,
                        }
                    )
                    print(f"t={t} {labels} {rows[-1]['classifier']}: {cv}", file=sys.stderr)
    cols = [
        "t",
        "labels",
        "bandwidth",
        "distinct_labels",
        "value_label_mean",
        "classifier",
        "cv_value_policy_mean",
        "cv_policy_beats_hand_fraction",
        "cv_distinct_predictions",
        "value_best_mean",
        "value_hand_mean",
    ]
    fmt = lambda v: "-" if v is None else (f"{v:.4g}" if isinstance(v, float) else str(v))  # noqa: E731
    print(f"{args.folds}-fold cross-validation on the saved training states of {args.run}")
    print("| " + " | ".join(cols) + " |")
    print("| " + " | ".join("---" for _ in cols) + " |")
    for r in rows:
        print("| " + " | ".join(fmt(r[c]) for c in cols) + " |")
    if args.win_bound:
        print("\nwin-indicator bound: leave-one-out fraction of states where the action chosen from the")
        print("smoothed win indicator beats the hand controller (oracle: the best action of each draw)")
        print("| t | bandwidth | loo_win_fraction | oracle_win_fraction |")
        print("| --- | --- | --- | --- |")
        for t, d in data.items():
            if args.steps and t not in args.steps:
                continue
            for r in win_bound(d["features"], d["values"], d["hand_values"]):
                print(
                    f"| {t} | {r['bandwidth']:g} | {r['loo_win_fraction']:.3f} | {r['oracle_win_fraction']:.3f} |"
                )
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
