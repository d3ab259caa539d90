#!/usr/bin/env python
"""Evaluate a learned policy against the hand controller on the same trials (Kollar & Roy Figs. 3, 5).

    python train/evaluate.py checkpoint=logs/psdp/<run> eval.trials=300 eval.waypoints=4 seed=1
    python train/evaluate.py checkpoint=<run> world.num_landmarks=40 noise.sigma_theta=0.1
    python train/evaluate.py checkpoint=hand                                # CRN check: win rates exactly 0
    python train/evaluate.py checkpoint=<4-step run> baseline=<1-step run>  # C6: policy vs policy
    python train/evaluate.py -m eval_experiment=fig3 checkpoint=<1-step run>

Reads top to bottom: open the checkpoints (``torchslam.runs.Checkpoint``), build the simulator from the
effective config (the checkpoint's training config, overridden key by key by presets and the command
line; every value checked before any work), sample the trials and run every side on them
(``torchslam.evaluation``), then write ``metrics.json``, ``trials.npz``, ``summary.png``,
``example_trial.png`` and TensorBoard events in the Hydra run directory (``logs/eval/<date>_<time>``
unless ``hydra.run.dir=...``). Keys of metrics.json: docs/evaluation.md.
"""

from __future__ import annotations

import json
import logging
import sys
import time
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from hydra.utils import to_absolute_path
from omegaconf import DictConfig, OmegaConf

import torchslam
from torchslam.config import build
from torchslam.config import evaluate as schema
from torchslam.evaluation import eval_seeds, evaluate, sample_trials, trial_arrays
from torchslam.policy.io import PolicyFileError, atomic_write_bytes, atomic_write_json, npz_bytes
from torchslam.runs import Checkpoint, flatten

log = logging.getLogger("evaluate")
schema.register()


def open_side(key: str, spec: str, dtype: torch.dtype, device: torch.device) -> Checkpoint | None:
    """The checkpoint named by ``key`` (``checkpoint`` / ``baseline``), or ``None`` for the hand controller."""
    if spec == schema.HAND:
        return None
    path = Path(to_absolute_path(spec))
    if not path.is_dir():
        raise build.ConfigError(f"{key}: not a directory (a PSDP run directory or 'hand'), got {spec}")
    try:
        return Checkpoint.open(path, device=str(device), dtype=dtype)
    except PolicyFileError as e:
        raise build.ConfigError(f"{key}: {e}") from None


def run(cfg: DictConfig, run_dir: Path) -> dict:
    """Evaluate as ``cfg`` says and write the files to ``run_dir``; returns the metrics."""
    t_start = time.perf_counter()
    # 1. the checkpoints and the effective simulator config, every value checked
    ev, overrides = schema.split(cfg)
    build.check_eval(ev)
    dtype, device = build.dtype(ev.dtype), build.device(ev.device)
    ckpt = {
        "rl": open_side("checkpoint", ev.checkpoint, dtype, device),
        "baseline": open_side("baseline", ev.baseline, dtype, device),
    }
    if ev.eval.require_baseline and ckpt["baseline"] is None:
        raise build.ConfigError(
            f"baseline: this preset compares two checkpoints (eval.require_baseline=true), got {ev.baseline}"
        )
    for key, c in (("checkpoint", ckpt["rl"]), ("baseline", ckpt["baseline"])):
        if c is not None and c.training_seed == ev.seed and not ev.eval.allow_train_seed:
            raise build.ConfigError(
                f"seed: {ev.seed} equals the training seed of {key} {c.path}; choose another eval seed (or eval.allow_train_seed=true)"
            )
    owner = ckpt["rl"] or ckpt["baseline"]
    sim_cfg = schema.effective_sim_config(None if owner is None else owner.config, overrides)
    sim = build.simulator(**{g: sim_cfg[g] for g in ("noise", "sensor", "controller", "filter")})
    world = build.world_settings(sim_cfg["world"])
    sides = {"rl": None if ckpt["rl"] is None else ckpt["rl"].policy}
    if ckpt["baseline"] is not None:
        sides["baseline"] = ckpt["baseline"].policy
    sides["hand"] = None
    settings = build.trial_settings(
        ev, world, window=max([1] + [p.horizon for p in sides.values() if p is not None])
    )

    # 2. seeding and the evaluation: every side on the same trials and noise stream
    build.num_threads(ev.num_threads)
    torch.manual_seed(ev.seed)
    seeds = eval_seeds(ev.seed)
    log.info(
        "evaluate %s: %d trials x %d waypoints, %d landmarks, iterate=%s -> %s",
        " vs ".join([ev.checkpoint] + ([ev.baseline] if "baseline" in sides else []) + ["hand"]),
        ev.eval.trials,
        ev.eval.waypoints,
        world.num_landmarks,
        ev.eval.iterate,
        run_dir,
    )
    trials = sample_trials(
        settings, pose_cov=build.pose_cov(sim_cfg["filter"]), seed=ev.seed, dtype=dtype
    ).to(device=device)
    pairs = [("rl", "hand")] + ([("rl", "baseline"), ("baseline", "hand")] if "baseline" in sides else [])
    results, summary = evaluate(
        sim.to(device),
        sides,
        trials,
        num_legs=ev.eval.waypoints,
        noise_seed=seeds["noise"],
        iterate=ev.eval.iterate,
        record=ev.plot.enabled,
        pairs=tuple(pairs),
    )
    if "baseline" in sides:
        summary["win_rate_vs_baseline"] = dict(summary["comparisons"]["rl_vs_baseline"]["win_rate"])

    # 3. files: metrics.json, trials.npz, TensorBoard, figures
    def seed_of(c):
        return None if c is None else c.training_seed

    metrics = dict(summary)
    metrics.update(
        key_format="nested: the dotted name win_rate.pose_trace is metrics['win_rate']['pose_trace']",
        sides={k: ({"controller": "hand"} if ckpt.get(k) is None else ckpt[k].describe()) for k in sides},
        seeds={
            **seeds,
            "eval": ev.seed,
            "training": {"checkpoint": seed_of(ckpt["rl"]), "baseline": seed_of(ckpt["baseline"])},
        },
        config={
            "training": None if ckpt["rl"] is None else ckpt["rl"].config,
            "baseline_training": None if ckpt["baseline"] is None else ckpt["baseline"].config,
            "effective": schema.as_plain(sim_cfg),
            "evaluation": OmegaConf.to_container(cfg, resolve=True),
            "overrides": list(HydraConfig.get().overrides.task) if HydraConfig.initialized() else [],
        },
        torchslam_version=torchslam.__version__,
        torch_version=torch.__version__,
        dtype=ev.dtype,
        device=str(device),
        wall_seconds=time.perf_counter() - t_start,
    )
    atomic_write_json(run_dir / "metrics.json", metrics)
    atomic_write_bytes(run_dir / "trials.npz", npz_bytes(trial_arrays(trials, results)))
    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(str(run_dir / "tb"))
    writer.add_text("config", "```\n" + json.dumps(metrics["config"], indent=1, default=str) + "\n```", 0)
    for k, v in flatten({k: summary[k] for k in ("win_rate", *sides)}).items():
        if isinstance(v, (int, float)) and ".per_leg" not in k:
            writer.add_scalar("eval/" + k.replace(".", "/"), v, 0)
    per_leg = {f"{side}/{m}": vals for side in sides for m, vals in summary[side]["per_leg"].items()}
    per_leg.update(
        {f"win_rate/{m}": v for m, v in summary["comparisons"]["rl_vs_hand"]["per_leg_win_rate"].items()}
    )
    for name, vals in per_leg.items():
        for n, v in enumerate(vals):
            writer.add_scalar(f"eval/per_leg/{name}", v, n + 1)
    if ev.plot.enabled:
        from torchslam.plotting.evaluation import episode_pair, plot_summary
        from torchslam.plotting.trajectories import figure_to_array, plot_episode_pairs

        labels = [("learned" if k == "rl" else k) for k in sides]
        labels[0] = labels[0] if sides["rl"] is not None else "hand (as rl)"
        b = ev.plot.example_trial
        ep = episode_pair(trials, results, b, landmark_ellipses=ev.plot.landmark_ellipses)
        figures = {
            "summary": plot_summary(summary, sides=list(sides), labels=labels),
            "example_trial": plot_episode_pairs(
                [ep],
                size=world.size,
                titles=(f"{labels[0]} (trial {b})", "hand"),
                ellipse_every=ev.plot.ellipse_every,
            ),
        }
        for name, fig in figures.items():
            fig.savefig(run_dir / f"{name}.png", dpi=ev.plot.dpi)
            writer.add_image(f"eval/{name}", figure_to_array(fig), 0, dataformats="HWC")
    writer.close()

    # 4. the verdict in a few lines
    for side in sides:
        s = summary[side]
        log.info(
            "  %-8s pose trace %.4f +- %.4f, map trace %.4f +- %.4f, SSE %.4f, path ratio %.3f, max turn %.3f rad, pose NEES %.1f, %d capped legs",
            side,
            s["pose_trace"],
            s["sem"]["pose_trace"],
            s["map_trace"],
            s["sem"]["map_trace"],
            s["map_sse"],
            s["path_length_ratio"],
            s["max_abs_turn_rad"],
            s["pose_nees"],
            s["capped_legs"],
        )
    for name, c in summary["comparisons"].items():
        log.info("  win rate %s: %s", name, ", ".join(f"{m} {v:.3f}" for m, v in c["win_rate"].items()))
    log.info("done in %.1f s: %s", time.perf_counter() - t_start, run_dir / "metrics.json")
    return metrics


@hydra.main(version_base="1.3", config_path="../conf", config_name="evaluate")
def main(cfg: DictConfig) -> None:
    try:
        run(cfg, Path(HydraConfig.get().runtime.output_dir))
    except ValueError as e:  # ConfigError: a bad value, named with its key
        print("error: " + " ".join(str(e).split()), file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        print("interrupted: nothing was written", file=sys.stderr)
        sys.exit(130)


if __name__ == "__main__":
    main()
