#!/usr/bin/env python
"""Tune the keys of a training script with Optuna, scored on the training seed only.

    python train/tune.py script=ppo trials=20 'overrides=["horizon=1","ppo.total_legs=20000"]'
    python train/tune.py script=gradient 'overrides=["gradient.iterations=50"]' '~space' \
        '+space={gradient: {lr: {type: float, low: 0.0003, high: 0.01, log: true}}}'
    python train/tune.py resume=true hydra.run.dir=<study>

Reads top to bottom: check the search space (``torchslam.tuning.parse_space``: learner keys only), open
the study (seeded TPE sampler, the median pruner, SQLite storage ``<study>/study.db``: a resumed study
fails the trials an interrupt left running and runs the rest), then per trial: compose the script's
config with ``overrides`` and the sampled values, train it in ``<study>/trials/<n>`` (the script's own
run directory), score the policy by ``torchslam.tuning.validation_return`` (training-seed states; a PPO
trial is also scored at each checkpoint, which is what the pruner sees), and write ``<study>/study.json``
(every trial's values, score, state and legs; the study's tuning legs; the best trial). Needs the
``[tune]`` extra (and ``[rl]`` for ``script=ppo``). Guide: ``docs/rl.md``.
"""

from __future__ import annotations

import importlib
import logging
import sys
import time
from pathlib import Path
from typing import Any

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # the scripts are imported as train.<script>
    sys.path.insert(0, str(ROOT))

from torchslam.config import build, cli  # noqa: E402
from torchslam.config import tune as schema  # noqa: E402
from torchslam.policy.io import atomic_write_json  # noqa: E402
from torchslam.runs import read_manifest, run_legs  # noqa: E402
from torchslam.tuning import override, parse_space, validation_return  # noqa: E402

log = logging.getLogger("tune")
schema.register()
STUDY = "study.db"


def _leaves(tree: Any, prefix: str = "") -> dict[str, dict]:
    """``{dotted key: spec}`` of a nested space: a leaf is a mapping with a ``type``."""
    if isinstance(tree, dict) and "type" in tree:
        return {prefix: tree}
    if not isinstance(tree, dict):
        raise build.ConfigError(f"space.{prefix}: need a spec with a type, got {tree!r}")
    out: dict[str, dict] = {}
    for k, v in tree.items():
        out.update(_leaves(v, f"{prefix}.{k}" if prefix else str(k)))
    return out


def compose(name: str, overrides: list[str]) -> DictConfig:
    """``conf/<name>.yaml`` with ``overrides``: inside this Hydra app, or (called in-process) on its own."""
    from hydra.core.global_hydra import GlobalHydra

    if GlobalHydra.instance().is_initialized():
        return hydra.compose(config_name=name, overrides=overrides)
    with hydra.initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return hydra.compose(config_name=name, overrides=overrides)


def scorer(cfg: DictConfig, states: int):
    """``policy -> validation return`` in the world of a trial's config (training seed)."""
    c = OmegaConf.to_object(cfg)
    sim = build.simulator(noise=c.noise, sensor=c.sensor, controller=c.controller, filter=c.filter)
    world, pose_cov = build.world_settings(c.world), build.pose_cov(c.filter)
    dtype = build.dtype(c.dtype)

    def score(policy) -> float:
        return validation_return(
            policy,
            sim,
            world=world,
            pose_cov=pose_cov,
            seed=c.seed,
            states=states,
            metric=c.reward.metric,
            corridor=(c.reward.corridor_width, c.reward.corridor_penalty),
            dtype=dtype,
        )

    return score, c.horizon


def tune(cfg: DictConfig, run_dir: Path) -> dict[str, Any]:
    """Run (or resume) the study of ``cfg`` in ``run_dir``; returns the summary written to ``study.json``."""
    import optuna

    # 1. check the space and the values, then open (or resume) the study
    space = OmegaConf.to_container(cfg.space, resolve=True)
    with build.keys():
        params = parse_space(_leaves(space), cfg.script)
    for k in ("trials", "startup_trials", "validation_states"):
        v = cfg[k]
        if not (isinstance(v, int) and v >= (0 if k == "startup_trials" else 1)):
            raise build.ConfigError(
                f"{k}: must be an integer >= {0 if k == 'startup_trials' else 1}, got {v}"
            )
    if cfg.pruner not in ("median", "none"):
        raise build.ConfigError(f"pruner: must be median or none, got {cfg.pruner}")
    db = run_dir / STUDY
    if db.exists() and not cfg.resume:
        raise build.ConfigError(f"resume: {run_dir} already holds a study; resume=true to continue it")
    build.num_threads(cfg.num_threads)
    script = importlib.import_module(f"train.{cfg.script}")
    run_dir.mkdir(parents=True, exist_ok=True)
    sampler = optuna.samplers.TPESampler(seed=cfg.seed, n_startup_trials=cfg.startup_trials)
    pruner = (
        optuna.pruners.MedianPruner(n_startup_trials=cfg.startup_trials)
        if cfg.pruner == "median"
        else optuna.pruners.NopPruner()
    )
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(
        study_name=f"{cfg.script}",
        storage=f"sqlite:///{db}",
        sampler=sampler,
        pruner=pruner,
        direction="maximize",
        load_if_exists=True,
    )
    for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,)):
        study.tell(t.number, state=optuna.trial.TrialState.FAIL)  # interrupted: never half-scored
        log.info("trial %d was interrupted: marked failed", t.number)
    settled = [t for t in study.trials if t.state.is_finished() and t.state != optuna.trial.TrialState.FAIL]
    left = cfg.trials - len(settled)
    log.info(
        "%s: %d trials of %s over %s (%d left) -> %s",
        cfg.script,
        cfg.trials,
        cfg.script,
        [p.key for p in params],
        max(left, 0),
        run_dir,
    )

    # 2. one trial: train the script's run, then score it on the training seed's validation states
    def objective(trial) -> float:
        values = {p.key: p.suggest(trial) for p in params}
        overrides = [*cfg.overrides, *(override(k, v) for k, v in values.items())]
        trial_cfg = compose(cfg.script, overrides)
        score, T = scorer(trial_cfg, cfg.validation_states)
        trial_dir = run_dir / "trials" / f"{trial.number:03d}"
        trial.set_user_attr("run_dir", str(trial_dir))
        trial.set_user_attr("overrides", overrides)
        validations = [0]

        def report(legs: int, policy) -> None:
            validations[0] += 1
            trial.set_user_attr("validation_legs", validations[0] * cfg.validation_states * T)
            trial.report(score(policy), step=legs)
            if trial.should_prune():
                trial.set_user_attr("legs", legs)
                raise optuna.TrialPruned()

        t0 = time.perf_counter()
        kwargs = {"report": report} if cfg.script == "ppo" else {}
        script.train(trial_cfg, trial_dir, **kwargs)
        from torchslam.runs import load_policy

        value = score(
            load_policy(trial_dir, dtype=torch.float64 if trial_cfg.dtype == "float64" else torch.float32)
        )
        validations[0] += 1
        trial.set_user_attr("validation_legs", validations[0] * cfg.validation_states * T)
        trial.set_user_attr("legs", run_legs(read_manifest(trial_dir)[1]))
        trial.set_user_attr("seconds", time.perf_counter() - t0)
        log.info("  trial %d: %s -> %.5g", trial.number, values, value)
        return value

    if left > 0:
        study.optimize(objective, n_trials=left, catch=())

    # 3. the summary: every trial, the study's tuning legs, the best trial
    rows = []
    for t in study.trials:
        a = t.user_attrs
        rows.append(
            {
                "number": t.number,
                "state": t.state.name,
                "params": t.params,
                "value": t.value,
                "legs": a.get("legs", 0),
                "validation_legs": a.get("validation_legs", 0),
                "run_dir": a.get("run_dir"),
            }
        )
    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    best = max(done, key=lambda t: t.value) if done else None
    summary = {
        "script": cfg.script,
        "objective": f"mean return on {cfg.validation_states} training-seed validation states",
        "trials": rows,
        "tuning_legs": sum(r["legs"] + r["validation_legs"] for r in rows),
        "best": None if best is None else {"number": best.number, "value": best.value, "params": best.params},
    }
    atomic_write_json(run_dir / "study.json", summary)
    if best is not None:
        log.info(
            "best trial %d: %.5g with %s; tuning legs %d",
            best.number,
            best.value,
            best.params,
            summary["tuning_legs"],
        )
    return summary


@hydra.main(version_base="1.3", config_path="../conf", config_name="tune")
def main(cfg: DictConfig) -> None:
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    with cli.training_errors(run_dir, f"interrupted: continue with resume=true hydra.run.dir={run_dir}"):
        tune(cfg, run_dir)


if __name__ == "__main__":
    cli.refuse_bad_choices(sys.argv[1:], ROOT / "conf", "tune")
    main()
