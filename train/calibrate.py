#!/usr/bin/env python
"""The pre-registered calibration of the paper-silent world (docs/calibration.md).

    python train/calibrate.py                       # stage 1 (screen): 64 design worlds + 2 anchors
    python train/calibrate.py calibrate.stage=confirm calibrate.screen_dir=logs/calibrate/<stage-1 run>

Each candidate world is this config (today's defaults, ``conf/calibrate.yaml``) with the values of the
family replaced (:func:`torchslam.calibration.overrides`). A world is scored on training-distribution
states only (``calibrate.<stage>.seed``: 2 for the screen, 3 for the confirmation; never the training
seed 0 or the evaluation seed 1) by the bounds of :mod:`torchslam.bounds`: the one-step features-only
bounds on the pose and the all-``n`` map trace win rates over the hand controller, and the multi-step
look-ahead bound against the iterated one-step choice; :func:`torchslam.calibration.objective` turns
them into ``J``.

Stage ``screen`` scores the design (:func:`torchslam.calibration.design`) and the anchors and writes
``screen.json``; stage ``confirm`` re-scores the ``calibrate.top`` best worlds of a screen on fresh states
at high fidelity, applies the selection rule (:func:`torchslam.calibration.select`) and writes
``confirm.json`` with the chosen world and its config values. Both write ``frontier.md`` (the table)
and one ``worlds/<name>.json`` per world as it finishes: rerunning with the same ``hydra.run.dir``
skips the worlds already scored. ``calibrate.jobs`` worlds run in parallel, one process and one torch
thread each.

Cost: stage 1 scores each world on ``96 x 8 x 161`` one-leg and ``48 x 8 x 161 x 5`` legs (about 1 h
for the 66 worlds on 2 cores); stage 2 on ``400 x 16 x 161`` and ``200 x 8 x 161 x 5``.
"""

from __future__ import annotations

import copy
import json
import logging
import math
import multiprocessing
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from torchslam import calibration as cal
from torchslam.bounds import measure
from torchslam.config import build
from torchslam.config import psdp as schema
from torchslam.policy.io import atomic_write_json

log = logging.getLogger("calibrate")
schema.register()
STAGES = ("screen", "confirm")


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
    for stage in STAGES:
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


def frontier(result: dict[str, Any]) -> str:
    """The stage's table, best ``J`` first (Markdown)."""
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


@hydra.main(version_base="1.3", config_path="../conf", config_name="calibrate")
def main(cfg: DictConfig) -> None:
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    with build.one_line_errors(run_dir):
        result = calibrate(cfg, run_dir)
    result["overrides"] = list(HydraConfig.get().overrides.task)
    atomic_write_json(run_dir / f"{result['stage']}.json", result)
    table = frontier(result)
    (run_dir / "frontier.md").write_text(table + "\n")
    log.info("calibration, stage %s (%s):\n%s", result["stage"], run_dir, table)
    if "chosen" in result:
        log.info(
            "chosen: %s, tied: %s; values %s", result["chosen"], result["tied"], result["chosen_overrides"]
        )


if __name__ == "__main__":
    build.refuse_bad_choices(sys.argv[1:], Path(__file__).resolve().parents[1] / "conf")
    main()
