#!/usr/bin/env python
"""Train a neural spline policy by backpropagating the simulated return through the simulator.

    python train/gradient.py horizon=1
    python train/gradient.py horizon=4 gradient.iterations=100 gradient.batch=128
    python train/gradient.py horizon=1 reward.corridor_width=1.0
    python train/gradient.py horizon=1 gradient.init_policy=<PSDP run of the same world and horizon>
    python train/gradient.py horizon=4 gradient.init_from=<one-step run> gradient.estimator=zeroth_order gradient.objective=return \
        gradient.train_legs=[1,2,3] gradient.iterations=200 gradient.lr=0.001
    python train/gradient.py resume=true hydra.run.dir=<run>

Reads top to bottom: build everything from the config (``torchslam.config.build.GradientTraining``: every
value checked before any work), open the run directory (``torchslam.runs.TrainingRun``: the same layout,
manifest and resume rule as a PSDP run), seed, run the learner (``torchslam.gradient.GradientLearner``),
writing the actors (``policy/step_<t>.npz``), the trainer state (``policy/trainer_state.npz``) and the
manifest every ``gradient.checkpoint_every`` iterations, TensorBoard scalars every iteration, then draw
example trajectories. The run directory loads with ``torchslam.load_policy`` and evaluates with
``train/evaluate.py checkpoint=<run>`` like a PSDP run. Design and pitfalls: ``docs/differentiable.md``.
"""

from __future__ import annotations

import logging
import os
import random
import sys
import time
from pathlib import Path

import hydra
import numpy as np
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from torchslam.config import build, cli
from torchslam.config import gradient as schema
from torchslam.evaluation import example_episodes
from torchslam.gradient import TrainerState
from torchslam.policy.io import npz_arrays, npz_bytes
from torchslam.runs import (
    TrainingRun,
    hparams,
    policy_header,
    state_arrays,
    state_from_arrays,
)

log = logging.getLogger("gradient")
schema.register()
OmegaConf.register_new_resolver(
    "launch_id", lambda: time.strftime("%Y-%m-%d_%H-%M-%S") + f"_{os.getpid()}", use_cache=True, replace=True
)
STATE = "trainer_state.npz"


def train(cfg: DictConfig, run_dir: Path, given: list[str] | None = None) -> TrainingRun:
    """Train (or resume) the gradient run of ``cfg`` in ``run_dir``; returns it, complete.

    ``given``: the keys set on the command line (``build.resume_config``); raises ``ConfigError``,
    ``RunError`` or ``PolicyFileError`` before any work starts.
    """
    # 1. build and check everything, then open (or resume) the run directory
    cfg = build.run_config(cfg, run_dir, given)
    job = build.GradientTraining(OmegaConf.to_object(cfg))
    c, s = job.cfg, job.settings
    learner = job.learner()
    # a warm start's source is checked here, before any work; a distilled one is fitted below (new runs only)
    init_actors, init_record = job.initial_actors(learner, fit=False)
    T = s.horizon
    header = policy_header("actor_mlp", T, torch.zeros(0, 3))
    header["features"] = header["features"] + "; continuous actions in the box " + str(job.box)
    run = build.open_run(cfg, run_dir, header=header, device=str(job.device), given=given)
    yaml = OmegaConf.to_yaml(cfg, resolve=True)
    if run.complete:
        log.info("%s: the run is already complete; nothing to do", run_dir)
        return run
    blob = run.trainer_state()  # a resumed run continues from its last checkpoint
    resume = None if blob is None else state_from_arrays(npz_arrays(blob), run.horizon)
    done = 0 if resume is None else resume.iteration
    fit_seconds = 0.0  # the distillation's, part of this launch's wall time
    if resume is None and c.gradient.init_policy is not None:  # a resumed run continues from its state
        init_actors, init_record = job.initial_actors(learner)
        fit = init_record["distill"]
        if fit is None:  # gradient.residual: nothing is fitted
            log.info(
                "residual actors around %s: fresh actors play its actions exactly", c.gradient.init_policy
            )
        else:
            for t, e in fit["action_rms_box_widths"].items():
                log.info(
                    "pi_%s distilled from %s: RMS action error [box widths] on %d held-out training-seed "
                    "states %.4f -> %.4f (on its %d fitting states %.4f), %d Adam steps, 0 simulated legs",
                    t,
                    c.gradient.init_policy,
                    fit["holdout_states"],
                    e["holdout_before"],
                    e["holdout_after"],
                    fit["states"],
                    e["train_after"],
                    fit["steps"],
                )
            fit_seconds = fit["seconds"]
            log.info("distillation: %.1f s", fit_seconds)
    log.info(
        "gradient policy horizon=%d: %d iterations x %d states x %d legs (%d simulated legs with validation)%s -> %s",
        T,
        s.iterations,
        s.batch,
        T,
        s.simulated_legs(),
        f", resuming at iteration {done}" if resume is not None else "",
        run_dir,
    )

    # 2. seeding: one seed drives torch, numpy, python and (through derived seeds) every sampler
    random.seed(c.seed)
    np.random.seed(c.seed % 2**32)
    torch.manual_seed(c.seed)
    build.num_threads(c.num_threads)
    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(str(run_dir / "tb"))
    if not run.resumed:
        writer.add_text("hparams", "```\n" + yaml + "\n```", 0)
    log.info("TensorBoard: %s --logdir %s", Path(sys.executable).with_name("tensorboard"), run_dir / "tb")

    # 3. the algorithm; scalars every iteration, policy files and trainer state at every checkpoint
    t_start, last = time.perf_counter(), [-float("inf")]

    def on_iteration(i: int, stats: dict[str, float]) -> None:
        step = i + 1
        for k, v in stats.items():
            if k == "validation":
                writer.add_scalar("val/objective", v, step)
            elif k == "validation_win":
                writer.add_scalar("val/win", v, step)
            elif k == "seconds":
                writer.add_scalar("time/iteration_s", v, step)
            else:
                writer.add_scalar(f"train/{k}", v, step)
        now = time.perf_counter()
        if "validation" in stats or now - last[0] >= c.log_every_s:
            last[0] = now
            text = ", ".join(f"{k} {v:.4g}" for k, v in stats.items())
            log.info("  iteration %d/%d: %s (elapsed %.0f s)", step, s.iterations, text, now - t_start)

    def on_checkpoint(state: TrainerState, actors) -> None:
        for t, actor in enumerate(actors, start=1):
            stats = {"iteration": state.iteration, "best_validation": state.best_value}
            run.record_step(t, actor, stats)
        legs = s.simulated_legs(state.iteration)
        blob = npz_bytes(state_arrays(state))
        run.record_trainer_state(STATE, blob, iteration=state.iteration, simulated_legs=legs)
        writer.flush()

    if init_record is not None:
        run.manifest[job.warm_start_key] = init_record
    policy, final = learner.train(
        actors=init_actors,
        resume=resume,
        on_iteration=on_iteration,
        on_checkpoint=on_checkpoint,
        checkpoint_every=c.gradient.checkpoint_every,
    )
    if final.iteration == done:  # nothing was left to train (a resumed run at its last iteration)
        on_checkpoint(final, policy.classifiers)
    run.finish(time.perf_counter() - t_start + fit_seconds)
    metrics = {
        "hparams/best_validation": final.best_value,
        "hparams/wall_seconds": run.manifest["wall_seconds"],
        "hparams/simulated_legs": float(run.manifest["simulated_legs"]),
    }
    writer.add_hparams(hparams(OmegaConf.to_container(cfg, resolve=True)), metrics, run_name=".")

    # 4. example trajectories, learned vs hand on the same trials
    if c.example_episodes > 0:
        from torchslam.plotting.evaluation import episode_pair
        from torchslam.plotting.trajectories import figure_to_array, plot_episode_pairs

        n = c.example_episodes
        trials, sides = example_episodes(
            job.sim, policy, s.world, pose_cov=job.pose_cov, trials=n, seed=c.seed
        )
        fig = plot_episode_pairs([episode_pair(trials, sides, b) for b in range(n)], size=s.world.size)
        fig.savefig(run_dir / "examples.png", dpi=150)
        writer.add_image("eval/example_trajectories", figure_to_array(fig), 0, dataformats="HWC")
    writer.close()
    log.info(
        "done in %.1f s (best validation return %.4f): policy in %s; load with torchslam.load_policy('%s'); "
        "evaluate with %s train/evaluate.py checkpoint=%s seed=1",
        run.manifest["wall_seconds"],
        final.best_value,
        run.policy_dir,
        run_dir,
        sys.executable,
        run_dir,
    )
    return run


@hydra.main(version_base="1.3", config_path="../conf", config_name="gradient")
def main(cfg: DictConfig) -> None:
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    interrupted = f"interrupted: continue from the last checkpoint with resume=true hydra.run.dir={run_dir}"
    with cli.training_errors(run_dir, interrupted):
        train(cfg, run_dir, given=cli.given_keys(HydraConfig.get().overrides.task))


if __name__ == "__main__":
    cli.refuse_bad_choices(sys.argv[1:], Path(__file__).resolve().parents[1] / "conf", "gradient")
    main()
