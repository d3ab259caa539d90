"""Re-fit a PSDP run's classifiers from its saved step data and compare labellings and classifiers.

    python train/refit.py run=logs/psdp/<run> labels=[argmax,smoothed] classifiers=[svm,svm_std,mlp_soft]
    python train/refit.py run=logs/psdp/<run> classifiers=[svm] labels=[argmax] win_bound=true

Reads ``policy/data_<t>.npz`` (each checked against its SHA-256 in the manifest; written by ``train/psdp.py`` with ``psdp.save_data=true``) and, for
every (step, labelling, classifier), runs K-fold cross-validation on the step's own training states:
labels are derived from the training folds only, and the held-out states score the fitted classifier
by their *raw* rollout values. Logs a table (markdown) and writes the rows as ``refit.json`` to the Hydra
run directory (``logs/refit/<date>_<time>``). No simulation and no test trials are involved, so it is a
fair way to choose training settings.

Caveat: the data of step ``t < T`` was valued with the run's own ``pi_{t+1..T}``; re-fitting step ``t``
under other settings does not revalue it (run ``train/psdp.py`` again for that).
"""

from __future__ import annotations

import logging
import sys
import time
from pathlib import Path

import hydra
import numpy as np
from hydra.core.hydra_config import HydraConfig
from hydra.utils import to_absolute_path
from omegaconf import DictConfig, OmegaConf

from torchslam.config import build, cli, tools
from torchslam.labels import BANDWIDTH_GRID, make_labels, smoothed_values
from torchslam.policy import MLPClassifier, SVMClassifier
from torchslam.policy.io import PolicyFileError, atomic_write_json
from torchslam.psdp import cross_validate
from torchslam.runs import step_data

log = logging.getLogger("refit")
tools.register()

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


COLUMNS = (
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
)


def refit(cfg: DictConfig) -> dict:
    """Cross-validate every (step, labelling, classifier) of ``cfg``; ``{"rows": [...], "win_bound": [...]}``."""
    c = OmegaConf.to_object(cfg)
    if c.folds < 2:
        raise build.ConfigError(f"folds: must be >= 2, got {c.folds}")
    for key, values, allowed in (
        ("labels", c.labels, ("argmax", "smoothed")),
        ("classifiers", c.classifiers, CLASSIFIERS),
    ):
        bad = [v for v in values if v not in allowed]
        if bad or not values:
            raise build.ConfigError(f"{key}: must be a non-empty list of {', '.join(allowed)}, got {values}")
    try:
        data = step_data(to_absolute_path(c.run))  # every data file verified against its checksum
    except PolicyFileError as e:
        raise build.ConfigError(f"run: {e}") from None
    steps = {t: d for t, d in data.items() if not c.steps or t in c.steps}
    if not steps:
        raise build.ConfigError(f"run: no finished step {c.steps or ''} in {c.run}")
    rows, bound = [], []
    for t, d in steps.items():
        X, values, hand = d["features"], d["values"], d["hand_values"]
        n, A = values.shape
        base = {
            "t": t,
            "states": n,
            "value_best_mean": float(values.max(1).mean()),
            "value_hand_mean": float(hand.mean()),
        }
        for labels in c.labels:
            y, h = make_labels(X, values, labels, c.bandwidth)
            for name in c.classifiers:
                for g in c.gamma if name == "svm_std" else [None]:
                    t0 = time.perf_counter()
                    res = cross_validate(
                        lambda t, name=name, A=A, g=g: CLASSIFIERS[name](A, g),
                        t,
                        X,
                        values,
                        hand,
                        folds=c.folds,
                        seed=c.seed,
                        labels=labels,
                        bandwidth=c.bandwidth,
                    )
                    rows.append(
                        {
                            **base,
                            "labels": labels,
                            "bandwidth": h,
                            "distinct_labels": int(len(np.unique(y))),
                            "value_label_mean": float(values[np.arange(n), y].mean()),
                            "classifier": name if g is None else f"{name} (gamma={g:g})",
                            "cv_value_policy_mean": res["value_policy_mean"],
                            "cv_policy_beats_hand_fraction": res["policy_beats_hand_fraction"],
                            "cv_distinct_predictions": res["distinct_predictions"],
                            "seconds": time.perf_counter() - t0,
                        }
                    )
        if c.win_bound:
            bound += [dict(r, t=t) for r in win_bound(X, values, hand)]
    return {"rows": rows, "win_bound": bound, "folds": c.folds, "run": c.run}


def table(out: dict) -> str:
    """The rows (and the win-indicator bound) as Markdown."""
    fmt = lambda v: "-" if v is None else (f"{v:.4g}" if isinstance(v, float) else str(v))  # noqa: E731
    lines = [f"{out['folds']}-fold cross-validation on the saved training states of {out['run']}"]
    lines += ["| " + " | ".join(COLUMNS) + " |", "| " + " | ".join("---" for _ in COLUMNS) + " |"]
    lines += ["| " + " | ".join(fmt(r[k]) for k in COLUMNS) + " |" for r in out["rows"]]
    if out["win_bound"]:
        lines += [
            "",
            "win-indicator bound: leave-one-out fraction of states where the action chosen from the",
            "smoothed win indicator beats the hand controller (oracle: the best action of each draw)",
            "| t | bandwidth | loo_win_fraction | oracle_win_fraction |",
            "| --- | --- | --- | --- |",
        ]
        lines += [
            f"| {r['t']} | {r['bandwidth']:g} | {r['loo_win_fraction']:.3f} | {r['oracle_win_fraction']:.3f} |"
            for r in out["win_bound"]
        ]
    return "\n".join(lines)


@hydra.main(version_base="1.3", config_path="../conf", config_name="refit")
def main(cfg: DictConfig) -> None:
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    with cli.one_line_errors(run_dir):
        out = refit(cfg)
    atomic_write_json(run_dir / "refit.json", out)
    print(table(out))
    log.info("wrote %s", run_dir / "refit.json")


if __name__ == "__main__":
    cli.refuse_bad_choices(sys.argv[1:], Path(__file__).resolve().parents[1] / "conf", "refit")
    main()
