"""The stages of the pre-registered calibration of the paper-silent world (docs/calibration.md).

The library side of ``train/calibrate.py``. Each candidate world is the script's config (today's
defaults, ``conf/calibrate.yaml``) with the values of the family replaced
(:func:`torchslam.calibration.overrides`, :func:`world_config`). A world is scored on
training-distribution states only (``calibrate.<stage>.seed``: 2 for the screen, 3 for the confirmation;
never the training seed 0 or the evaluation seed 1) by the bounds of :mod:`torchslam.bounds`: the
one-step features-only bounds on the pose and the all-``n`` map trace win rates over the hand
controller, and the multi-step look-ahead bound against the iterated one-step choice;
:func:`torchslam.calibration.objective` turns them into ``J`` (:func:`score_world`).

:func:`calibrate` runs one stage into a run directory and returns what the script writes to
``<stage>.json``: stage ``screen`` scores the design (:func:`torchslam.calibration.design`) and the
anchors; stage ``confirm`` re-scores the ``calibrate.top`` best worlds of a screen on fresh states at
high fidelity and applies the selection rule (:func:`torchslam.calibration.select`). Each world is saved
to ``worlds/<name>.json`` as it finishes, and a rerun in the same directory skips the worlds already
scored at the same fidelity; ``calibrate.jobs`` worlds run in parallel, one process and one torch thread
each. Stage ``landmarks`` (:func:`landmarks`) trains one one-step PSDP run per training landmark count in
the chosen world (``train/psdp.py``, a subprocess each), scores each learned policy on the same
10-landmark states (``train/win_bounds.py``) and applies :func:`torchslam.calibration.select_level`.
:func:`frontier` is the stage's Markdown table. A bad value is a :class:`ConfigError` naming its key.
"""

from __future__ import annotations

import copy
import json
import logging
import math
import multiprocessing
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from . import calibration as cal
from .bounds import measure
from .config import build
from .policy.io import atomic_write_json

__all__ = ["STAGES", "calibrate", "candidates", "check", "cli", "frontier", "landmarks", "score_world"]

log = logging.getLogger("calibrate")  # the logger name of train/calibrate.py's lines
STAGES = ("screen", "confirm", "landmarks")
# the training scripts the landmark stage runs: a source checkout's train/
SCRIPTS = Path(__file__).resolve().parents[1] / "train"


def world_config(cfg: DictConfig, world: dict[str, Any]) -> DictConfig:
    """``cfg`` with the values of ``world`` (:func:`torchslam.calibration.overrides`)."""
    w = copy.deepcopy(cfg)
    for key, value in cal.overrides(world).items():
        OmegaConf.update(w, key, value, merge=False)
    return w


def score_world(cfg: DictConfig, name: str, world: dict[str, Any], fidelity: dict[str, int]) -> dict:
    """The bounds and the objective of one world (the numbers docs/calibration.md reports)."""
    t0 = time.perf_counter()
    c = OmegaConf.to_object(world_config(cfg, world))
    build.num_threads(c.num_threads)
    learner = build.Training(c).learner()
    seed = fidelity["seed"]
    one = measure(learner, fidelity["one_step_states"], fidelity["one_step_draws"], horizon=1, seed=seed)
    multi = measure(
        learner,
        fidelity["multi_step_states"],
        fidelity["multi_step_draws"],
        horizon=c.calibrate.horizon,
        seed=seed,
    )
    bounds = {"a": one["features_only"], "a_map": one["map"]["features_only"], "c": multi["look_ahead"]}
    pairs = {"a": _scored(one), "a_map": _scored(one), "c": _scored(multi)}
    score = cal.objective(bounds, pairs)
    keep = ("per_draw_oracle", "world_aware", "features_only", "one_action")
    return {
        "name": name,
        "world": json.loads(json.dumps(world)),  # as it reads back from worlds/<name>.json
        "overrides": cal.overrides(world),
        "change": list(cal.change(world)),
        "bounds": bounds,
        "pairs": pairs,
        "J": score.J,
        "se": score.se,
        "term": score.term,
        "shortfalls": score.shortfalls,
        "one_step": {k: one[k] for k in keep} | {"capped_legs": one["capped_legs"]},
        "one_step_map": {k: one["map"][k] for k in keep},
        "multi_step": {
            k: multi[k]
            for k in (
                "per_draw_oracle",
                "world_aware",
                "look_ahead",
                "one_action",
                "trace_look_ahead",
                "trace_iterated_one_step",
                "look_ahead_same_first",
                "capped_legs",
            )
        },
        "fidelity": dict(fidelity),
        "seconds": time.perf_counter() - t0,
    }


def _scored(bounds: dict) -> int:
    """(state, draw) pairs a bound is scored on: the second half ``D_2`` of every state's draws."""
    return bounds["states"] * (bounds["draws"] - bounds["draws"] // 2)


def candidates(c: Any) -> dict[str, dict[str, Any]]:
    """The worlds of the stage: ``name -> world``."""
    if c.calibrate.stage == "screen":
        worlds = {
            f"w{i:02d}": w for i, w in enumerate(cal.design(c.calibrate.worlds, c.calibrate.design_seed))
        }
        return {**cal.ANCHORS, **worlds}
    if c.calibrate.screen_dir is None:
        raise build.ConfigError("calibrate.screen_dir: stage confirm needs the stage-1 run directory")
    path = Path(c.calibrate.screen_dir) / "screen.json"
    if not path.is_file():
        raise build.ConfigError(f"calibrate.screen_dir: no screen.json in {c.calibrate.screen_dir}")
    rows = json.loads(path.read_text())["worlds"]
    best = sorted(rows, key=lambda k: (rows[k]["J"], k))[: c.calibrate.top]
    # Longest first (by the screen's time): the worker pool then finishes its last worlds together.
    best.sort(key=lambda k: -rows[k].get("seconds", 0.0))
    return {k: rows[k]["world"] for k in best}


def check(c: Any) -> None:
    """One-line errors for the calibrate keys (the rest is checked by the library constructors)."""
    k = c.calibrate
    if k.stage not in STAGES:
        raise build.ConfigError(f"calibrate.stage: must be one of {STAGES}, got {k.stage!r}")
    for name in ("worlds", "top", "jobs", "horizon"):
        v = getattr(k, name)
        if not (isinstance(v, int) and v >= (2 if name == "horizon" else 1)):
            raise build.ConfigError(f"calibrate.{name}: must be an integer >= 1 (horizon >= 2), got {v}")
    L = k.landmarks
    if not L.levels or any(not (isinstance(v, int) and v >= 1) for v in L.levels):
        raise build.ConfigError(f"calibrate.landmarks.levels: want integers >= 1, got {list(L.levels)}")
    if L.default not in L.levels:
        raise build.ConfigError(
            f"calibrate.landmarks.default: {L.default} is not one of the levels {list(L.levels)}"
        )
    for name in ("score_landmarks", "states", "draws"):
        v = getattr(L, name)
        least = 1 if name == "score_landmarks" else 2
        if not (isinstance(v, int) and v >= least):
            raise build.ConfigError(f"calibrate.landmarks.{name}: must be an integer >= {least}, got {v}")
    if L.seed in (0, 1):
        raise build.ConfigError(
            f"calibrate.landmarks.seed: {L.seed} is the training or the evaluation seed; use another"
        )
    for stage in ("screen", "confirm"):
        f = getattr(k, stage)
        for name in ("one_step_states", "one_step_draws", "multi_step_states", "multi_step_draws"):
            v = getattr(f, name)
            if not (isinstance(v, int) and v >= 2):
                raise build.ConfigError(f"calibrate.{stage}.{name}: must be an integer >= 2, got {v}")
        if f.seed in (0, 1):
            raise build.ConfigError(
                f"calibrate.{stage}.seed: {f.seed} is the training or the evaluation seed; use another"
            )


def calibrate(cfg: DictConfig, run_dir: Path) -> dict[str, Any]:
    """Run the stage of ``cfg`` into ``run_dir``; returns what it writes to ``<stage>.json``."""
    c = OmegaConf.to_object(cfg)
    check(c)
    build.Training(OmegaConf.to_object(world_config(cfg, cal.TODAY)))  # the base config builds
    stage = c.calibrate.stage
    if stage == "landmarks":
        return landmarks(c, run_dir)
    fidelity = OmegaConf.to_container(cfg.calibrate[stage])
    worlds = candidates(c)
    out_dir = run_dir / "worlds"
    out_dir.mkdir(parents=True, exist_ok=True)
    rows: dict[str, dict] = {}
    todo = []
    for name, world in worlds.items():
        path = out_dir / f"{name}.json"
        if path.is_file():
            row = json.loads(path.read_text())
            if row["fidelity"] == fidelity and row["world"] == json.loads(json.dumps(world)):
                rows[name] = row
                continue
        todo.append(name)
    log.info("stage %s: %d worlds, %d already scored, fidelity %s", stage, len(worlds), len(rows), fidelity)

    def done(row: dict) -> None:
        rows[row["name"]] = row
        atomic_write_json(out_dir / f"{row['name']}.json", row)
        log.info(
            "%s: J %.3f (%s) b_a %.3f b_a' %.3f b_c %.3f, %.0f s [%d/%d]",
            row["name"], row["J"], row["term"], *row["bounds"].values(), row["seconds"], len(rows), len(worlds),
        )  # fmt: skip

    if c.calibrate.jobs == 1 or len(todo) <= 1:
        for name in todo:
            done(score_world(cfg, name, worlds[name], fidelity))
    else:
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(c.calibrate.jobs, mp_context=ctx) as pool:
            futures = [pool.submit(score_world, cfg, n, worlds[n], fidelity) for n in todo]
            for f in as_completed(futures):  # each world is saved as soon as it is scored
                done(f.result())
    result: dict[str, Any] = {"stage": stage, "fidelity": fidelity, "worlds": rows}
    if stage == "confirm":
        chosen, tied = cal.select(rows)
        result.update(chosen=chosen, tied=tied, chosen_overrides=rows[chosen]["overrides"])
        result["screen_dir"] = c.calibrate.screen_dir
    return result


def cli(values: dict[str, Any]) -> list[str]:
    """Config values as Hydra command-line overrides.

    >>> cli({"world.max_range": 10.0, "world.region": ["box", 2]})
    ['world.max_range=10.0', 'world.region=["box", 2]']
    """
    return [f"{k}={json.dumps(v) if isinstance(v, list | tuple) else v}" for k, v in values.items()]


def _script(name: str, args: list[str], out: Path) -> None:
    """Run ``train/<name>.py args`` (its output in ``out``); a failure is one line with its last line."""
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("w") as f:
        p = subprocess.run([sys.executable, str(SCRIPTS / f"{name}.py"), *args], stdout=f, stderr=f)
    if p.returncode != 0:
        last = (out.read_text().strip().splitlines() or ["(no output)"])[-1]
        raise build.ConfigError(f"calibrate.landmarks: train/{name}.py failed ({out}): {last}")


def landmarks(c: Any, run_dir: Path) -> dict[str, Any]:
    """Stage 3: train one paper-scale one-step PSDP run per training landmark count in the
    chosen world, score each learned policy on the same 10-landmark states, apply
    :func:`torchslam.calibration.select_level`. Each level lives in ``L<NN>/{train,score}`` of
    ``run_dir``; a level already scored is read back, a training run cut short is resumed."""
    k = c.calibrate
    if k.confirm_dir is None:
        raise build.ConfigError("calibrate.confirm_dir: stage landmarks needs the stage-2 run directory")
    path = Path(k.confirm_dir) / "confirm.json"
    if not path.is_file():
        raise build.ConfigError(f"calibrate.confirm_dir: no confirm.json in {k.confirm_dir}")
    confirm = json.loads(path.read_text())
    L = k.landmarks
    world = cli(confirm["chosen_overrides"])
    log.info("stage landmarks: world %s (%s), levels %s", confirm["chosen"], " ".join(world), L.levels)
    rows: dict[str, dict[str, Any]] = {}
    for level in L.levels:
        d = run_dir.resolve() / f"L{level:02d}"
        score = d / "score" / "bounds.json"
        if not score.is_file():
            train = [*L.train, *world, f"world.num_landmarks={level}", "seed=0", "example_episodes=0"]
            train += [f"hydra.run.dir={d / 'train'}"]
            resume = ["resume=true"] if (d / "train" / "policy" / "manifest.json").is_file() else []
            _script("psdp", train + resume, d / "train.out")
            args = [*L.train, *world, f"world.num_landmarks={L.score_landmarks}", f"seed={L.seed}"]
            args += [
                f"bounds.states={L.states}",
                f"bounds.draws={L.draws}",
                f"bounds.checkpoint={d / 'train'}",
            ]
            _script("win_bounds", args + [f"hydra.run.dir={d / 'score'}"], d / "score.out")
        b = json.loads(score.read_text())
        manifest = json.loads((d / "train" / "policy" / "manifest.json").read_text())
        step = manifest["steps"]["1"]
        rows[str(level)] = {
            "level": level,
            "pose": b["policy"],
            "map": b["map"]["policy"],
            "features_only_bound": b["features_only"],
            "cv_policy_beats_hand_fraction": step.get("cv_policy_beats_hand_fraction"),
            "policy_beats_hand_fraction": step.get("policy_beats_hand_fraction"),
            "train_seconds": manifest["wall_seconds"],  # the run's own training wall time
            "run": str(d / "train"),
        }
        log.info(
            "L = %d: pose win %.3f, map win %.3f", level, rows[str(level)]["pose"], rows[str(level)]["map"]
        )
    pairs = L.states * L.draws
    chosen, tied = cal.select_level({int(n): r["pose"] for n, r in rows.items()}, pairs, L.default)
    return {
        "stage": "landmarks",
        "world": confirm["chosen"],
        "world_overrides": confirm["chosen_overrides"],
        "confirm_dir": k.confirm_dir,
        "pairs": pairs,
        "levels": rows,
        "chosen": chosen,
        "tied": tied,
    }


def landmarks_table(result: dict[str, Any]) -> str:
    """Stage 3's table (Markdown)."""
    out = [
        f"world {result['world']}; every policy scored on the same {result['pairs']} (state, draw) pairs",
        "",
        "| training landmarks | pose win vs hand (10-landmark states) | map win | features-only bound "
        "| cv win on its own training states | training wall [s] |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for r in result["levels"].values():
        mark = (
            " **chosen**"
            if r["level"] == result["chosen"]
            else (" (tied)" if r["level"] in result["tied"] else "")
        )
        cv = r["cv_policy_beats_hand_fraction"]
        out.append(
            f"| {r['level']}{mark} | {r['pose']:.3f} | {r['map']:.3f} | {r['features_only_bound']:.3f} "
            f"| {'-' if cv is None else f'{cv:.3f}'} | {r['train_seconds']:.0f} |"
        )
    return "\n".join(out)


def frontier(result: dict[str, Any]) -> str:
    """The stage's table, best ``J`` first (Markdown)."""
    if result["stage"] == "landmarks":
        return landmarks_table(result)
    rows = result["worlds"]
    head = (
        "| world | changed from today | b_a (pose) | b_a' (map) | b_c (look-ahead) | J (se) | pose: oracle / "
        "one action / features - one action | map: features - one action | trace after T legs: look-ahead "
        "vs iterated | capped legs |"
    )
    out = [head, "| " + " | ".join(["---"] * 10) + " |"]
    for name in sorted(rows, key=lambda k: (rows[k]["J"], k)):
        r = rows[name]
        w = r["world"]
        changed = ", ".join(f"{k}={_fmt(w[k])}" for k in cal.changed(w)) or "(none)"
        o, m, ms = r["one_step"], r["one_step_map"], r["multi_step"]
        b = r["bounds"]
        mark = (
            " **chosen**"
            if result.get("chosen") == name
            else (" (tied)" if name in result.get("tied", []) else "")
        )
        out.append(
            f"| {name}{mark} | {changed} | {b['a']:.3f} | {b['a_map']:.3f} | {b['c']:.3f} | {r['J']:.3f} ({r['se']:.3f}) "
            f"| {o['per_draw_oracle']:.3f} / {o['one_action']:.3f} / {o['features_only'] - o['one_action']:+.3f} "
            f"| {m['features_only'] - m['one_action']:+.3f} | {ms['trace_look_ahead']:.3f} vs "
            f"{ms['trace_iterated_one_step']:.3f} | {o['capped_legs'] + ms['capped_legs']} |"
        )  # fmt: skip
    return "\n".join(out)


def _fmt(v: Any) -> str:
    if isinstance(v, list | tuple):
        return f"{v[0]}:{v[1]:g}"
    if isinstance(v, float) and abs(v / math.pi * 4 - round(v / math.pi * 4)) < 1e-9 and v < 3:
        return f"{round(v / math.pi * 4)}pi/4"
    return f"{v:g}"
