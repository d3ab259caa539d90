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
``example_trial.png`` and TensorBoard events in the Hydra run directory (``logs/eval/<date>_<time>_<checkpoint>_s<seed>``
unless ``hydra.run.dir=...``). Keys of metrics.json: docs/evaluation.md.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import sys
import time
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

import torchslam
from torchslam.config import build, cli
from torchslam.config import evaluate as schema
from torchslam.evaluation import eval_seeds, evaluate, sample_trials, trial_arrays, verdict
from torchslam.policy.io import atomic_write_bytes, atomic_write_json, npz_bytes
from torchslam.runs import RunExistsError, check_evaluation_dir, discard_unused, flatten, hparams

log = logging.getLogger("evaluate")
schema.register()


def run(cfg: DictConfig, run_dir: Path) -> dict:
    """Evaluate as ``cfg`` says and write the files to ``run_dir``; returns the metrics."""
    t_start = time.perf_counter()
    # 1. the checkpoints and the effective simulator config, every value checked before any work
    check_evaluation_dir(run_dir, overwrite=bool(cfg.overwrite))  # before the checkpoints are loaded
    job = build.Evaluation(cfg)
    ev, sides, ckpt = job.cfg, job.sides, job.checkpoints

    # 2. seeding and the evaluation: every side on the same trials and noise stream
    build.num_threads(ev.num_threads)
    torch.manual_seed(ev.seed)
    seeds = eval_seeds(ev.seed)
    log.info(
        "evaluate %s: %d trials x %d waypoints, %d landmarks, iterate=%s -> %s",
        " vs ".join([ev.checkpoint] + ([ev.baseline] if "baseline" in sides else []) + ["hand"]),
        ev.eval.trials,
        ev.eval.waypoints,
        job.world.num_landmarks,
        ev.eval.iterate,
        run_dir,
    )
    trials = sample_trials(job.trials, pose_cov=job.pose_cov, seed=ev.seed, dtype=job.dtype).to(
        device=job.device
    )
    pairs = [("rl", "hand")] + ([("rl", "baseline"), ("baseline", "hand")] if "baseline" in sides else [])
    results, summary = evaluate(
        job.sim.to(job.device),
        sides,
        trials,
        num_legs=ev.eval.waypoints,
        noise_seed=seeds["noise"],
        world_size=job.world.size,
        iterate=ev.eval.iterate,
        record=ev.plot.enabled,
        pairs=tuple(pairs),
        corridor_width=job.corridor_width,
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
            "effective": schema.as_plain(job.sim_cfg),
            "evaluation": schema.resolved_evaluation(cfg, job.sim_cfg),
            "overrides": list(HydraConfig.get().overrides.task) if HydraConfig.initialized() else [],
        },
        torchslam_version=torchslam.__version__,
        torch_version=torch.__version__,
        dtype=ev.dtype,
        device=str(job.device),
        wall_seconds=time.perf_counter() - t_start,
    )
    atomic_write_json(run_dir / "metrics.json", metrics)
    atomic_write_bytes(run_dir / "trials.npz", npz_bytes(trial_arrays(trials, results)))
    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(str(run_dir / "tb"))
    writer.add_text("config", "```\n" + json.dumps(metrics["config"], indent=1, default=str) + "\n```", 0)
    # one number per run: in the HParams tab, comparable across the runs of a sweep (not single-point curves)
    point = {
        "eval/" + k.replace(".", "/"): v
        for k, v in flatten({k: summary[k] for k in ("win_rate", *sides)}).items()
        if isinstance(v, (int, float)) and ".per_leg" not in k and ".per_leg_sem" not in k
    }
    setting = {"checkpoint": ev.checkpoint, "baseline": ev.baseline, "seed": ev.seed}
    setting.update(hparams({"eval": dataclasses.asdict(ev.eval), **schema.as_plain(job.sim_cfg)}))
    writer.add_hparams(setting, point, run_name=".")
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
                size=job.world.size,
                titles=(f"{labels[0]} (trial {b})", "hand"),
                ellipse_every=ev.plot.ellipse_every,
            ),
        }
        for name, fig in figures.items():
            fig.savefig(run_dir / f"{name}.png", dpi=ev.plot.dpi)
            writer.add_image(f"eval/{name}", figure_to_array(fig), 0, dataformats="HWC")
    writer.close()

    # 4. the verdict in a few lines
    for line in verdict(summary, list(sides)):
        log.info("  %s", line)
    log.info("done in %.1f s: %s", time.perf_counter() - t_start, run_dir / "metrics.json")
    return metrics


@hydra.main(version_base="1.3", config_path="../conf", config_name="evaluate")
def main(cfg: DictConfig) -> None:
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        run(cfg, run_dir)
    except RunExistsError as e:
        print(f"error: hydra.run.dir: {e}; choose a new hydra.run.dir or add overwrite=true", file=sys.stderr)
        sys.exit(2)
    except ValueError as e:  # ConfigError: a bad value, named with its key
        print("error: " + " ".join(str(e).split()), file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        print("interrupted: nothing was written", file=sys.stderr)
        sys.exit(130)
    finally:
        discard_unused(run_dir)  # a launch refused before any work leaves no empty run directory


if __name__ == "__main__":
    cli.refuse_bad_choices(sys.argv[1:], Path(__file__).resolve().parents[1] / "conf", "evaluate")
    main()
