"""The batch smoother's own best case on a log: its settings tuned *in-sample* against that log's ground truth.

    OMP_NUM_THREADS=1 nice -n 10 .venv/bin/python scripts/smoother_bound.py                 # the five shared logs
    OMP_NUM_THREADS=1 nice -n 10 .venv/bin/python scripts/smoother_bound.py --logs "dataset7 Robot1" --quick
    .venv/bin/python scripts/smoother_bound.py --npz my_log.npz dataset.motion.sigma_trans=0.1   # any npz log

The question it answers (docs/research/2026-12-17-smoother-studies.md, "The smoother's own best case"): can
any setting of the model reach pose and landmark RMSE < 0.3 m on a log? Per log:

1. the EKF with the replay's settings (``conf/replay.yaml`` and the dataset's defaults, plus any
   ``key=value`` overrides, exactly as ``train/replay.py`` takes them), once;
2. the smoother (:func:`torchslam.replay.smoother.smooth`, Levenberg-Marquardt) with the filter's noise values,
   from the EKF's trajectory and map: what ``train/replay.py estimator=gtsam`` computes;
3. a coordinate search of the smoother's settings (:data:`CONTINUOUS` in log space, then :data:`CHOICES`),
   every solve again from the EKF's solution, minimising ``max(pose_rmse_m, landmark_rmse_m)`` against
   the ground truth of **that same log**.

Step 3 is tuned on the very log it is scored on, so its result is an optimistic bound on what the model
and data allow, not a candidate default: where even it misses a target, no noise setting of the smoother
(and none of the filter, which uses the same models with less information) meets it there. Each estimate
is also scored after the rigid transform that best aligns its map to the truth
(:func:`torchslam.alignment.align_points`, Kabsch on the landmarks; ``*_aligned_m``, ``map_rotation_rad``).

Prints Markdown tables (the estimates per log, the tuned settings, when each log first sees a landmark
and how far dead reckoning's heading is off by then; with ``--cross`` each tuned setting on every log) and
with ``--json`` writes every solve. ``--restarts N``: N more searches per log from random starts;
``--from-first-sighting``: an oracle, each log started at the true pose of its first reading (what an
absolute heading reference there would give); ``--quick``: one pass of factors 1/2 and 2, no choices (a
smoke test).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # train.replay's loader: the log exactly as train/replay.py loads it

from mrclam_diagnostics import LOGS, SHARED  # noqa: E402

from torchslam.config import build  # noqa: E402
from torchslam.config.replay import ReplayConfig, register  # noqa: E402
from torchslam.datasets import SlamLog  # noqa: E402
from torchslam.replay import GATED, ReplayResult, replay, replay_metrics, trajectory_metrics  # noqa: E402
from torchslam.replay.smoother import MotionNoise, SensorNoise, smooth  # noqa: E402
from train.replay import load_log  # noqa: E402

CONTINUOUS = ("sigma_trans", "sigma_theta", "floor_trans", "floor_theta", "sigma_range", "sigma_bearing",
              "lateral_std")  # fmt: skip
CHOICES = {"readings": ("kept", "all"), "loss": ("l2", "huber", "cauchy")}
COARSE, FINE = (0.25, 0.5, 2.0, 4.0), (1 / 1.4, 1.4)  # multiplicative steps of the coordinate search
KEYS = ("pose_rmse_m", "landmark_rmse_m", "pose_rmse_map_aligned_m", "landmark_rmse_aligned_m", "map_rotation_rad",
        "heading_rmse_rad")  # fmt: skip


def config(overrides: list[str]) -> ReplayConfig:
    """``conf/replay.yaml`` composed with ``overrides`` (Hydra's syntax and errors, as train/replay.py)."""
    register()
    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        return OmegaConf.to_object(compose("replay", overrides=overrides))


def run_ekf(c: ReplayConfig, *, oracle: bool = False) -> tuple[SlamLog, ReplayResult, dict[str, Any]]:
    """The log and the filter's replay of it, built from ``c`` as train/replay.py builds them
    (``oracle``: :func:`from_first_sighting` of it)."""
    data = load_log(c)
    if oracle:
        data = from_first_sighting(data)
    ekf, bias, init_scale = build.replay_filter(c)
    with torch.inference_mode():
        result = replay(data, ekf, heading_bias=bias, init_noise_scale=init_scale, dtype=torch.float64)
    return data, result, replay_metrics(data, result)


def from_first_sighting(data: SlamLog) -> SlamLog:
    """``data`` from the step of its first reading on, started at the true pose of that step (an oracle: an
    absolute pose reference where the map begins, instead of the odometry that leads there)."""
    k = int(data.meas_step[0])
    if data.true_poses is None or not np.isfinite(data.true_poses[k]).all():
        raise SystemExit(f"error: --from-first-sighting: {data.source} has no true pose at step {k}")
    return dataclasses.replace(
        data,
        initial_pose=data.true_poses[k].copy(),
        controls=data.controls[k:],
        meas_step=data.meas_step - k,
        step_times=None if data.step_times is None else data.step_times[k:],
        true_poses=data.true_poses[k:],
        info={**data.info, "from_first_sighting": k},
    )


def filter_setting(c: ReplayConfig) -> dict[str, Any]:
    """The smoother's settings as ``train/replay.py estimator=gtsam`` takes them from ``c``."""
    return {**dataclasses.asdict(c.dataset.motion), **dataclasses.asdict(c.dataset.sensor),
            "lateral_std": c.smoother.lateral_std, "readings": c.smoother.readings, "loss": "l2"}  # fmt: skip


def smoother_objective(data: SlamLog, ekf: ReplayResult) -> Callable[[dict[str, Any]], dict[str, Any]]:
    """``setting -> metrics`` of one LM solve from the EKF's trajectory and map (no marginals)."""
    poses = ekf.poses.cpu().numpy()
    seen = ekf.final.initialized[0].cpu().numpy()
    landmarks = np.where(seen[:, None], ekf.final.landmarks[0].cpu().numpy(), np.nan)
    kept = ekf.status.cpu().numpy() != GATED

    def evaluate(s: dict[str, Any]) -> dict[str, Any]:
        try:
            sm = smooth(
                data,
                MotionNoise(*(s[k] for k in MotionNoise._fields)),
                SensorNoise(*(s[k] for k in SensorNoise._fields)),
                lateral_std=s["lateral_std"],
                initial_poses=poses,
                initial_landmarks=landmarks,
                marginals=False,
                readings=None if s["readings"] == "all" else kept,
                loss=s["loss"],
            )
        except RuntimeError:  # GTSAM: an indeterminate linear system at an extreme setting
            return {"objective": math.inf}
        m = trajectory_metrics(data, poses=sm.poses, pose_covs=None, landmarks=sm.landmarks, seen=sm.seen)
        score = max(m["pose_rmse_m"], m["landmark_rmse_m"])
        return {**{k: m.get(k) for k in KEYS}, "objective": score, "iterations": sm.iterations}

    return evaluate


def coordinate_search(
    evaluate: Callable[[dict[str, Any]], dict[str, Any]],
    start: dict[str, Any],
    passes: list[tuple[float, ...]],
    *,
    choices: dict[str, tuple[str, ...]] = CHOICES,
) -> tuple[dict[str, Any], dict[str, Any], list[dict[str, Any]]]:
    """Minimise ``evaluate(setting)["objective"]`` one setting at a time.

    Each pass tries every value of :data:`CONTINUOUS` times each of its factors and every other level of
    ``choices``, and moves to the best trial of each setting if it improves. A pass that improves nothing
    ends the passes with the same factors (coarse passes first, then fine ones).

    Returns:
        the best setting, its metrics, and every solve (setting and metrics) in order.
    """
    best, trace = dict(start), []
    best_m = evaluate(best)
    trace.append({"setting": dict(best), **best_m})
    skip: tuple[float, ...] | None = None
    for factors in passes:
        if factors == skip:
            continue
        improved = False
        trials = [(k, [best[k] * f for f in factors]) for k in CONTINUOUS]
        trials += [(k, [v for v in levels if v != best[k]]) for k, levels in choices.items()]
        for key, values in trials:
            for v in values:
                s = {**best, key: v}
                m = evaluate(s)
                trace.append({"setting": s, **m})
                if m["objective"] < best_m["objective"]:
                    best, best_m, improved = s, m, True
        skip = None if improved else factors
    return best, best_m, trace


def first_sightings(data: SlamLog, ekf: ReplayResult, n: int = 3) -> list[tuple[float, float]]:
    """``(time [s], dead-reckoning heading error [rad])`` at the first sightings of the first ``n`` landmarks.

    Every factor but the prior on ``x_0`` is unchanged by a rigid motion of all later poses and the map
    together, and the readings begin at the first sighting, so only the prior and the odometry up to that
    step tie the map's orientation to the true frame."""
    first: dict[int, int] = {}
    for k, j in zip(data.meas_step.tolist(), data.meas_landmark.tolist()):
        first.setdefault(j, k)
    dr = ekf.dead_reckoning.cpu().numpy()
    times = data.step_times if data.step_times is not None else np.arange(data.num_steps + 1, dtype=float)
    out = []
    for k in sorted(first.values())[:n]:
        e = dr[k, 2] - data.true_poses[k, 2] if data.true_poses is not None else math.nan
        out.append((float(times[k]), float(math.atan2(math.sin(e), math.cos(e)))))
    return out


def _pair(m: dict[str, Any], a: str, b: str) -> str:
    return f"{m[a]:.3f} / {m[b]:.3f}"


def tables(rows: list[dict[str, Any]]) -> str:
    """The two Markdown tables of docs/research/2026-12-17-smoother-studies.md from :func:`main`'s rows."""
    head = ["| log | estimator | pose / landmark RMSE [m] | aligned: pose / landmark [m] | map rotation [rad] | solves |",
            "| --- | --- | --- | --- | --- | --- |"]  # fmt: skip
    for r in rows:
        for name, m, n in (("EKF", r["ekf"], ""), ("smoother, filter's noise", r["smoother"], ""),
                           ("smoother, tuned in-sample", r["tuned"], str(r["solves"]))):  # fmt: skip
            head.append(
                f"| {r['log']} | {name} | {_pair(m, 'pose_rmse_m', 'landmark_rmse_m')} | "
                f"{_pair(m, 'pose_rmse_map_aligned_m', 'landmark_rmse_aligned_m')} | {m['map_rotation_rad']:+.3f} | {n} |"
            )
    keys = [*CONTINUOUS, *CHOICES]
    vals = ["", "| setting | filter's | " + " | ".join(r["log"] for r in rows) + " |",
            "| --- " * (len(rows) + 2) + "|"]  # fmt: skip
    fmt = lambda v: v if isinstance(v, str) else f"{v:.3g}"  # noqa: E731
    for k in keys:
        vals.append(
            f"| `{k}` | {fmt(rows[0]['start'][k])} | " + " | ".join(fmt(r["best"][k]) for r in rows) + " |"
        )
    sights = ["", "| log | first sightings of the first 3 landmarks [s] | dead-reckoning heading error there [rad] |",
              "| --- | --- | --- |"]  # fmt: skip
    for r in rows:
        t, e = zip(*r["first_sightings"]) if r["first_sightings"] else ((), ())
        sights.append(f"| {r['log']} | " + ", ".join(f"{v:.1f}" for v in t) + " | "
                      + ", ".join(f"{v:+.3f}" for v in e) + " |")  # fmt: skip
    return "\n".join(head + vals + sights)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "overrides", nargs="*", help="train/replay.py overrides (key=value) for the EKF and the start"
    )
    ap.add_argument("--root", type=Path, default=SHARED, help="folder holding dataset6/, dataset7/")
    ap.add_argument("--logs", nargs="+", default=[f"{d} {r}" for d, r in LOGS], help='e.g. "dataset7 Robot1"')
    ap.add_argument("--npz", type=Path, help="one npz log (dataset=npz) instead of the MRCLAM logs")
    ap.add_argument("--coarse", type=int, default=3, help="passes of the factors 1/4, 1/2, 2, 4 at most")
    ap.add_argument("--fine", type=int, default=2, help="then passes of the factors 1/1.4, 1.4 at most")
    ap.add_argument("--quick", action="store_true", help="one pass of factors 1/2, 2 and no choices")
    ap.add_argument("--restarts", type=int, default=0, help="more searches from random starts (seeded)")
    ap.add_argument(
        "--from-first-sighting",
        action="store_true",
        help="an oracle: each log from its first reading on, started at the true pose there",
    )
    ap.add_argument("--cross", action="store_true", help="then each log's tuned setting on every other log")
    ap.add_argument(
        "--cross-from", type=Path, nargs="*", default=[], help="--json files: their tuned settings too"
    )
    ap.add_argument("--json", type=Path, help="write every solve here")
    a = ap.parse_args()
    if a.npz is not None:
        runs = [(a.npz.name, ["dataset=npz", f"dataset.path={a.npz.resolve()}"])]
    else:
        runs = []
        for name in a.logs:
            d, r = name.split()
            if not (a.root / d).is_dir():
                raise SystemExit(f"error: --logs: dataset folder not found: {a.root / d}")
            runs.append((name, [f"dataset.path={(a.root / d).resolve()}", f"dataset.robot={r}"]))
    passes = [(0.5, 2.0)] if a.quick else [COARSE] * a.coarse + [FINE] * a.fine
    choices = {} if a.quick else CHOICES
    rows, evaluators = [], []
    for name, where in runs:
        t0 = time.perf_counter()
        c = config(where + a.overrides)
        build.num_threads(c.num_threads)
        data, ekf, m_ekf = run_ekf(c, oracle=a.from_first_sighting)
        if a.from_first_sighting:
            name += " (from its first sighting, true pose there)"
        evaluate = smoother_objective(data, ekf)
        evaluators.append(evaluate)
        start = filter_setting(c)
        best, m_best, trace = coordinate_search(evaluate, start, passes, choices=choices)
        rng = np.random.default_rng(0)
        for _ in range(a.restarts):  # each value x/÷ up to 4 (log-uniform) around the filter's, any level
            s0 = {**start, **{k: start[k] * 4.0 ** rng.uniform(-1, 1) for k in CONTINUOUS}}
            s0.update({k: str(rng.choice(levels)) for k, levels in choices.items()})
            b, m, t = coordinate_search(evaluate, s0, passes, choices=choices)
            trace += t
            if m["objective"] < m_best["objective"]:
                best, m_best = b, m
        rows.append({"log": name, "ekf": {k: m_ekf.get(k) for k in KEYS}, "smoother": trace[0], "tuned": m_best,
                     "start": start, "best": best, "solves": len(trace), "trace": trace,
                     "first_sightings": first_sightings(data, ekf), "wall_s": time.perf_counter() - t0})  # fmt: skip
        print(f"{name}: {len(trace)} solves in {rows[-1]['wall_s']:.0f} s, objective "
              f"{trace[0]['objective']:.3f} -> {m_best['objective']:.3f} m", file=sys.stderr)  # fmt: skip
    print(tables(rows))
    cross = []
    if a.cross or a.cross_from:  # in-sample settings out of sample: each tuned setting on every log
        settings = [(r["log"], r["best"]) for r in rows] if a.cross else []
        for f in a.cross_from:
            settings += [(f"{r['log']} ({f.name})", r["best"]) for r in json.loads(f.read_text())["logs"]]
        cross = [{"tuned_on": n, "setting": s, "logs": [e(s) for e in evaluators]} for n, s in settings]
        out = [
            "",
            "| tuned on | " + " | ".join(r["log"] for r in rows) + " |",
            "| --- " * (len(rows) + 1) + "|",
        ]
        for x in cross:
            out.append(f"| {x['tuned_on']} | " + " | ".join(_pair(m, "pose_rmse_m", "landmark_rmse_m")
                                                        for m in x["logs"]) + " |")  # fmt: skip
        print("\n".join(out))
    if a.json is not None:
        a.json.write_text(
            json.dumps({"overrides": a.overrides, "passes": passes, "logs": rows, "cross": cross}, indent=1)
            + "\n"
        )


if __name__ == "__main__":
    main()
