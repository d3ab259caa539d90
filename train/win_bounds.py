#!/usr/bin/env python
"""How often can any one-step policy beat the hand controller? Nested bounds on the win rate.

    python train/win_bounds.py bounds.states=1000 bounds.draws=16 experiment=paper_one_step world.num_landmarks=0

Samples ``bounds.states`` start states from PSDP's proposal distribution (the training config of
``conf/psdp.yaml``, the same groups, presets and overrides), runs each of the ``psdp.num_actions``
actions and the hand controller for one leg in ``bounds.draws`` draws per state (common random numbers
within a draw), and reports the bounds of :mod:`torchslam.bounds`: the per-draw oracle, a policy that
knows the landmarks, a policy of the features alone (one row per bandwidth), and a single action for
every state. Only training-distribution states are used, never test trials: the states are those step 1
of a training run with this ``seed`` would sample (default 2: neither the training seed 0 nor the eval
seed 1), ``psdp.warmup_extra`` hand legs included. Writes ``bounds.json`` to the Hydra run directory
(``logs/bounds/<date>_<time>``) and the table to the log.

Cost: ``states * draws * (num_actions + 1)`` legs (1000 x 16 x 161 = 2.6 M legs, about 6 min on one
core with the compiled filter).

The multi-step bound (claim C6), ``bounds.horizon=T > 1``:

    python train/win_bounds.py bounds.horizon=4 bounds.states=200 bounds.draws=8 psdp.num_actions=160

samples states with ``T`` waypoints (step 1 of a ``T``-step run), values every first action over all
``T`` legs with the iterated one-step rule on legs ``2..T`` (:func:`torchslam.bounds.multistep_draw_values`)
and reports how often a first action chosen with the features of all ``T`` waypoints beats the iterated
one-step choice, ties counted as half, and the mean pose uncertainty after ``T`` legs of each
(:func:`torchslam.bounds.multistep_bounds`). The top-level ``horizon`` is 1 or ``bounds.horizon``. Cost:
``states * draws * (num_actions + 1) * (T + 1)`` legs (200 x 8 x 161 x 5 = 1.3 M legs, about 3.5 min on
one core).
"""

from __future__ import annotations

import logging
import sys
import time
from pathlib import Path
from typing import Any

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from torchslam.bounds import measure
from torchslam.config import build, cli
from torchslam.config import psdp as schema
from torchslam.policy.io import atomic_write_json

log = logging.getLogger("win_bounds")
schema.register()


def bounds(cfg: DictConfig) -> dict[str, Any]:
    """Build, sample the states, run the draws; returns the bounds and what ran."""
    c = OmegaConf.to_object(cfg)
    for k, least in (("states", 2), ("draws", 2), ("horizon", 1)):
        v = getattr(c.bounds, k)
        if not (isinstance(v, int) and v >= least):
            raise build.ConfigError(f"bounds.{k}: must be an integer >= {least}, got {v}")
    T = c.bounds.horizon
    if c.horizon not in (1, T):
        raise build.ConfigError(
            f"horizon: must be 1 or bounds.horizon={T} (the bound's legs), got {c.horizon}"
        )
    job = build.Training(c)  # every training value checked; nothing is fitted
    build.num_threads(c.num_threads)
    learner = job.learner()
    policy = None
    if c.bounds.checkpoint is not None:
        ck = build.checkpoint("bounds.checkpoint", c.bounds.checkpoint, learner.dtype, learner.device)
        if ck is None:
            raise build.ConfigError("bounds.checkpoint: want a one-step run directory, got 'hand'")
        policy = ck.policy
    t0 = time.perf_counter()
    names = {"horizon": "bounds.horizon", "draws": "bounds.draws", "states": "bounds.states"}
    with build.keys("", {**names, "policy": "bounds.checkpoint"}):
        out = measure(learner, c.bounds.states, c.bounds.draws, horizon=T, seed=c.seed, policy=policy)
    out["checkpoint"] = c.bounds.checkpoint
    out.update(
        seconds=time.perf_counter() - t0,
        seed=c.seed,
        config=OmegaConf.to_container(cfg, resolve=True),
    )
    return out


def table(out: dict[str, Any]) -> str:
    """The bounds as Markdown."""
    if out.get("horizon", 1) > 1:
        return multistep_table(out)
    rows = [
        f"{out['states']} states x {out['draws']} draws, seed {out['seed']}, {out['seconds']:.0f} s",
        f"mean value (drop in pose trace): hand {out['value_hand_mean']:.4f}, "
        f"best action per state {out['value_best_action_mean']:.4f}; capped legs {out['capped_legs']}",
        "",
        "| policy knows | win fraction, pose trace | win fraction, map trace (all n) |",
        "| --- | --- | --- |",
    ]
    m = out.get("map", {})
    for key, what in (
        ("per_draw_oracle", "the draw: landmarks and noise (per-draw oracle)"),
        ("world_aware", "the state and the landmarks"),
        ("features_only", "the features only (best bandwidth)"),
        ("one_action", "nothing: one action for every state"),
    ):
        rows.append(f"| {what} | {out[key]:.3f} | {m.get(key, float('nan')):.3f} |")
    if "policy" in out:
        rows.append(
            f"| the learned policy of {out['checkpoint']} | {out['policy']:.3f} | {m['policy']:.3f} |"
        )
    rows += [
        "",
        "| bandwidth h (features only) | win fraction |",
        "| --- | --- |",
    ]
    rows += [f"| {h:g} | {v:.3f} |" for h, v in out["features_only_by_h"].items()]
    return "\n".join(rows)


def multistep_table(out: dict[str, Any]) -> str:
    """The multi-step bound as Markdown."""
    T = out["horizon"]
    bw = ", ".join(f"{h:g}" for h in out["one_step_bandwidths"])
    rows = [
        f"{out['states']} states x {out['draws']} draws, {T} legs, seed {out['seed']}, {out['seconds']:.0f} s; "
        f"legs 2..{T}: the iterated one-step rule (bandwidths {bw}); capped legs {out['capped_legs']}",
        f"headline: a policy that sees the next {T} waypoints against the iterated one-step choice, pose-trace "
        f"win rate {out['look_ahead']:.3f} (ties half; mean pose trace after {T} legs "
        f"{out['trace_look_ahead']:.4f} vs {out['trace_iterated_one_step']:.4f}; same first action in "
        f"{out['look_ahead_same_first']:.3f} of the states)",
        "",
        f"| first action chosen by | win rate vs iterated one-step (ties half) | mean pose trace after {T} legs |",
        "| --- | --- | --- |",
        f"| the draw: landmarks and noise (per-draw oracle) | {out['per_draw_oracle']:.3f} "
        f"| {out['trace_per_draw_oracle']:.4f} |",
        f"| the state and the landmarks | {out['world_aware']:.3f} | {out['trace_world_aware']:.4f} |",
        f"| the next {T} waypoints' features (look-ahead, h = {out['look_ahead_bandwidth']:g} chosen on D_1) "
        f"| {out['look_ahead']:.3f} | {out['trace_look_ahead']:.4f} |",
        f"| the next waypoint's features (iterated one-step) | {out['iterated_one_step']:.3f} "
        f"| {out['trace_iterated_one_step']:.4f} |",
        f"| nothing: one action for every state | {out['one_action']:.3f} | {out['trace_one_action']:.4f} |",
        "",
        "| bandwidth h (look-ahead) | win rate vs iterated one-step |",
        "| --- | --- |",
    ]
    rows += [f"| {h:g} | {v:.3f} |" for h, v in out["look_ahead_by_h"].items()]
    return "\n".join(rows)


@hydra.main(version_base="1.3", config_path="../conf", config_name="win_bounds")
def main(cfg: DictConfig) -> None:
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    with cli.one_line_errors(run_dir):
        out = bounds(cfg)
    out["overrides"] = list(HydraConfig.get().overrides.task)
    atomic_write_json(run_dir / "bounds.json", out)
    what = (
        "win-rate bounds over the hand controller, one leg"
        if out["horizon"] == 1
        else f"multi-step bound: look-ahead vs the iterated one-step choice at leg 1 of {out['horizon']}"
    )
    log.info("%s: %s\n%s", what, " ".join(out["overrides"]) or "(defaults)", table(out))
    log.info("wrote %s", run_dir / "bounds.json")


if __name__ == "__main__":
    cli.refuse_bad_choices(sys.argv[1:], Path(__file__).resolve().parents[1] / "conf", "win_bounds")
    main()
