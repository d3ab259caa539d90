#!/usr/bin/env python
"""Train a spline policy by PPO (Stable-Baselines3) on the Gymnasium environment of ``torchslam.rl``.

    python train/ppo.py horizon=1
    python train/ppo.py horizon=4 env.action=discrete
    python train/ppo.py horizon=1 ppo.total_legs=20000 ppo.learning_rate=0.001
    python train/ppo.py resume=true hydra.run.dir=<run>

Reads top to bottom: build everything from the config (``torchslam.rl.training.PPOTraining``: every value
checked before any work), open the run directory (``torchslam.runs.TrainingRun``: the layout, manifest and
resume rule of a PSDP run), seed, run SB3's PPO on the batched environment (one timestep of a copy = one
simulated leg), writing the model, the exported policy (``policy/step_<t>.npz``) and the manifest every
``ppo.checkpoint_every`` legs and TensorBoard scalars into ``<run>/tb``, then draw example trajectories.
The run directory loads with ``torchslam.load_policy`` and evaluates with ``train/evaluate.py
checkpoint=<run>``. The environment and the defaults: ``docs/rl.md``. Needs the ``[rl]`` extra.
"""

from __future__ import annotations

import logging
import os
import random
import sys
import time
from collections.abc import Callable
from pathlib import Path

import hydra
import numpy as np
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from torchslam.config import build, cli
from torchslam.config import ppo as schema
from torchslam.evaluation import example_episodes
from torchslam.noise import derive_seed
from torchslam.policy import Policy
from torchslam.runs import TrainingRun, hparams, policy_header

log = logging.getLogger("ppo")
schema.register()
OmegaConf.register_new_resolver(
    "launch_id", lambda: time.strftime("%Y-%m-%d_%H-%M-%S") + f"_{os.getpid()}", use_cache=True, replace=True
)


def train(
    cfg: DictConfig,
    run_dir: Path,
    given: list[str] | None = None,
    report: Callable[[int, Policy], None] | None = None,
) -> TrainingRun:
    """Train (or resume) the PPO run of ``cfg`` in ``run_dir``; returns it, complete.

    ``given``: the keys set on the command line (``build.resume_config``); raises ``ConfigError``,
    ``RunError`` or ``PolicyFileError`` before any work starts. ``report(legs, policy)`` is called at
    every checkpoint with the exported policy (the tuner's pruning hook; it may raise to stop the run).
    """
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.logger import configure

    from torchslam.rl.training import PPOTraining, load_state, save_checkpoint

    # 1. build and check everything, then open (or resume) the run directory
    cfg = build.run_config(cfg, run_dir, given)
    job = PPOTraining(OmegaConf.to_object(cfg))
    c, T = job.cfg, job.cfg.horizon
    header = policy_header(f"ppo_{c.env.action}", T, job.action_set)
    header["features"] += "; observed with the leg index by an SB3 PPO actor (docs/rl.md)"
    run = build.open_run(cfg, run_dir, header=header, device=c.device, given=given)
    yaml = OmegaConf.to_yaml(cfg, resolve=True)
    if run.complete:
        log.info("%s: the run is already complete; nothing to do", run_dir)
        return run
    state = load_state(run)
    done = 0 if state is None else int(run.manifest["simulated_legs"])
    log.info(
        "PPO horizon=%d action=%s: %d legs in rollouts of %d x %d%s -> %s",
        T,
        c.env.action,
        job.total_legs,
        c.ppo.n_envs,
        c.ppo.n_steps,
        f", resuming at {done} legs" if state is not None else "",
        run_dir,
    )

    # 2. seeding: one seed drives torch, numpy, python, SB3 and (through derived seeds) the environment
    random.seed(c.seed)
    np.random.seed(c.seed % 2**32)
    torch.manual_seed(c.seed)
    build.num_threads(c.num_threads)
    # a resumed launch draws its episodes from fresh streams (its rollouts are collected anew)
    venv = job.vec_env(seed=c.seed if state is None else derive_seed(c.seed, "resume", done))
    model = job.model(venv, state)
    model.set_logger(configure(str(run_dir / "tb"), ["tensorboard"]))
    if not run.resumed:
        from torch.utils.tensorboard import SummaryWriter

        with SummaryWriter(str(run_dir / "tb")) as w:
            w.add_text("hparams", "```\n" + yaml + "\n```", 0)
    log.info("TensorBoard: %s --logdir %s", Path(sys.executable).with_name("tensorboard"), run_dir / "tb")

    # 3. the algorithm: SB3's PPO; a checkpoint after the update that crosses every checkpoint_every legs
    t_start, last_log = time.perf_counter(), [-float("inf")]

    class Checkpoints(BaseCallback):
        next_at = done + c.ppo.checkpoint_every

        def _on_step(self) -> bool:
            infos = self.locals["infos"]
            self.logger.record_mean("slam/reached", float(np.mean([i["reached"] for i in infos])))
            self.logger.record_mean("slam/leg_pose_trace", float(np.mean([i["pose_trace"] for i in infos])))
            return True

        def _on_rollout_start(self) -> None:  # after the previous update
            legs = done + venv.legs
            now = time.perf_counter()
            if now - last_log[0] >= c.log_every_s:
                last_log[0] = now
                log.info("  %d / %d legs (elapsed %.0f s)", legs, job.total_legs, now - t_start)
            if legs >= self.next_at:
                policy = job.policy(model, venv.env)
                save_checkpoint(run, model, policy, legs)
                self.next_at = legs + c.ppo.checkpoint_every
                if report is not None:
                    report(legs, policy)

    # SB3 counts a resumed learn() on from the model's own timesteps (= the legs at its checkpoint)
    model.learn(
        total_timesteps=max(job.total_legs - done, 0),
        callback=Checkpoints(),
        reset_num_timesteps=state is None,
    )
    legs = done + venv.legs
    policy = job.policy(model, venv.env)
    save_checkpoint(run, model, policy, legs)
    run.finish(time.perf_counter() - t_start)
    model.logger.close()
    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(str(run_dir / "tb"))
    metrics = {"hparams/wall_seconds": run.manifest["wall_seconds"], "hparams/simulated_legs": float(legs)}
    writer.add_hparams(hparams(OmegaConf.to_container(cfg, resolve=True)), metrics, run_name=".")

    # 4. example trajectories, learned vs hand on the same trials
    if c.example_episodes > 0:
        from torchslam.plotting.evaluation import episode_pair
        from torchslam.plotting.trajectories import figure_to_array, plot_episode_pairs

        n, env = c.example_episodes, venv.env
        trials, sides = example_episodes(
            env.sim, policy, env.settings.world, pose_cov=env.pose_cov, trials=n, seed=c.seed
        )
        fig = plot_episode_pairs(
            [episode_pair(trials, sides, b) for b in range(n)], size=env.settings.world.size
        )
        fig.savefig(run_dir / "examples.png", dpi=150)
        writer.add_image("eval/example_trajectories", figure_to_array(fig), 0, dataformats="HWC")
    writer.close()
    log.info(
        "done in %.1f s (%d legs): policy in %s; load with torchslam.load_policy('%s'); "
        "evaluate with %s train/evaluate.py checkpoint=%s seed=1",
        run.manifest["wall_seconds"],
        legs,
        run.policy_dir,
        run_dir,
        sys.executable,
        run_dir,
    )
    return run


@hydra.main(version_base="1.3", config_path="../conf", config_name="ppo")
def main(cfg: DictConfig) -> None:
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    interrupted = f"interrupted: continue from the last checkpoint with resume=true hydra.run.dir={run_dir}"
    with cli.training_errors(run_dir, interrupted):
        train(cfg, run_dir, given=cli.given_keys(HydraConfig.get().overrides.task))


if __name__ == "__main__":
    cli.refuse_bad_choices(sys.argv[1:], Path(__file__).resolve().parents[1] / "conf", "ppo")
    main()
