"""How often can any one-step policy beat the hand controller? Nested bounds on the win rate.

    python train/win_bounds.py --states 1000 --draws 16 experiment=paper_one_step world.num_landmarks=0

Samples ``--states`` start states from PSDP's proposal distribution (the world of ``conf/psdp.yaml``
with the given overrides, the same ``key=value`` syntax as ``train/psdp.py``), runs each of the
``psdp.num_actions`` actions and the hand controller for one leg in ``--draws`` draws per state (common
random numbers within a draw), and prints the bounds of :mod:`torchslam.bounds`: the per-draw oracle,
a policy that knows the landmarks, a policy of the features alone (one row per bandwidth), and a single
action for every state. Only training-distribution states are used, never test trials. The states are
those step 1 of a training run with ``seed=--seed`` would sample (default 2: neither the training seed
0 nor the eval seed 1), ``psdp.warmup_extra`` hand legs included. Markdown on stdout, optionally JSON (``--json``).

Cost: ``states * draws * (num_actions + 1)`` legs (1000 x 16 x 161 = 2.6 M legs, about 6 min on one
core with the compiled filter).
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import json
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hydra import compose, initialize_config_dir  # noqa: E402
from omegaconf import OmegaConf  # noqa: E402

from torchslam.bounds import draw_values, win_bounds  # noqa: E402
from torchslam.config.sim import action_set, build_simulator, initial_pose_cov  # noqa: E402
from torchslam.psdp import PSDP  # noqa: E402

# train/psdp.py registers the config schemas and resolvers and owns the config checks: reuse them
_spec = importlib.util.spec_from_file_location("_train_psdp", ROOT / "train" / "psdp.py")
_train = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_train)


def run(states: int, draws: int, seed: int, overrides: list[str]) -> dict:
    """Compose the config, sample the states, run the draws; returns the bounds and what ran."""
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        # defaults first, so that an explicit override wins (and a horizon other than 1 is refused below)
        cfg = compose("psdp", overrides=[f"seed={seed}", "horizon=1", *overrides])
    _train.validate(cfg)
    seed = cfg.seed
    if cfg.num_threads > 0:
        torch.set_num_threads(cfg.num_threads)
    sim = build_simulator(
        world=cfg.world, noise=cfg.noise, sensor=cfg.sensor, controller=cfg.controller, filter=cfg.filter
    ).to(cfg.device)
    # the training run's settings (world, warm-up, seed), with the states and draws of this probe
    settings = dataclasses.replace(_train.psdp_settings(cfg), m1=states, m2=1)
    learner = PSDP(
        sim,
        action_set(cfg.actions, cfg.psdp.num_actions),
        settings,
        pose_cov=initial_pose_cov(cfg.filter),
        make_classifier=lambda t: None,  # nothing is fitted
        dtype=getattr(torch, cfg.dtype),
        device=cfg.device,
    )
    t0 = time.perf_counter()
    dv = draw_values(learner, learner.start_states(1), draws, seed=seed)
    out = win_bounds(dv.values, dv.hand, dv.features)
    out.update(
        seconds=time.perf_counter() - t0,
        capped_legs=dv.capped_legs,
        value_hand_mean=float(dv.hand.mean()),
        value_best_action_mean=float(dv.values.mean(1).max(1).mean()),
        overrides=list(overrides),
        seed=seed,
        config=OmegaConf.to_container(cfg, resolve=True),
    )
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--states", type=int, default=1000, help="start states N")
    ap.add_argument("--draws", type=int, default=16, help="draws R per state (>= 2)")
    ap.add_argument("--seed", type=int, default=2, help="seed of the states and the noise")
    ap.add_argument("--json", type=Path, help="also write the result here")
    ap.add_argument("overrides", nargs="*", help="config overrides, e.g. world.num_landmarks=0")
    args = ap.parse_args(argv)
    if args.states < 2:
        print(f"error: --states: must be >= 2, got {args.states}", file=sys.stderr)
        return 2
    if args.draws < 2:
        print(f"error: --draws: must be >= 2, got {args.draws}", file=sys.stderr)
        return 2
    try:
        out = run(args.states, args.draws, args.seed, args.overrides)
    except ValueError as e:  # includes the config checks of train/psdp.py
        print(f"error: {e}", file=sys.stderr)
        return 2

    print(f"win-rate bounds over the hand controller, one leg: {' '.join(args.overrides) or '(defaults)'}")
    print(f"{out['states']} states x {out['draws']} draws, seed {out['seed']}, {out['seconds']:.0f} s")
    print(
        f"mean value (drop in pose trace): hand {out['value_hand_mean']:.4f}, "
        f"best action per state {out['value_best_action_mean']:.4f}; capped legs {out['capped_legs']}"
    )
    print("\n| policy knows | win fraction |")
    print("| --- | --- |")
    print(f"| the draw: landmarks and noise (per-draw oracle) | {out['per_draw_oracle']:.3f} |")
    print(f"| the state and the landmarks | {out['world_aware']:.3f} |")
    print(f"| the features only (best bandwidth) | {out['features_only']:.3f} |")
    print(f"| nothing: one action for every state | {out['one_action']:.3f} |")
    print("\n| bandwidth h (features only) | win fraction |")
    print("| --- | --- |")
    for h, v in out["features_only_by_h"].items():
        print(f"| {h:g} | {v:.3f} |")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
