"""Leave-one-log-out over MRCLAM logs: the protocol, merging and reusing runs, the result tables.

The library side of ``train/replay_lolo.py`` (protocol and results: ``docs/replay.md``). For every fold
the odometry model is fitted on the fold's training logs (:mod:`torchslam.datasets.mrclam_odometry`; with
``fit_range`` the camera's range distortion too, :mod:`torchslam.datasets.mrclam_sensor`) and stage 1 and
2 of the noise search run (:mod:`torchslam.replay.tuning`); then the defaults (the fold trained on all
logs, rounded) and their neighbourhood are scored (:func:`run`). :func:`merge_runs` chooses among
finished runs without replaying; :func:`reused_stage1` takes stage 1 of finished runs; :func:`run_nested`
is the nested protocol of :mod:`torchslam.replay.nested` (with or without its inner leave-one-log-out). :func:`protocol` runs the one a config asks for
and writes its files:

    results.json    every fold's odometry model, choice and scores, the defaults
    scores.npz      every candidate on every log, per fold: ``scores (folds, N, K, M)``, ``metrics``
    lolo.md         the tables of docs/replay.md (:func:`tables`) and the defaults as ``train/replay.py``
                    overrides (the ``dataset.*`` keys of conf/dataset/mrclam.yaml, ``gate_prob``)
    nested.md       ``protocol="nested"`` or ``"nested_inner"``: :func:`torchslam.replay.nested.nested_tables`
                    (no scores.npz)

Settings come as one object ``c`` with the attributes of ``conf/replay_lolo.yaml``
(:class:`torchslam.config.replay.ReplayLoloConfig`); paths in it are resolved against the working
directory. A value that cannot run is a ``ValueError`` naming its key.

Example:
    >>> replay_config({"motion.sigma_trans": 0.1, "motion.sigma_theta": 0.2, "motion.floor_trans": 1e-3,
    ...     "motion.floor_theta": 1e-3, "sensor.sigma_range": 0.2, "sensor.sigma_bearing": 0.05,
    ...     "max_period": 0.1, "gate_prob": None, "heading_bias": False, "heading_bias.initial_std": 1e-3,
    ...     "heading_bias.walk": 1e-5}, {"odometry_delay": 0.1})["dataset.heading_bias.initial_std"] is None
    True
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from ..datasets import SlamLog, load_mrclam
from ..datasets.mrclam_odometry import OdometryFit, fit_odometry_model
from ..datasets.mrclam_sensor import RangeFit, fit_range_model
from ..ekf import ERRORS, RETRACTIONS
from .nested import (
    GROUP_SETS,
    TIE_BREAKS,
    Fit,
    nested_inner_leave_one_log_out,
    nested_leave_one_log_out,
    nested_tables,
)
from .tuning import (
    METRICS,
    RULES,
    SEARCH_SPACE,
    leave_one_log_out,
    objective,
    perturb,
    rank_keys,
    round_candidate,
    sample_candidates,
    score_candidates,
    select,
)

__all__ = [
    "DEFAULTS_KEYS",
    "PROTOCOLS",
    "check",
    "log_name",
    "merge_runs",
    "protocol",
    "replay_config",
    "reused_stage1",
    "rounding_costs_little",
    "run",
    "run_nested",
    "tables",
]

PROTOCOLS = ("search", "nested", "nested_inner")
# the keys of run()'s result that describe the defaults (a merge takes them from one run)
DEFAULTS_KEYS = (
    "defaults",
    "defaults_odometry",
    "defaults_range_model",
    "defaults_config",
    "defaults_digits",
    "defaults_scores",
    "check_scores",
)


def log_name(path: str, robot: str) -> str:
    return f"{Path(path).name} {robot}"


def _row(name: str, s: np.ndarray) -> str:
    return f"| {name} | " + " | ".join(f"{v:.3f}" for v in (s[0], s[1], max(s[0], s[1]), s[2])) + " |"


ODOMETRY_ROWS = (  # (label, key of OdometryFit.load_kwargs(), index or None)
    ("odometry_delay [s]", "odometry_delay", None),
    ("odometry_scale (v)", "odometry_scale", 0),
    ("odometry_scale (omega)", "odometry_scale", 1),
    ("odometry_turn_slowdown [m/rad]", "odometry_turn_slowdown", None),
    ("odometry_drift [rad/m]", "odometry_drift", None),
)
RANGE_ROWS = (("range_offset", "range_offset"), ("range_bearing_sq [1/rad^2]", "range_bearing_sq"))
# the logged ranges (a run with fit_range=false): train/replay.py's keys spelled out
RANGE_OFF = {"range_offset": 0.0, "range_bearing_sq": 0.0}


def tables(res: dict[str, Any], names: list[str]) -> str:
    """The Markdown tables of docs/replay.md from :func:`run`'s result."""
    out = ["Leave-one-log-out (settings chosen on the other logs, scored on the held-out one):", ""]
    targets = res.get("rule", "worst") == "targets"
    extra = " training logs >= 0.3 m | median on the training logs [m] |" if targets else ""
    out.append(
        "| held-out log | pose RMSE [m] | landmark RMSE [m] | max [m] | pose NEES | "
        "objective on the training logs [m] |" + extra
    )
    out.append("| --- | --- | --- | --- | --- | --- |" + " --- | --- |" * targets)
    for f in res["folds"][:-1]:
        s = np.asarray(f["held_out_scores"])
        row = _row(names[f["held_out"]], s) + f" {f['train_objective']:.3f} |"
        if targets:
            row += f" {f['train_keys'][0]:.0f} | {f['train_keys'][1]:.3f} |"
        out.append(row)
    out += [
        "",
        "Settings chosen by each fold (the held-out log in the column head; the odometry model, and with",
        "fit_range the range distortion, fitted on the fold's training logs, the noise searched):",
        "",
    ]
    heads = [names[f["held_out"]] for f in res["folds"][:-1]] + ["all logs", "defaults (rounded)"]
    out.append("| setting | " + " | ".join(heads) + " |")
    out.append("| --- |" + " --- |" * len(heads))
    odo = [f["odometry"] for f in res["folds"]] + [res["defaults_odometry"]]
    for label, key, idx in ODOMETRY_ROWS:
        vals = [o[key] if idx is None else o[key][idx] for o in odo]
        out.append(f"| `{label}` | " + " | ".join(f"{v:.3g}" for v in vals) + " |")
    rng = [f.get("range_model") for f in res["folds"]] + [res.get("defaults_range_model")]
    for label, key in RANGE_ROWS:
        out.append(f"| `{label}` | " + " | ".join("-" if r is None else f"{r[key]:.3g}" for r in rng) + " |")
    chosen = [f["candidate"] for f in res["folds"]] + [res["defaults"]]
    out.append("| `error` | " + " | ".join(c.get("error", "additive") for c in chosen) + " |")
    out.append("| `retraction` | " + " | ".join(c.get("retraction", "additive") for c in chosen) + " |")
    for key in SEARCH_SPACE:
        out.append(f"| `{key}` | " + " | ".join(_fmt(_shown(c, key)) for c in chosen) + " |")
    out += ["", "The defaults on every log:", ""]
    out.append("| log | pose RMSE [m] | landmark RMSE [m] | max [m] | pose NEES |")
    out.append("| --- | --- | --- | --- | --- |")
    for i, name in enumerate(names):
        out.append(_row(name, np.asarray(res["defaults_scores"][i])))
    chk = np.asarray(res["check_scores"])
    out += [
        "",
        f"Neighbourhood of the defaults ({chk.shape[0]} perturbations of the searched values, x/÷ up to "
        "1.2, the choices kept): the largest max(pose, landmark) RMSE over the logs ranges "
        f"{objective(chk, range(len(names))).min():.3f}-{objective(chk, range(len(names))).max():.3f} m "
        f"(median {np.median(objective(chk, range(len(names)))):.3f}).",
        "",
        "The defaults as `train/replay.py` overrides (conf/dataset/mrclam.yaml; gate_prob: conf/replay.yaml):",
        "",
        "    " + " ".join(f"{k}={_override(v)}" for k, v in res["defaults_config"].items()),
    ]
    return "\n".join(out) + "\n"


def _shown(c: dict[str, Any], key: str) -> Any:
    """The value of ``key`` as the tables show it: the bias's two values only where it is on."""
    if key.startswith("heading_bias.") and not c.get("heading_bias"):
        return "-"
    return c[key]


def _fmt(v: Any) -> str:
    if isinstance(v, str):
        return v
    if isinstance(v, bool):
        return "on" if v else "off"
    return "off" if v is None else f"{v:g}" if v > 0.99 else f"{v:.3g}"  # gate 0.99999 is not "1"


def _override(v: Any) -> str:
    return (
        "null"
        if v is None
        else v
        if isinstance(v, str)
        else "[" + ",".join(f"{x:g}" for x in v) + "]"
        if isinstance(v, list)
        else f"{v:g}"
    )


def replay_config(
    candidate: dict[str, Any], odometry: dict[str, Any], range_model: dict[str, Any] | None = None
) -> dict[str, Any]:
    """A candidate, an odometry model and a range distortion (``None``: the logged ranges) as the keys of
    ``train/replay.py``'s config: ``dataset.*`` (conf/dataset/mrclam.yaml; ``dataset.heading_bias.initial_std``
    null: no bias state) and the top-level ``gate_prob`` (conf/replay.yaml)."""
    cfg = {f"dataset.{k}": v for k, v in {**odometry, **(range_model or RANGE_OFF)}.items()}
    for key in SEARCH_SPACE:
        if key.startswith(("motion.", "sensor.")) or key == "max_period":
            cfg[f"dataset.{key}"] = candidate[key]
    on = bool(candidate.get("heading_bias"))
    cfg["dataset.heading_bias.initial_std"] = candidate["heading_bias.initial_std"] if on else None
    cfg["dataset.heading_bias.walk"] = candidate["heading_bias.walk"] if on else 0.0
    cfg["dataset.init_noise_scale"] = candidate.get("init_noise_scale", 1.0)
    cfg["dataset.error"] = candidate.get("error", "additive")
    cfg["dataset.retraction"] = candidate.get("retraction", "additive")
    cfg["gate_prob"] = candidate["gate_prob"]
    return cfg


def merge_runs(runs: list[dict[str, Any]], sources: list[str]) -> dict[str, Any]:
    """One search from several finished ones over disjoint parts of a space (e.g. the additive and the
    invariant error), by the selection rule applied to the runs' choices: for each fold the choice
    with the smallest objective on that fold's training logs, ties broken by the smaller mean score over
    them and then by the earlier run; the defaults and their checks are those of the run chosen for the
    fold "all". ``runs``: :func:`run`'s results (``results.json``), same logs and folds; ``sources``:
    their names, recorded as ``source`` in each fold."""
    logs = [(r["path"], r["robot"]) for r in runs[0]["logs"]]
    for name, r in zip(sources, runs):
        if [(x["path"], x["robot"]) for x in r["logs"]] != logs:
            raise ValueError(f"merge: {name} was run on other logs than {sources[0]}")
        if [f["held_out"] for f in r["folds"]] != [f["held_out"] for f in runs[0]["folds"]]:
            raise ValueError(f"merge: {name} has other folds than {sources[0]}")
    folds, picks = [], []
    for f, held in enumerate(f["held_out"] for f in runs[0]["folds"]):
        train = [i for i in range(len(logs)) if i != held]
        n = select(np.array([r["folds"][f]["scores"] for r in runs], dtype=float), train)
        picks.append(n)
        folds.append({**runs[n]["folds"][f], "source": sources[n]})
    best = runs[picks[-1]]
    defaults = {k: best.get(k) for k in DEFAULTS_KEYS}  # a run without fit_range has no range model
    defaults["defaults_config"] = dict(best["defaults_config"])
    for k, v in RANGE_OFF.items():
        defaults["defaults_config"].setdefault(f"dataset.{k}", v)
    return {
        "logs": runs[0]["logs"],
        "metrics": runs[0]["metrics"],
        "merged_from": list(sources),
        "folds": folds,
        **defaults,
        "num_candidates": sum(r["num_candidates"] for r in runs),
    }


def rounding_costs_little(scores: np.ndarray, keys: list[float], rule: str) -> bool:
    """Whether the rounded defaults' ``scores (K, M)`` on every log are within what rounding may cost
    against the unrounded choice's :func:`rank_keys` ``keys``: rule ``"worst"``, the worst log no more
    than 0.01 m higher; ``"targets"``, no more logs missing the target and the median no
    more than 0.01 m higher."""
    got = [float(k[0]) for k in rank_keys(scores[None], range(scores.shape[0]), rule)]
    if rule == "worst":
        return got[0] <= keys[0] + 0.01
    return got[0] <= keys[0] and got[1] <= keys[1] + 0.01


def reused_stage1(
    runs: list[str], paths: list[tuple[str, str]], fit_range: bool = False
) -> tuple[list[dict[str, Any]], list[np.ndarray], dict[tuple[int, ...], dict[str, Any]]]:
    """Stage 1 of earlier runs of ``train/replay_lolo.py`` (their directories), in order: their candidates (from each
    run's own ``stage1``, ``seed`` and ``error``, ``.hydra/config.yaml``), their stored stage-1 scores per
    fold (``scores.npz``) and, per fold's training logs, each run's odometry model and range distortion
    (``results.json``), which this run's fits must equal. A run on other logs, or with another
    ``fit_range``, is refused."""
    from omegaconf import OmegaConf

    candidates, scores, odometry = [], [], {}
    for run_dir in runs:
        d = Path(run_dir).resolve()
        files = [d / ".hydra" / "config.yaml", d / "results.json", d / "scores.npz"]
        for file in files:
            if not file.is_file():
                raise ValueError(f"reuse: no {file.relative_to(d)} in {d}")
        cfg = OmegaConf.load(files[0])
        res = json.loads(files[1].read_text())
        if [(r["path"], r["robot"]) for r in res["logs"]] != paths:
            raise ValueError(f"reuse: {d} was run on other logs")
        n = int(cfg.stage1)
        if bool(cfg.get("fit_range", False)) != fit_range:  # absent in older runs: the logged ranges
            raise ValueError(
                f"reuse: {d} was run with fit_range={bool(cfg.get('fit_range', False))}, this run has "
                f"fit_range={fit_range}: its scores are of other readings"
            )
        error = str(cfg.get("error", "additive"))  # absent in older runs: the additive EKF
        retraction = str(cfg.get("retraction", "additive"))
        filt = {"error": error, "retraction": retraction}
        candidates += [{**x, **filt} for x in sample_candidates(n, int(cfg.seed))]
        scores.append(np.load(files[2])["scores"][:, :n])
        for f in res["folds"]:
            train = tuple(i for i in range(len(paths)) if i != f["held_out"])
            odometry.setdefault(train, {})[str(d)] = {**f["odometry"], **(f.get("range_model") or {})}
    return candidates, list(np.concatenate(scores, axis=1)), odometry


def _rounded(fit: OdometryFit | RangeFit, digits: int = 3) -> dict[str, Any]:
    """The fit's ``load_mrclam`` keyword arguments, each value rounded to ``digits`` significant digits."""
    r = lambda v: float(f"{v:.{digits}g}")  # noqa: E731
    kw = fit.load_kwargs()
    return {k: [r(x) for x in v] if isinstance(v, list) else r(v) for k, v in kw.items()}


def _paths(c: Any) -> list[tuple[str, str]]:
    """``(absolute log directory, robot)`` of every log of ``c.logs``; at least two."""
    paths = [(str(Path(r.path).resolve()), r.robot) for r in c.logs]
    if len(paths) < 2:
        raise ValueError(f"logs: leave-one-log-out needs at least 2 logs, got {len(paths)}")
    return paths


def check(c: Any) -> None:
    """One-line errors for the keys no library function owns: ``protocol``, ``tie_break``, ``groups``, and (a search that replays)
    ``error``, ``retraction``, ``rule``."""
    if c.protocol not in PROTOCOLS:
        raise ValueError(f"protocol: expected one of {', '.join(PROTOCOLS)}, got {c.protocol!r}")
    for key, levels in (("tie_break", TIE_BREAKS), ("groups", tuple(GROUP_SETS))):  # the first: the default
        v = getattr(c, key, levels[0])
        if v not in levels or (v != levels[0] and c.protocol != "nested_inner"):
            raise ValueError(
                f"{key}: expected one of {', '.join(levels)} ({levels[1]} with protocol=nested_inner), got {v!r}"
            )
    if c.protocol != "search" or c.merge:
        return
    if c.error not in ERRORS:
        raise ValueError(f"error: expected one of {', '.join(ERRORS)}, got {c.error!r}")
    if c.retraction not in RETRACTIONS or (c.retraction != "additive" and c.error != "invariant"):
        raise ValueError(
            f"retraction: expected one of {', '.join(RETRACTIONS)} (exponential with error=invariant), "
            f"got {c.retraction!r}"
        )
    if c.rule not in RULES:
        raise ValueError(f"rule: expected one of {', '.join(RULES)}, got {c.rule!r}")


def run(c: Any, progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """The protocol; returns the result dict written to ``results.json``."""
    paths = _paths(c)

    @cache
    def load(i: int, max_period: float, odometry: tuple) -> SlamLog:
        return load_mrclam(
            paths[i][0],
            paths[i][1],
            max_period=max_period,
            initial_pose_std=list(c.initial_pose_std),
            unknown_barcode=c.unknown_barcode,
            **dict((k, list(v) if isinstance(v, tuple) else v) for k, v in odometry),
        )

    def frozen(kw: dict[str, Any]) -> tuple:
        return tuple((k, tuple(v) if isinstance(v, list) else v) for k, v in kw.items())

    fits: dict[tuple[int, ...], OdometryFit] = {}
    range_fits: dict[tuple[int, ...], RangeFit] = {}
    load_kwargs: dict[tuple[int, ...], dict[str, Any]] = {}  # per fold: the fits as load_mrclam's kwargs

    def loader(train: tuple[int, ...]):
        """The odometry model fitted on the fold's training logs only (with ``fit_range`` the range
        distortion too): nothing of the held-out log enters its own conversion."""
        fits[train] = fit_odometry_model([paths[i] for i in train])
        kwargs = load_kwargs[train] = fits[train].load_kwargs()
        if c.fit_range:
            range_fits[train] = fit_range_model([paths[i] for i in train])
            kwargs.update(range_fits[train].load_kwargs())
        if progress is not None:
            progress(f"odometry (and range) model fitted on logs {list(train)}: {kwargs}")
        odometry = frozen(kwargs)
        return lambda i, max_period: load(i, max_period, odometry)

    K = len(paths)
    for i in range(K):  # refuse a malformed log before the search starts
        load(i, SEARCH_SPACE["max_period"][1][0], ())
    if c.reuse:  # stage 1 is the earlier runs' stage 1, their scores reused
        stage1, stage1_scores, odometry_of = reused_stage1(c.reuse, paths, c.fit_range)

        def checked(train: tuple[int, ...]):
            fold_loader = loader(train)
            for name, odo in odometry_of[train].items():
                if odo != load_kwargs[train]:
                    raise ValueError(
                        f"reuse: {name} fitted another odometry or range model on logs {list(train)}"
                    )
            return fold_loader

    else:
        filt = {"error": c.error, "retraction": c.retraction}
        stage1 = [{**cand, **filt} for cand in sample_candidates(c.stage1, c.seed)]
        stage1_scores, checked = None, loader
    lolo = leave_one_log_out(
        stage1,
        checked,
        K,
        neighbours=c.neighbours,
        seed=c.seed + 1,
        chunk=c.chunk,
        workers=c.workers,
        progress=progress,
        rule=c.rule,
        stage1_scores=stage1_scores,
    )
    folds = []
    for f in lolo["folds"]:
        n, scores, train = f["choice"], f["scores"], f["train"]
        folds.append(
            {
                "held_out": f["held_out"],
                "odometry": fits[tuple(train)].load_kwargs(),
                "odometry_fit": dataclasses.asdict(fits[tuple(train)]),
                "range_model": range_fits[tuple(train)].load_kwargs() if c.fit_range else None,
                "range_fit": dataclasses.asdict(range_fits[tuple(train)]) if c.fit_range else None,
                "candidate": f["candidates"][n],
                "index": n,
                "stage1_index": f["stage1"],
                "train_objective": float(objective(scores[n : n + 1], train)[0]),
                "train_keys": [float(k[0]) for k in rank_keys(scores[n : n + 1], train, c.rule)],
                "held_out_scores": None if f["held_out"] is None else scores[n, f["held_out"]].tolist(),
                "scores": scores[n].tolist(),
            }
        )
    # the defaults: the fold "all", noise rounded to 2 significant digits (3 where 2 cost more than
    # 0.01 m), the odometry model (and the range distortion) to 3
    everything = range(K)
    odometry = _rounded(fits[tuple(everything)])
    range_model = _rounded(range_fits[tuple(everything)]) if c.fit_range else None
    load_kw = frozen({**odometry, **(range_model or {})})
    load_defaults = lambda i, max_period: load(i, max_period, load_kw)  # noqa: E731
    for digits in (2, 3):
        defaults = round_candidate(folds[-1]["candidate"], digits)
        d_scores = score_candidates([defaults], load_defaults, K)[0]
        if rounding_costs_little(d_scores, folds[-1]["train_keys"], c.rule):
            break
    check = perturb(defaults, c.check, c.seed + 1000, factor=1.2, shift=0.01)
    check_scores = score_candidates(
        check, load_defaults, K, chunk=c.chunk, workers=c.workers, progress=progress
    )
    return {
        "logs": [{"path": p, "robot": r} for p, r in paths],
        "metrics": list(METRICS),
        "rule": c.rule,
        "reused": list(c.reuse),
        "search_space": {k: [kind, list(spec)] for k, (kind, spec) in SEARCH_SPACE.items()},
        "folds": folds,
        "defaults": defaults,
        "defaults_odometry": odometry,
        "defaults_range_model": range_model,
        "defaults_config": replay_config(defaults, odometry, range_model),
        "defaults_digits": digits,
        "defaults_scores": d_scores.tolist(),
        "check_scores": check_scores.tolist(),
        "num_candidates": sum(len(f["candidates"]) for f in lolo["folds"]),
        "scores": np.stack([f["scores"] for f in lolo["folds"]]),
    }


def run_nested(
    c: Any, progress: Callable[[str], None] | None = None, out_dir: Path | None = None
) -> dict[str, Any]:
    """The nested protocol (torchslam.replay.nested; ``c.protocol == "nested_inner"``: with the inner
    leave-one-log-out): each fold's fits on its training logs only; after each fold the folds so far go to
    ``out_dir/results.partial.json``."""
    paths = _paths(c)

    def fit(train: tuple[int, ...]) -> Fit:
        logs = [paths[i] for i in train]
        return Fit(fit_odometry_model(logs).load_kwargs(), fit_range_model(logs).load_kwargs())

    def load(i: int, kwargs: dict[str, Any]) -> SlamLog:
        return load_mrclam(
            *paths[i],
            max_period=SEARCH_SPACE["max_period"][1][0],
            initial_pose_std=list(c.initial_pose_std),
            unknown_barcode=c.unknown_barcode,
            **kwargs,
        )

    head = {"protocol": c.protocol, "logs": [{"path": p, "robot": r} for p, r in paths]}

    def save(partial: dict[str, Any]) -> None:  # the folds so far, in case the run is stopped
        if out_dir is not None:
            (out_dir / "results.partial.json").write_text(json.dumps({**head, **partial}, indent=2) + "\n")

    if c.protocol == "nested_inner":
        res = nested_inner_leave_one_log_out(
            len(paths),
            fit,
            load,
            progress=progress,
            on_fold=save,
            tie_break=c.tie_break,
            groups=GROUP_SETS[c.groups],
        )
    else:
        res = nested_leave_one_log_out(len(paths), fit, load, progress=progress, on_fold=save)
    return {**head, **res}


def protocol(
    c: Any, out_dir: Path, progress: Callable[[str], None] | None = None
) -> tuple[dict[str, Any], str]:
    """Run the protocol ``c`` asks for (``c.protocol``; a search, or with ``c.merge`` a merge of finished
    runs) and write its files into ``out_dir`` (the module docstring lists them); returns the result as
    written to ``results.json`` and the Markdown of ``lolo.md`` (``nested.md``)."""
    t0 = time.perf_counter()
    check(c)
    if c.protocol in ("nested", "nested_inner"):
        res = run_nested(c, progress=progress, out_dir=out_dir)
        res["wall_time_s"] = time.perf_counter() - t0
        (out_dir / "results.json").write_text(json.dumps(res, indent=2) + "\n")
        md = nested_tables(res, [log_name(r["path"], r["robot"]) for r in res["logs"]])
        (out_dir / "nested.md").write_text(md)
        return res, md
    if c.merge:
        sources = [str(Path(p).resolve()) for p in c.merge]
        runs = []
        for p in sources:
            if not Path(p).is_file():
                raise ValueError(f"merge: no such results.json: {p}")
            runs.append(json.loads(Path(p).read_text()))
        res = merge_runs(runs, sources)
    else:
        res = run(c, progress=progress)
    names = [log_name(r["path"], r["robot"]) for r in res["logs"]]
    if "scores" in res:
        np.savez(out_dir / "scores.npz", scores=res.pop("scores"), metrics=np.array(METRICS))
    res["wall_time_s"] = time.perf_counter() - t0
    (out_dir / "results.json").write_text(json.dumps(res, indent=2) + "\n")
    md = tables(res, names)
    (out_dir / "lolo.md").write_text(md)
    return res, md
