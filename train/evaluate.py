#!/usr/bin/env python
"""Evaluate a learned policy against the hand controller on the same trials (Kollar & Roy Figs. 3, 5).

    python train/evaluate.py checkpoint=logs/psdp/<run> eval.trials=300 eval.waypoints=4 seed=1
    python train/evaluate.py checkpoint=<run> world.num_landmarks=40 noise.sigma_theta=0.1
    python train/evaluate.py checkpoint=hand                                # CRN check: win rates exactly 0
    python train/evaluate.py checkpoint=<4-step run> baseline=<1-step run>  # C6: policy vs policy
    python train/evaluate.py -m eval_experiment=fig3 checkpoint=<1-step run>

Reads top to bottom: config and validation (before any work), the effective simulator config (the
checkpoint's training config, overridden key by key by presets and the command line), seeding, the trials
and the evaluation (torchslam.evaluation), then the files: ``metrics.json``, ``trials.npz``,
``summary.png``, ``example_trial.png`` and TensorBoard events in ``tb/``, all in the Hydra run directory
(``logs/eval/<date>_<time>`` unless ``hydra.run.dir=...``). Keys of metrics.json: docs/results.md.
"""

from __future__ import annotations

import io
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import hydra
import numpy as np
import torch
from hydra.core.hydra_config import HydraConfig
from hydra.utils import to_absolute_path
from omegaconf import DictConfig, OmegaConf

import torchslam
from torchslam.config import evaluate as schema
from torchslam.config.sim import build_simulator, check_device, initial_pose_cov
from torchslam.evaluation import TrialSettings, eval_seeds, evaluate, flatten, sample_trials
from torchslam.policy.io import PolicyFileError, atomic_write_bytes, atomic_write_json, read_manifest
from torchslam.psdp import Policy

schema.register()
EXIT_BAD_CONFIG = 2


class ConfigError(ValueError):
    """A config value that cannot run; its message names the field and the value."""


class Side:
    """One side of the comparison: a loaded checkpoint or the hand controller."""

    def __init__(self, field: str, spec: str, dtype: torch.dtype, device: str) -> None:
        self.field, self.spec = field, str(spec)
        self.policy: Policy | None = None
        self.manifest: dict[str, Any] | None = None
        self.path: Path | None = None
        self.policy_dir: Path | None = None
        if self.spec == schema.HAND:
            return
        path = self.path = Path(to_absolute_path(self.spec))
        if not path.is_dir():
            raise ConfigError(f"{field}: not a directory (a PSDP run directory or 'hand'), got {self.spec}")
        try:
            self.policy_dir, self.manifest = read_manifest(path)
            self.policy = torchslam.load_policy(path, device=device, dtype=dtype)
        except (PolicyFileError, KeyError, ValueError) as e:
            raise ConfigError(f"{field}: {e}") from None

    @property
    def training_seed(self) -> int | None:
        return None if self.manifest is None else self.manifest.get("config", {}).get("seed")

    def describe(self) -> dict[str, Any]:
        if self.policy is None:
            return {"controller": "hand"}
        return {
            "controller": "learned",
            "checkpoint": str(self.path),
            "policy_dir": str(self.policy_dir),
            "policy": self.manifest.get("policy"),
            "horizon": self.policy.horizon,
            "num_actions": int(self.policy.actions.shape[0]),
            "complete": self.manifest.get("complete"),
        }


# 1. config validation (before any expensive work) ---------------------------------------------------------
def validate(cfg: DictConfig) -> None:
    def need(cond: bool, msg: str) -> None:
        if not cond:
            raise ConfigError(msg)

    need(
        not OmegaConf.is_missing(cfg, "checkpoint"),
        "checkpoint: required (a PSDP run directory or 'hand'), got ???",
    )
    need(
        not (cfg.eval.require_baseline and cfg.baseline == schema.HAND),
        f"baseline: this preset compares two checkpoints (eval.require_baseline=true), got {cfg.baseline}",
    )
    ev = cfg.eval
    need(ev.trials >= 1, f"eval.trials: must be an integer >= 1, got {ev.trials}")
    need(ev.waypoints >= 1, f"eval.waypoints: must be an integer >= 1, got {ev.waypoints}")
    need(
        ev.iterate in ("receding", "restart"),
        f"eval.iterate: must be 'receding' or 'restart', got {ev.iterate}",
    )
    need(
        0 <= cfg.plot.example_trial < ev.trials,
        f"plot.example_trial: must be in [0, eval.trials = {ev.trials}), got {cfg.plot.example_trial}",
    )
    need(cfg.plot.ellipse_every >= 0, f"plot.ellipse_every: must be >= 0, got {cfg.plot.ellipse_every}")
    need(cfg.dtype in ("float32", "float64"), f"dtype: must be float32 or float64, got {cfg.dtype}")
    try:
        check_device(cfg.device)
    except ValueError as e:
        need(False, str(e))
    need(cfg.num_threads >= 0, f"num_threads: must be >= 0, got {cfg.num_threads}")


def check_seed(cfg: DictConfig, sides: list[Side]) -> None:
    for s in sides:
        if s.training_seed is not None and cfg.seed == s.training_seed and not cfg.eval.allow_train_seed:
            raise ConfigError(
                f"seed: {cfg.seed} equals the training seed of {s.field} {s.spec}; choose another eval seed "
                "(or eval.allow_train_seed=true)"
            )


def check_finite(sim_cfg: dict[str, Any]) -> None:
    for group, node in sim_cfg.items():
        for k, v in vars(node).items():
            if isinstance(v, float) and not math.isfinite(v):
                raise ConfigError(f"{group}.{k}: must be finite, got {v}")


@hydra.main(version_base="1.3", config_path="../conf", config_name="evaluate")
def main(cfg: DictConfig) -> None:
    t_start = time.perf_counter()
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    dtype = torch.float32 if cfg.dtype == "float32" else torch.float64
    try:
        validate(cfg)
        rl = Side("checkpoint", cfg.checkpoint, dtype, str(cfg.device))
        base = Side("baseline", cfg.baseline, dtype, str(cfg.device))
        check_seed(cfg, [rl, base])
        # 2. the effective simulator config: the checkpoint's training values, then every key set here
        owner = rl if rl.manifest is not None else base
        training = None if owner.manifest is None else owner.manifest.get("config")
        sim_cfg = schema.effective_sim_config(training, {g: cfg[g] for g in schema.SIM_GROUPS})
        check_finite(sim_cfg)
        sim = build_simulator(**sim_cfg)
        pose_cov = initial_pose_cov(sim_cfg["filter"])
        w = sim_cfg["world"]
        sides = {"rl": rl.policy}
        if base.policy is not None:
            sides["baseline"] = base.policy
        sides["hand"] = None
        window = max([1] + [p.horizon for p in sides.values() if p is not None])
        settings = TrialSettings(
            trials=cfg.eval.trials,
            waypoints=cfg.eval.waypoints,
            window=window,
            size=w.size,
            num_landmarks=w.num_landmarks,
            min_travel=w.min_travel,
            max_travel=w.max_travel,
            margin=w.start_margin,
        )
    except ValueError as e:
        print("error: " + " ".join(str(e).split()), file=sys.stderr)
        sys.exit(EXIT_BAD_CONFIG)

    # 3. seeding and the evaluation: every side on the same trials and noise stream
    if cfg.num_threads > 0:
        torch.set_num_threads(cfg.num_threads)
    torch.manual_seed(cfg.seed)
    device = torch.device(cfg.device)
    seeds = eval_seeds(cfg.seed)
    names = {"rl": rl.spec, "baseline": base.spec, "hand": "hand"}
    print(
        f"evaluate {' vs '.join(names[k] for k in sides)}: {cfg.eval.trials} trials x {cfg.eval.waypoints} "
        f"waypoints, {w.num_landmarks} landmarks, iterate={cfg.eval.iterate} -> {run_dir}"
    )
    sys.stdout.flush()
    trials = sample_trials(settings, pose_cov=pose_cov, seed=cfg.seed, dtype=dtype)
    trials = type(trials)(
        trials.true_pose.to(device),
        type(trials.belief)(*(x.to(device) for x in trials.belief)),
        trials.landmarks.to(device),
        trials.waypoints.to(device),
    )
    sim = sim.to(device)
    pairs = [("rl", "hand")] + ([("rl", "baseline"), ("baseline", "hand")] if "baseline" in sides else [])
    results, summary = evaluate(
        sim,
        sides,
        trials,
        num_legs=cfg.eval.waypoints,
        noise_seed=seeds["noise"],
        iterate=cfg.eval.iterate,
        record=bool(cfg.plot.enabled),
        pairs=tuple(pairs),
    )
    if "baseline" in sides:
        summary["win_rate_vs_baseline"] = dict(summary["comparisons"]["rl_vs_baseline"]["win_rate"])

    # 4. files: metrics.json, trials.npz, figures, TensorBoard
    metrics = dict(summary)
    desc = {"rl": rl.describe(), "baseline": base.describe(), "hand": {"controller": "hand"}}
    metrics.update(
        key_format="nested: the dotted name win_rate.pose_trace is metrics['win_rate']['pose_trace']",
        sides={k: desc[k] for k in sides},
        seeds={
            "eval": int(cfg.seed),
            "trials": seeds["trials"],
            "lookahead": seeds["lookahead"],
            "noise": seeds["noise"],
            "training": {"checkpoint": rl.training_seed, "baseline": base.training_seed},
        },
        config={
            "training": None if rl.manifest is None else rl.manifest.get("config"),
            "baseline_training": None if base.manifest is None else base.manifest.get("config"),
            "effective": schema.as_plain(sim_cfg),
            "evaluation": OmegaConf.to_container(cfg, resolve=True),
            "overrides": list(HydraConfig.get().overrides.task),
        },
        torchslam_version=torchslam.__version__,
        torch_version=torch.__version__,
        dtype=cfg.dtype,
        device=str(cfg.device),
        wall_seconds=time.perf_counter() - t_start,
    )
    atomic_write_json(run_dir / "metrics.json", metrics)
    arrays: dict[str, np.ndarray] = {
        "start_pose": trials.true_pose.double().cpu().numpy(),
        "waypoints": trials.waypoints.double().cpu().numpy(),
        "landmarks": trials.landmarks.double().cpu().numpy(),
    }
    for side, res in results.items():
        for m, v in res.per_trial.items():
            arrays[f"{side}/{m}"] = v
        for m, v in res.per_leg.items():
            arrays[f"{side}/per_leg/{m}"] = v
        arrays[f"{side}/reached"] = res.reached
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    atomic_write_bytes(run_dir / "trials.npz", buf.getvalue())

    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(str(run_dir / "tb"))
    writer.add_text("config", "```\n" + json.dumps(metrics["config"], indent=1, default=str) + "\n```", 0)
    flat = flatten({k: summary[k] for k in ("win_rate", *sides)})
    for k, v in flat.items():
        if isinstance(v, (int, float)) and ".per_leg" not in k:
            writer.add_scalar("eval/" + k.replace(".", "/"), v, 0)
    for side in sides:
        for m, vals in summary[side]["per_leg"].items():
            for n, v in enumerate(vals):
                writer.add_scalar(f"eval/per_leg/{side}/{m}", v, n + 1)
    for m, vals in summary["comparisons"]["rl_vs_hand"]["per_leg_win_rate"].items():
        for n, v in enumerate(vals):
            writer.add_scalar(f"eval/per_leg/win_rate/{m}", v, n + 1)
    if cfg.plot.enabled:
        from torchslam.plotting.evaluation import episode_pair, plot_summary
        from torchslam.plotting.trajectories import figure_to_array, plot_episode_pairs

        labels = [("learned" if k == "rl" else k) for k in sides]
        if rl.policy is None:
            labels[0] = "hand (as rl)"
        fig = plot_summary(summary, sides=list(sides), labels=labels)
        fig.savefig(run_dir / "summary.png", dpi=cfg.plot.dpi)
        writer.add_image("eval/summary", figure_to_array(fig), 0, dataformats="HWC")
        b = int(cfg.plot.example_trial)
        ep = episode_pair(trials, results, b, landmark_ellipses=bool(cfg.plot.landmark_ellipses))
        fig = plot_episode_pairs(
            [ep],
            size=w.size,
            titles=(f"{labels[0]} (trial {b})", "hand"),
            ellipse_every=cfg.plot.ellipse_every,
        )
        fig.savefig(run_dir / "example_trial.png", dpi=cfg.plot.dpi)
        writer.add_image("eval/example_trial", figure_to_array(fig), 0, dataformats="HWC")
    writer.close()

    # 5. the verdict in a few lines
    def line(side: str) -> str:
        s = summary[side]
        return (
            f"  {side:8s} pose trace {s['pose_trace']:.4f} +- {s['sem']['pose_trace']:.4f}, map trace "
            f"{s['map_trace']:.4f} +- {s['sem']['map_trace']:.4f}, SSE {s['map_sse']:.4f}, path ratio "
            f"{s['path_length_ratio']:.3f}, max turn {s['max_abs_turn_rad']:.3f} rad, "
            f"pose NEES {s['pose_nees']:.1f}, {s['capped_legs']} capped legs"
        )

    for side in sides:
        print(line(side))
    for name, c in summary["comparisons"].items():
        wr = ", ".join(f"{m} {v:.3f}" for m, v in c["win_rate"].items())
        print(f"  win rate {name}: {wr}")
    print(f"done in {time.perf_counter() - t_start:.1f} s: {run_dir / 'metrics.json'}")


if __name__ == "__main__":
    main()
