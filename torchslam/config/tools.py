"""Schemas of the study tools in ``train/``: ``refit.py`` (re-fit a run's classifiers from its saved
data), ``probe_turn.py`` (filter consistency of the hand controller's point turn), ``figures.py`` (the
paper's figures from evaluation runs) and ``sweep_c3.py`` (the Fig. 1 / C3 noise sweep). Each extends a
dataclass here (``conf/<tool>.yaml``), so a mistyped key fails in Hydra with its own error.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING

from . import sim


@dataclass
class RefitConfig:
    """Top level of ``conf/refit.yaml``."""

    run: str = MISSING  # a train/psdp.py run directory (with psdp.save_data=true)
    steps: list[int] | None = None  # steps t to study (null: every saved step)
    labels: list[str] = field(default_factory=lambda: ["argmax", "smoothed"])  # argmax and/or smoothed
    bandwidth: float = 0.0  # smoothed labels: h [std units] (0 = leave-one-out choice)
    classifiers: list[str] = field(default_factory=lambda: ["svm", "svm_std"])  # svm, svm_std, mlp, mlp_soft
    gamma: list[float] = field(default_factory=lambda: [0.2])  # RBF widths of svm_std
    folds: int = 3  # K of the K-fold cross-validation (>= 2)
    seed: int = 0  # seed of the fold split
    win_bound: bool = False  # also the win-indicator bound (train/refit.py: win_bound)


@dataclass
class ProbeTurnConfig:
    """Top level of ``conf/probe_turn.yaml``: the probe plus the simulator groups it runs with."""

    trials: int = 2000  # [-] legs per (landmarks, angle)
    landmarks: list[int] = field(default_factory=lambda: [0, 10])  # [-] landmark counts
    angles: list[float] = field(default_factory=lambda: [0.3, 1.0, 2.0, 3.0])  # [rad] turns before the leg
    leg: float = 10.0  # [m] straight drive after the turn
    seed: int = 1
    noise: sim.NoiseConfig = field(default_factory=sim.NoiseConfig)
    sensor: sim.SensorConfig = field(default_factory=sim.SensorConfig)
    controller: sim.ControllerConfig = field(default_factory=sim.ControllerConfig)
    filter: sim.FilterConfig = field(default_factory=sim.FilterConfig)
    world: sim.WorldConfig = field(default_factory=sim.WorldConfig)


@dataclass
class SweepC3Config:
    """Top level of ``conf/sweep_c3.yaml``."""

    stage: str = "all"  # train, evaluate, collect or all
    dir: str = "logs/c3"  # root of the sweep: <dir>/train/<job>, <dir>/eval/<job>
    sigma_theta: str = "0.01,0.03,0.1,0.3,1.0"  # [rad/rad] comma-separated (a Hydra sweep)
    sigma_trans: str | None = None  # [m/m] comma-separated; null: the training world's own value
    # training preset (conf/experiment/); not named `experiment`: Hydra would read that as the config group
    train_preset: str = "paper_one_step"
    seed: int = 1  # eval seed (differs from the training seed 0)
    train_args: list[str] = field(default_factory=list)  # extra overrides for train/psdp.py
    eval_args: list[str] = field(default_factory=list)  # extra overrides for train/evaluate.py
    out: str | None = None  # PNG of the figure, e.g. docs/figures/c3.png
    dpi: int = 150
    dry_run: bool = False  # print the commands, run nothing


@dataclass
class AggregateConfig:
    """Top level of ``conf/aggregate.yaml``."""

    sweep: str = MISSING  # a multirun directory (hydra.sweep.dir) of train/psdp.py or train/evaluate.py
    x: str | None = None  # the swept key on the plot's x axis (default: the first key that differs)
    metrics: list[str] = field(default_factory=list)  # columns to plot (default: the win rates / cv values)
    out: str | None = None  # directory of aggregate.csv and aggregate.png (default: the sweep directory)
    dpi: int = 150


@dataclass
class FiguresConfig:
    """Top level of ``conf/figures.yaml``: which figure, and the inputs it reads."""

    figure: str = MISSING  # summary, c6, fig3, fig4, timing or claims
    run: str | None = None  # summary, c6: an evaluation run directory
    sweep: str | None = None  # fig3: an evaluation multirun (its hydra.sweep.dir)
    checkpoint: str | None = None  # fig4: a PSDP run directory
    # timing: PSDP run directories; claims: scripts/claims.sh output directories (a column each, named by
    # the directory)
    runs: list[str] = field(default_factory=list)
    out: str | None = None  # the PNG to write (not for timing; claims: an optional .md)
    dpi: int = 150
    title: str = ""
    comparison: str | None = None  # summary, c6: e.g. rl_vs_hand (default: the first)
    seed: int = 1  # fig4: eval seed (as evaluate.py seed=)
    trials: int = 300  # fig4: as evaluate.py eval.trials (the same trials)
    waypoints: int = 4  # fig4
    trial: int = 0  # fig4: the trial drawn
    iterate: str = "receding"  # fig4: receding or restart
    ellipse_every: int = 8  # fig4: [steps] pose ellipses along the path
    num_threads: int = 1


def register(cs: ConfigStore | None = None) -> None:
    cs = ConfigStore.instance() if cs is None else cs
    sim.register(cs)
    cs.store(name="refit_schema", node=RefitConfig)
    cs.store(name="probe_turn_schema", node=ProbeTurnConfig)
    cs.store(name="sweep_c3_schema", node=SweepC3Config)
    cs.store(name="aggregate_schema", node=AggregateConfig)
    cs.store(name="figures_schema", node=FiguresConfig)
