#!/usr/bin/env python
"""Train a non-stationary spline policy by PSDP (Kollar & Roy 2006, Fig. 2).

    python train/psdp.py policy=svm horizon=4
    python train/psdp.py policy=mlp horizon=1 psdp.m1=200
    python train/psdp.py -m noise.sigma_theta=0.05,0.5 horizon=1
    python train/psdp.py experiment=paper_four_step

Reads top to bottom: build everything from the config (``torchslam.config.build``: every value is checked
before any work), open the run directory (``torchslam.runs``: a new run, or ``resume=true``), seed, run the
algorithm (``torchslam.psdp.PSDP``) writing each step's classifier, statistics and TensorBoard scalars as
it finishes, then draw example trajectories. Everything goes to the Hydra run directory
(``logs/psdp/...`` unless ``hydra.run.dir=...``); the layout is in ``docs/training.md``.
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
from torchslam.config import psdp as schema
from torchslam.evaluation import example_episodes
from torchslam.psdp import Progress, StepData, step_statistics
from torchslam.runs import (
    TrainingRun,
    hparams,
    policy_header,
)

log = logging.getLogger("psdp")
schema.register()
# a unique id per launch, for .hydra/<launch_id>/ (see conf/psdp.yaml)
OmegaConf.register_new_resolver(
    "launch_id", lambda: time.strftime("%Y-%m-%d_%H-%M-%S") + f"_{os.getpid()}", use_cache=True, replace=True
)
SCALARS = ("train_accuracy", "value_best_mean", "value_label_mean", "value_policy_mean")
SCALARS += ("value_all_actions_mean", "value_hand_mean", "policy_beats_hand_fraction", "distinct_labels")
SCALARS += ("capped_legs", "value_std")
# step 1's numbers, the whole policy's: the HParams tab's metrics
FINAL = ("value_policy_mean", "value_hand_mean", "policy_beats_hand_fraction", "cv_value_policy_mean")
FINAL += ("cv_policy_beats_hand_fraction", "cv_accuracy", "train_accuracy")


def train(cfg: DictConfig, run_dir: Path, given: list[str] | None = None) -> TrainingRun:
    """Train (or resume) the run of ``cfg`` in ``run_dir``; returns it, complete.

    ``given``: the keys set on the command line; with ``resume=true`` every other key takes the saved
    run's value (``build.resume_config``). ``None``: every key must equal the saved run's.
    Raises ``ConfigError``, ``RunError`` or ``PolicyFileError`` before any work starts.
    """
    # 1. build and check everything, then open (or resume) the run directory
    cfg = build.run_config(cfg, run_dir, given)
    job = build.Training(OmegaConf.to_object(cfg))
    c, T = job.cfg, job.settings.horizon
    header = policy_header(c.policy.name, T, job.actions)
    run = build.open_run(cfg, run_dir, header=header, device=str(job.device), given=given)
    yaml = OmegaConf.to_yaml(cfg, resolve=True)
    log.info(run.describe())
    if run.complete:
        return run

    # 2. seeding: one seed drives torch, numpy, python and (through derived seeds) every sampler
    random.seed(c.seed)
    np.random.seed(c.seed % 2**32)
    torch.manual_seed(c.seed)
    build.num_threads(c.num_threads)
    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(str(run_dir / "tb"))  # a new events file per launch: a resumed run appends
    if not run.resumed:
        writer.add_text("hparams", "```\n" + yaml + "\n```", 0)
    log.info("TensorBoard: %s --logdir %s", Path(sys.executable).with_name("tensorboard"), run_dir / "tb")

    # 3. the algorithm; every finished step is written at once (classifier, data, manifest, scalars)
    def on_step(data: StepData, clf, fit_s: float) -> None:
        stats, cv, summary = step_statistics(
            data, clf, job.make_classifier, c.psdp.cv_folds, job.settings, fit_s
        )
        arrays = {k: getattr(data, k) for k in ("features", "values", "hand_values", "labels")}
        run.record_step(data.t, clf, stats, arrays if c.psdp.save_data else None)
        step = data.t  # TensorBoard x-axis: the policy step t (pi_1 left); PSDP fills it from the right
        writer.add_histogram("train/labels", data.labels, step)
        for k in SCALARS:
            writer.add_scalar(f"train/{k}", stats[k], step)
        for k, v in (cv or {}).items():
            writer.add_scalar(f"train/cv_{k}", v, step)
        if data.label_bandwidth is not None:
            writer.add_scalar("train/label_bandwidth", data.label_bandwidth, step)
        sel = data.selection
        if sel is not None:  # the per-step search's choice and the fallback (docs/training.md)
            for k, v in (sel["params"] or {}).items():
                writer.add_scalar(f"search/{k}", v, step)
            writer.add_scalar("search/cv_value", sel["cv_value"], step)
            writer.add_scalar("search/constant_cv_value", sel["constant_cv_value"], step)
            writer.add_scalar("search/fallback", float(sel["fallback"]), step)
        for k, v in stats["seconds"].items():
            writer.add_scalar(f"time/{k}_s", v, step)
        writer.flush()
        log.info("  pi_%d: %s", data.t, summary)

    t_start = time.perf_counter()
    learner = job.learner(progress=Progress(T, run.next_step, c.psdp.m1, c.log_every_s, log.info))
    policy = learner.train(on_step, start_from=run.learned)
    run.finish(time.perf_counter() - t_start)
    # the run's settings and final numbers in the HParams tab, comparable across the jobs of a sweep
    first = run.manifest["steps"]["1"]
    final = {f"hparams/{k}": first[k] for k in FINAL if isinstance(first.get(k), (int, float))}
    writer.add_hparams(
        hparams(OmegaConf.to_container(cfg, resolve=True)),
        {**final, "hparams/wall_seconds": run.manifest["wall_seconds"]},
        run_name=".",
    )

    # 4. example trajectories, learned vs hand on the same trials
    if c.example_episodes > 0:
        from torchslam.plotting.evaluation import episode_pair
        from torchslam.plotting.trajectories import figure_to_array, plot_episode_pairs

        n = c.example_episodes
        trials, sides = example_episodes(
            job.sim, policy, job.settings.world, pose_cov=job.pose_cov, trials=n, seed=c.seed
        )
        pairs = [episode_pair(trials, sides, b) for b in range(n)]
        fig = plot_episode_pairs(pairs, size=job.settings.world.size, ellipse_every=8)
        fig.savefig(run_dir / "examples.png", dpi=150)
        writer.add_image("eval/example_trajectories", figure_to_array(fig), 0, dataformats="HWC")
    writer.close()
    log.info(
        "done in %.1f s: policy in %s; load with torchslam.load_policy('%s'); evaluate with %s "
        "train/evaluate.py checkpoint=%s seed=1",
        run.manifest["wall_seconds"],
        run.policy_dir,
        run_dir,
        sys.executable,
        run_dir,
    )
    return run


@hydra.main(version_base="1.3", config_path="../conf", config_name="psdp")
def main(cfg: DictConfig) -> None:
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    interrupted = (
        f"interrupted: the finished steps are saved; continue with resume=true hydra.run.dir={run_dir}"
    )
    with cli.training_errors(run_dir, interrupted):
        train(cfg, run_dir, given=cli.given_keys(HydraConfig.get().overrides.task))


if __name__ == "__main__":
    cli.refuse_bad_choices(sys.argv[1:], Path(__file__).resolve().parents[1] / "conf", "psdp")
    main()
