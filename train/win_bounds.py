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
"""

from __future__ import annotations

import dataclasses
import logging
import sys
import time
from pathlib import Path
from typing import Any

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from torchslam.bounds import draw_values, win_bounds
from torchslam.config import build
from torchslam.config import psdp as schema
from torchslam.policy.io import atomic_write_json

log = logging.getLogger("win_bounds")
schema.register()


def bounds(cfg: DictConfig) -> dict[str, Any]:
    """Build, sample the states, run the draws; returns the bounds and what ran."""
    c = OmegaConf.to_object(cfg)
    for k in ("states", "draws"):
        if not (isinstance(getattr(c.bounds, k), int) and getattr(c.bounds, k) >= 2):
            raise build.ConfigError(f"bounds.{k}: must be an integer >= 2, got {getattr(c.bounds, k)}")
    job = build.Training(c)  # every training value checked; nothing is fitted
    build.num_threads(c.num_threads)
    # the training run's settings (world, warm-up, seed), with the states of this probe
    settings = dataclasses.replace(job.settings, m1=c.bounds.states, m2=1)
    learner = job.learner(settings=settings)
    t0 = time.perf_counter()
    with build.keys("", {"horizon": "horizon", "draws": "bounds.draws"}):
        dv = draw_values(learner, learner.start_states(1), c.bounds.draws, seed=c.seed)
    out = win_bounds(dv.values, dv.hand, dv.features)
    out.update(
        seconds=time.perf_counter() - t0,
        capped_legs=dv.capped_legs,
        value_hand_mean=float(dv.hand.mean()),
        value_best_action_mean=float(dv.values.mean(1).max(1).mean()),
        seed=c.seed,
        config=OmegaConf.to_container(cfg, resolve=True),
    )
    return out


def table(out: dict[str, Any]) -> str:
    """The bounds as Markdown."""
    rows = [
        f"{out['states']} states x {out['draws']} draws, seed {out['seed']}, {out['seconds']:.0f} s",
        f"mean value (drop in pose trace): hand {out['value_hand_mean']:.4f}, "
        f"best action per state {out['value_best_action_mean']:.4f}; capped legs {out['capped_legs']}",
        "",
        "| policy knows | win fraction |",
        "| --- | --- |",
        f"| the draw: landmarks and noise (per-draw oracle) | {out['per_draw_oracle']:.3f} |",
        f"| the state and the landmarks | {out['world_aware']:.3f} |",
        f"| the features only (best bandwidth) | {out['features_only']:.3f} |",
        f"| nothing: one action for every state | {out['one_action']:.3f} |",
        "",
        "| bandwidth h (features only) | win fraction |",
        "| --- | --- |",
    ]
    rows += [f"| {h:g} | {v:.3f} |" for h, v in out["features_only_by_h"].items()]
    return "\n".join(rows)


@hydra.main(version_base="1.3", config_path="../conf", config_name="win_bounds")
def main(cfg: DictConfig) -> None:
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        out = bounds(cfg)
    except ValueError as e:  # ConfigError: a bad value, named with its key
        print("error: " + " ".join(str(e).split()), file=sys.stderr)
        sys.exit(2)
    out["overrides"] = list(HydraConfig.get().overrides.task)
    atomic_write_json(run_dir / "bounds.json", out)
    log.info(
        "win-rate bounds over the hand controller, one leg: %s\n%s",
        " ".join(out["overrides"]) or "(defaults)",
        table(out),
    )
    log.info("wrote %s", run_dir / "bounds.json")


if __name__ == "__main__":
    main()
