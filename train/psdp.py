#!/usr/bin/env python
"""Train a non-stationary spline policy by PSDP (Kollar & Roy 2006, Fig. 2).

    python train/psdp.py policy=svm horizon=4
    python train/psdp.py policy=mlp horizon=1 psdp.m1=200
    python train/psdp.py -m noise.sigma_theta=0.05,0.5 horizon=1
    python train/psdp.py experiment=paper_four_step

Reads top to bottom: config and validation, seeding, the simulator and the action set, the algorithm
(torchslam.psdp.PSDP), then logging (policy files + manifest, TensorBoard) and example trajectories.
Everything goes to the Hydra run directory (``logs/psdp/...`` unless ``hydra.run.dir=...``).
"""

from __future__ import annotations

import logging
import math
import os
import random
import resource
import sys
import time
from pathlib import Path

import hydra
import numpy as np
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

import torchslam
from torchslam.config import psdp as schema
from torchslam.config.sim import action_set, build_simulator, check_device, initial_pose_cov
from torchslam.evaluation import TrialSettings, run_side, sample_trials
from torchslam.policy import MLPClassifier, SVMClassifier
from torchslam.policy.io import (
    MANIFEST,
    PolicyFileError,
    atomic_write_bytes,
    atomic_write_json,
    load_classifier,
    npz_bytes,
    read_manifest,
    save_step,
    sha256,
)
from torchslam.psdp import PSDP, PSDPSettings, StepData, cross_validate, derive_seed

log = logging.getLogger("psdp")
schema.register()
# a unique id per launch, for .hydra/<launch_id>/ (see conf/psdp.yaml)
OmegaConf.register_new_resolver(
    "launch_id", lambda: time.strftime("%Y-%m-%d_%H-%M-%S") + f"_{os.getpid()}", use_cache=True, replace=True
)
# config keys that may differ between a run and its resumption (they do not change the policy)
RESUME_FREE_KEYS = {"resume", "num_threads", "log_every_s", "example_episodes"}


class ConfigError(ValueError):
    """A config value that cannot run; its message names the field and the value."""


# 1. config validation (before any expensive work) ---------------------------------------------------------
def validate(cfg: DictConfig) -> None:
    def need(cond: bool, msg: str) -> None:
        if not cond:
            raise ConfigError(msg)

    need(
        isinstance(cfg.horizon, int) and cfg.horizon >= 1,
        f"horizon: must be an integer >= 1, got {cfg.horizon}",
    )
    for k in ("m1", "m2", "num_actions", "chunk_size"):
        v = cfg.psdp[k]
        need(isinstance(v, int) and v >= 1, f"psdp.{k}: must be an integer >= 1, got {v}")
    need(
        cfg.psdp.cv_folds == 0 or cfg.psdp.cv_folds >= 2,
        f"psdp.cv_folds: must be 0 or >= 2, got {cfg.psdp.cv_folds}",
    )
    need(cfg.dtype in ("float32", "float64"), f"dtype: must be float32 or float64, got {cfg.dtype}")
    need(
        cfg.reward.metric in ("trace", "det"),
        f"reward.metric: must be 'trace' or 'det', got {cfg.reward.metric}",
    )
    try:
        check_device(cfg.device)
    except ValueError as e:
        need(False, str(e))
    for group in ("noise", "sensor", "controller", "world"):
        for k, v in cfg[group].items():
            if isinstance(v, float):
                need(math.isfinite(v), f"{group}.{k}: must be finite, got {v}")
    need(cfg.world.num_landmarks >= 0, f"world.num_landmarks: must be >= 0, got {cfg.world.num_landmarks}")
    for k in ("sigma_trans", "sigma_theta", "floor_trans", "floor_theta"):
        need(cfg.noise[k] >= 0, f"noise.{k}: must be >= 0, got {cfg.noise[k]}")
    for k in ("sigma_range", "sigma_bearing", "max_range"):
        need(cfg.sensor[k] > 0, f"sensor.{k}: must be > 0, got {cfg.sensor[k]}")
    need(cfg.world.size > 0, f"world.size: must be > 0, got {cfg.world.size}")
    need(cfg.controller.max_steps >= 1, f"controller.max_steps: must be >= 1, got {cfg.controller.max_steps}")
    need(cfg.num_threads >= 0, f"num_threads: must be >= 0, got {cfg.num_threads}")


def psdp_settings(cfg: DictConfig) -> PSDPSettings:
    """The learner's settings from a composed ``conf/psdp.yaml`` (raises ValueError on a bad value)."""
    return PSDPSettings(
        horizon=cfg.horizon,
        m1=cfg.psdp.m1,
        m2=cfg.psdp.m2,
        chunk_size=cfg.psdp.chunk_size,
        metric=cfg.reward.metric,
        size=cfg.world.size,
        num_landmarks=cfg.world.num_landmarks,
        min_travel=cfg.world.min_travel,
        max_travel=cfg.world.max_travel,
        margin=cfg.world.start_margin,
        seed=cfg.seed,
        labels=cfg.psdp.labels,
        label_bandwidth=cfg.psdp.label_bandwidth,
        warmup=cfg.psdp.warmup,
        warmup_extra=cfg.psdp.warmup_extra,
    )


def make_classifier_factory(cfg: DictConfig, num_actions: int):
    p = cfg.policy
    if p.name == "svm":
        return lambda t: SVMClassifier(C=p.C, gamma=p.gamma, standardize=p.standardize)
    if p.name == "mlp":
        return lambda t: MLPClassifier(
            num_actions,
            hidden=tuple(p.hidden),
            epochs=p.epochs,
            lr=p.lr,
            batch_size=p.batch_size,
            weight_decay=p.weight_decay,
            soft_labels=p.soft_labels,
            temperature=p.temperature,
            seed=derive_seed(cfg.seed, "mlp", t),
            device=str(cfg.device),
        )
    raise ConfigError(f"policy.name: unknown policy {p.name}")


def _flatten(d, prefix=""):
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def config_differences(saved: dict, current: dict) -> list[str]:
    """Dotted keys whose values differ between two resolved configs (ignoring RESUME_FREE_KEYS)."""
    a, b = _flatten(saved), _flatten(current)
    keys = sorted(set(a) | set(b))
    return [
        k
        for k in keys
        if k.split(".")[0] not in RESUME_FREE_KEYS and a.get(k, "<absent>") != b.get(k, "<absent>")
    ]


def resume_state(policy_dir: Path, resolved: dict, cfg: DictConfig):
    """``(manifest, classifiers pi_{t+1..T})`` of an existing run, or ``(None, [])`` for a new one.

    Raises ConfigError when the directory holds a run and ``resume`` is false, or when the saved config
    differs from the current one.
    """
    mpath = policy_dir / MANIFEST
    if not mpath.exists():
        return None, []
    if not cfg.resume:
        raise ConfigError(
            f"hydra.run.dir: {policy_dir.parent} already holds a PSDP run; add resume=true to continue it "
            f"or choose a new hydra.run.dir (nothing was overwritten)"
        )
    _, manifest = read_manifest(policy_dir.parent)
    diff = config_differences(manifest["config"], resolved)
    if diff:
        shown = ", ".join(
            f"{k} (saved {_flatten(manifest['config']).get(k)!r}, now {_flatten(resolved).get(k)!r})"
            for k in diff[:6]
        )
        raise ConfigError(f"resume: config differs from the saved run in {len(diff)} key(s): {shown}")
    done, clfs = [], []
    for t in range(cfg.horizon, 0, -1):  # completed steps run from T downwards
        if str(t) not in manifest["steps"]:
            break
        clfs.insert(0, load_classifier(policy_dir, manifest["steps"][str(t)], str(cfg.device)))
        done.append(t)
    manifest["steps"] = {str(t): manifest["steps"][str(t)] for t in done}  # a partial step is redone
    return manifest, clfs


@hydra.main(version_base="1.3", config_path="../conf", config_name="psdp")
def main(cfg: DictConfig) -> None:
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        validate(cfg)
        sim = build_simulator(
            world=cfg.world, noise=cfg.noise, sensor=cfg.sensor, controller=cfg.controller, filter=cfg.filter
        )
        pose_cov = initial_pose_cov(cfg.filter)
        settings = psdp_settings(cfg)
        make = make_classifier_factory(cfg, cfg.psdp.num_actions)
        actions = action_set(cfg.actions, cfg.psdp.num_actions)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)

    # 2. seeding: one seed drives torch, numpy, python and (through derived seeds) every sampler
    random.seed(cfg.seed)
    np.random.seed(cfg.seed % 2**32)
    torch.manual_seed(cfg.seed)
    if cfg.num_threads > 0:
        torch.set_num_threads(cfg.num_threads)
    dtype = getattr(torch, cfg.dtype)
    device = torch.device(cfg.device)
    sim = sim.to(device)

    resolved = OmegaConf.to_container(cfg, resolve=True)
    policy_dir = run_dir / "policy"
    try:
        manifest, learned = resume_state(policy_dir, resolved, cfg)
    except (ConfigError, PolicyFileError) as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
    if manifest is not None and manifest.get("complete"):
        print(f"{run_dir}: the run is already complete ({cfg.horizon} steps); nothing to do")
        return

    from torch.utils.tensorboard import SummaryWriter

    tb_dir = run_dir / "tb"
    writer = SummaryWriter(str(tb_dir))  # a new events file per launch: a resumed run appends
    if manifest is None:
        writer.add_text("hparams", "```\n" + OmegaConf.to_yaml(cfg, resolve=True) + "\n```", 0)
        atomic_write_bytes(run_dir / "config.yaml", OmegaConf.to_yaml(cfg, resolve=True).encode())
        manifest = {
            "format": 1,
            "torchslam_version": torchslam.__version__,
            "torch_version": torch.__version__,
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "horizon": cfg.horizon,
            "policy": cfg.policy.name,
            "features": "robot-frame polar coordinates of the next K=horizon waypoints: [r_1 (m), b_1 (rad), ...]",
            "num_actions": cfg.psdp.num_actions,
            "actions": actions.tolist(),
            "action_layout": "[s_0 (start tangent / D), alpha (arrival heading - start-goal bearing, rad), "
            "s_1 (end tangent / D)]",
            "config": resolved,
            "steps": {},
            "complete": False,
        }
        atomic_write_json(policy_dir / MANIFEST, manifest)
        print(
            f"PSDP horizon={cfg.horizon} policy={cfg.policy.name} m1={cfg.psdp.m1} m2={cfg.psdp.m2} "
            f"actions={cfg.psdp.num_actions} -> {run_dir}"
        )
    else:
        manifest["resumed"] = manifest.get("resumed", []) + [time.strftime("%Y-%m-%dT%H:%M:%S%z")]
        print(
            f"resuming {run_dir}: steps {sorted(int(t) for t in manifest['steps'])} already done, "
            f"continuing at t={cfg.horizon - len(learned)}"
        )
    print(f"TensorBoard: tensorboard --logdir {tb_dir}")
    sys.stdout.flush()

    # 3. the algorithm, with a progress line every log_every_s seconds
    T = cfg.horizon
    total_work = sum(T - t + 1 for t in range(1, T - len(learned) + 1)) * cfg.psdp.m1
    finished_work = 0
    t_start = time.perf_counter()
    last_print = [0.0]

    def progress(t: int, done: int, total: int) -> None:
        now = time.perf_counter() - t_start
        work = finished_work + done * (T - t + 1)
        if now - last_print[0] >= cfg.log_every_s or done == total:
            eta = now * (total_work - work) / max(work, 1)
            print(f"  step t={t}/{T}: {done}/{total} states valued, elapsed {now:.0f} s, ETA {eta:.0f} s")
            sys.stdout.flush()
            last_print[0] = now

    def on_step(data: StepData, clf, fit_s: float) -> None:
        nonlocal finished_work
        t = data.t
        finished_work += (T - t + 1) * cfg.psdp.m1
        t0 = time.perf_counter()
        cv = cross_validate(
            make,
            t,
            data.features,
            data.values,
            data.hand_values,
            folds=cfg.psdp.cv_folds,
            seed=derive_seed(cfg.seed, "cv", t),
            labels=cfg.psdp.labels,
            bandwidth=cfg.psdp.label_bandwidth,
            target=data.labels,
        )
        cv_s = time.perf_counter() - t0
        pred = clf.predict(data.features)
        n = len(data.labels)
        hist = np.bincount(data.labels, minlength=cfg.psdp.num_actions)
        stats = {
            "label_histogram": hist.tolist(),
            "distinct_labels": int((hist > 0).sum()),
            "train_accuracy": float((pred == data.labels).mean()),
            "cv_accuracy": None if cv is None else cv["accuracy"],
            "cv_value_policy_mean": None if cv is None else cv["value_policy_mean"],
            "cv_policy_beats_hand_fraction": None if cv is None else cv["policy_beats_hand_fraction"],
            "labels": cfg.psdp.labels,
            "label_bandwidth": data.label_bandwidth,
            "value_best_mean": float(data.values.max(1).mean()),
            "value_label_mean": float(data.values[np.arange(n), data.labels].mean()),
            "value_policy_mean": float(data.values[np.arange(n), pred].mean()),
            "value_all_actions_mean": float(data.values.mean()),
            "value_hand_mean": float(data.hand_values.mean()),
            "policy_beats_hand_fraction": float((data.values[np.arange(n), pred] > data.hand_values).mean()),
            "capped_legs": data.capped_legs,
            "seconds": {
                "simulation": data.sim_seconds,
                "inference": data.inference_seconds,
                "fit": fit_s,
                "cross_validation": cv_s,
            },
        }
        entry = save_step(policy_dir, t, clf)
        if cfg.psdp.save_data:
            # the step's training set, for re-fitting classifiers without re-simulating
            blob = npz_bytes(
                {
                    "features": data.features,
                    "values": data.values,
                    "hand_values": data.hand_values,
                    "labels": data.labels,
                }
            )
            atomic_write_bytes(policy_dir / f"data_{t}.npz", blob)
            entry["data"] = {"file": f"data_{t}.npz", "sha256": sha256(blob)}
        entry.update(stats)
        manifest["steps"][str(t)] = entry
        atomic_write_json(policy_dir / MANIFEST, manifest)
        step = T - t  # TensorBoard x-axis: training order
        writer.add_histogram("train/labels", data.labels, step)
        for k in (
            "train_accuracy",
            "value_best_mean",
            "value_label_mean",
            "value_policy_mean",
            "value_all_actions_mean",
            "value_hand_mean",
            "policy_beats_hand_fraction",
            "distinct_labels",
            "capped_legs",
        ):
            writer.add_scalar(f"train/{k}", stats[k], step)
        if cv is not None:
            for k, v in cv.items():
                writer.add_scalar(f"train/cv_{k}", v, step)
        if data.label_bandwidth is not None:
            writer.add_scalar("train/label_bandwidth", data.label_bandwidth, step)
        writer.add_scalar("train/value_std", float(data.values.std()), step)
        for k, v in stats["seconds"].items():
            writer.add_scalar(f"time/{k}_s", v, step)
        writer.flush()
        cv_acc = "-" if cv is None else f"{cv['accuracy']:.3f}"
        cv_val = "-" if cv is None else f"{cv['value_policy_mean']:.4f}"
        print(
            f"  pi_{t}: {stats['distinct_labels']} distinct labels, train acc {stats['train_accuracy']:.3f}, "
            f"cv acc {cv_acc}, cv value {cv_val}, "
            f"value policy {stats['value_policy_mean']:.4f} "
            f"vs hand {stats['value_hand_mean']:.4f}, sim {data.sim_seconds:.1f} s, fit {fit_s:.2f} s"
            + (f", {data.capped_legs} legs hit the step cap" if data.capped_legs else "")
        )
        sys.stdout.flush()

    learner = PSDP(
        sim,
        actions,
        settings,
        pose_cov=pose_cov,
        make_classifier=make,
        progress=progress,
        dtype=dtype,
        device=device,
    )
    try:
        policy = learner.train(on_step, start_from=learned)
    except FloatingPointError as e:  # a NaN in a batch: report it, never train on it
        print(f"error: {e}", file=sys.stderr)
        sys.exit(3)
    manifest["complete"] = True
    manifest["wall_seconds"] = manifest.get("wall_seconds", 0.0) + time.perf_counter() - t_start
    # peak resident memory of this process (Linux: KiB), the largest over launches of a resumed run
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    manifest["peak_rss_mib"] = max(manifest.get("peak_rss_mib", 0.0), rss)
    atomic_write_json(policy_dir / MANIFEST, manifest)

    # 4. example trajectories, learned vs hand on the same trials
    if cfg.example_episodes > 0:
        from torchslam.plotting.evaluation import episode_pair
        from torchslam.plotting.trajectories import figure_to_array, plot_episode_pairs

        n = cfg.example_episodes
        trials = sample_trials(
            TrialSettings(
                trials=n,
                waypoints=T,
                window=T,
                size=cfg.world.size,
                num_landmarks=cfg.world.num_landmarks,
                min_travel=cfg.world.min_travel,
                max_travel=cfg.world.max_travel,
                margin=cfg.world.start_margin,
            ),
            pose_cov=pose_cov,
            seed=derive_seed(cfg.seed, "examples"),
        )
        sim64 = sim.to("cpu")
        pol64 = type(policy)(policy.classifiers, policy.actions.double().cpu())
        noise_seed = derive_seed(cfg.seed, "examples-noise")
        sides = {
            key: run_side(sim64, pol, trials, num_legs=T, noise_seed=noise_seed, record=True)
            for key, pol in (("rl", pol64), ("hand", None))
        }
        episodes = [episode_pair(trials, sides, b) for b in range(n)]
        fig = plot_episode_pairs(episodes, size=cfg.world.size, ellipse_every=8)
        fig.savefig(run_dir / "examples.png", dpi=80)
        writer.add_image("eval/example_trajectories", figure_to_array(fig), 0, dataformats="HWC")
    writer.close()
    print(
        f"done in {manifest['wall_seconds']:.1f} s: policy in {policy_dir}; "
        f"load with torchslam.policy.io.load_policy('{run_dir}')"
    )


if __name__ == "__main__":
    main()
