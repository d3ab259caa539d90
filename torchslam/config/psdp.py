"""Schema of ``train/psdp.py`` (Hydra structured configs registered in the ConfigStore).

``conf/psdp.yaml`` extends :class:`TrainConfig`; the groups ``policy/{svm,mlp,value_mlp,value_krr}`` extend
:class:`SVMPolicyConfig` / :class:`MLPPolicyConfig` / :class:`ValueMLPPolicyConfig` /
:class:`ValueKRRPolicyConfig`; the simulator groups come from
:mod:`torchslam.config.sim`. A mistyped key fails in Hydra with its own "not in struct" error.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Dict, List  # noqa: UP035 (OmegaConf's structured configs)

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING

from . import sim


@dataclass
class PSDPConfig:
    m1: int = 1000  # start states per step (paper: 1,000)
    m2: int = 1  # rollouts per (state, action) (paper: 1)
    num_actions: int = 160  # sampled spline actions (paper: 160)
    chunk_size: int = 20000  # [legs] simulated in one batch (bounds memory)
    cv_folds: int = 3  # cross-validated accuracy of each step's classifier; 0 disables
    # the labels a classifier is fitted on and cross-validated against: "argmax" (paper: best action per
    # state) or "smoothed" (torchslam.labels); a value policy (policy=value_mlp/value_krr) fits the values
    labels: str = "argmax"
    label_bandwidth: float = 0.0  # smoothed labels: kernel width h > 0 [std units], 0 = leave-one-out choice
    bagging: int = 0  # M > 0: each step's classifier is a bagged ensemble of M (torchslam.policy.bagging)
    label_top_k: int = (
        0  # k > 0: labels among the k actions of the best mean value over the step's states; 0: all
    )
    save_data: bool = True  # also write each step's features, action values and labels (policy/data_t.npz)
    warmup: str = "none"  # start states of step t: "none" (paper: fresh) or "hand" (after t - 1 hand legs)
    warmup_extra: int = 0  # hand legs added before every step's start states (e.g. for iterated use)
    # the state pi_t sees: "all" (every step the next T waypoints: the paper-exact presets, older runs) or
    # "remaining" (the T - t + 1 waypoints still to come: the paper's "sequence of destinations"; docs/model.md)
    features: str = "all"
    constant_fallback: bool = (
        False  # a step whose cv policy value is below the best constant action's plays it
    )
    search_folds: int = 3  # k of the per-step search over policy.search (and of the fallback's comparison)
    search_repeats: int = 1  # r > 1: the search's cross-validated values averaged over r splits (repeated CV)
    fallback_margin_se: float = (
        0.0  # a classifier replaces the constant action only if better by > this many SE
    )
    # new waypoints: "keyed" (a stream of their own; the hand baseline and the actions share them) or "leg"
    # (the leg's generator: reproduces runs of the code before 2026-12-21 bit for bit; docs/training.md)
    waypoint_stream: str = "keyed"


@dataclass
class RewardConfig:
    metric: str = "trace"  # "trace" (paper) or "det"
    # the corridor of Sec. IV-D (described, not used in the paper): a leg whose true position ever lies
    # farther than corridor_width / 2 from its start-goal segment costs corridor_penalty; null: off
    corridor_width: float | None = None  # [m]
    corridor_penalty: float = 100.0  # [reward units] (pose traces are ~0.1-3)
    corridor_softness: float = 0.02  # [m] width of the smooth penalty the gradient learner uses


@dataclass
class SVMPolicyConfig:
    name: str = "svm"
    C: float = 5.0  # paper
    gamma: float = 0.2  # paper
    standardize: bool = False  # features as given: range [m], bearing [rad]
    weights: str = (
        "none"  # per-state fit weights: "none" (paper) or "regret" (max_a V - mean_a V; torchslam.policy.svm)
    )
    # per-step search grid {parameter: values} (docs/training.md): every point cross-validated by policy value on
    # the step's states (torchslam.psdp.select_step); a parameter with no values keeps its value above
    search: Dict[str, List[float]] = field(default_factory=lambda: {"C": [], "gamma": []})  # noqa: UP006


@dataclass
class MLPPolicyConfig:
    name: str = "mlp"
    hidden: list[int] = field(default_factory=lambda: [128, 128])
    epochs: int = 200
    lr: float = 3e-3
    batch_size: int = 256
    weight_decay: float = 1e-4
    soft_labels: bool = False  # train on softmax(values / temperature) instead of the argmax label
    temperature: float = 0.5


@dataclass
class ValueMLPPolicyConfig:
    """Cost-sensitive: an MLP regressing the value of every action, acting by its argmax."""

    name: str = "value_mlp"
    hidden: list[int] = field(default_factory=lambda: [128, 128])
    epochs: int = 50  # noisy targets: fewer epochs than the classifier (docs/training.md)
    lr: float = 3e-3
    batch_size: int = 256
    weight_decay: float = 1e-4


@dataclass
class ValueKRRPolicyConfig:
    """Cost-sensitive: RBF kernel ridge regression of the value of every action, acting by its argmax."""

    name: str = "value_krr"
    gamma: float = 0.1  # RBF width on standardised features
    alpha: float = 10.0  # ridge penalty (kernel diagonal = 1)
    max_centers: int = 2000  # kernel centres at most (seeded random states above; bounds inference cost)
    search: Dict[str, List[float]] = field(default_factory=lambda: {"gamma": [], "alpha": []})  # noqa: UP006


@dataclass
class TrainConfig:
    horizon: int = 1  # T, number of PSDP steps (legs optimised jointly)
    seed: int = 0
    device: str = "cpu"  # "cpu" or "cuda"
    dtype: str = "float32"  # simulation dtype
    num_threads: int = 1  # torch intra-op threads; 0 keeps torch's default (see docs/performance.md)
    resume: bool = False  # continue the run in hydra.run.dir from its last completed step
    example_episodes: int = 4  # learned-vs-hand trajectories drawn into TensorBoard at the end
    log_every_s: float = 10.0  # [s] progress line period
    psdp: PSDPConfig = field(default_factory=PSDPConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    policy: Any = MISSING
    world: sim.WorldConfig = field(default_factory=sim.WorldConfig)
    noise: sim.NoiseConfig = field(default_factory=sim.NoiseConfig)
    sensor: sim.SensorConfig = field(default_factory=sim.SensorConfig)
    controller: sim.ControllerConfig = field(default_factory=sim.ControllerConfig)
    actions: sim.ActionConfig = field(default_factory=sim.ActionConfig)
    filter: sim.FilterConfig = field(default_factory=sim.FilterConfig)


@dataclass
class BoundsConfig:
    states: int = 1000  # [-] start states N (from PSDP's proposal distribution)
    draws: int = 16  # [-] draws R per state (>= 2: half choose, half score)
    horizon: int = 1  # [-] legs T: 1 = one-step bounds over the hand; > 1 = look-ahead vs iterated one-step
    # a one-step run directory (same action set): its policy's win fraction beside the bounds (T = 1)
    checkpoint: str | None = None


@dataclass
class BoundsRunConfig(TrainConfig):
    """Top level of ``conf/win_bounds.yaml``: the training config of a one-step run plus the bounds."""

    seed: int = 2  # neither the training seed 0 nor the eval seed 1
    bounds: BoundsConfig = field(default_factory=BoundsConfig)


@dataclass
class FidelityConfig:
    """How precisely a calibration stage scores a world (docs/calibration.md, "Search method")."""

    seed: int = 2  # seed of the training-distribution states (never 0, 1 or what derives from them)
    one_step_states: int = 96  # [-] N of the one-step bounds (a), (a')
    one_step_draws: int = 8  # [-] R of the one-step bounds
    multi_step_states: int = 48  # [-] N of the multi-step bound (c)
    multi_step_draws: int = 8  # [-] R of the multi-step bound


@dataclass
class LandmarksStageConfig:
    """Stage 3 of the calibration: the training landmark count, by win fraction (docs/calibration.md)."""

    levels: list[int] = field(default_factory=lambda: [5, 10, 20])  # training world.num_landmarks levels
    default: int = 10  # [-] the level tied levels fall back to (today's value)
    score_landmarks: int = 10  # [-] landmarks of the states every level is scored on
    seed: int = 4  # seed of the scoring states (never 0, 1, or the other stages' 2 and 3)
    states: int = 400  # [-] N scoring states
    draws: int = 8  # [-] R draws per state (all scored)
    train: list[str] = field(default_factory=lambda: ["experiment=paper_one_step"])  # train/psdp.py overrides


@dataclass
class CalibrateConfig:
    stage: str = "screen"  # "screen" (stage 1), "confirm" (stage 2: the best) or "landmarks" (stage 3)
    worlds: int = 64  # [-] worlds of the Latin hypercube (stage 1)
    design_seed: int = 20261215  # numpy default_rng seed of the design
    horizon: int = 4  # [-] legs T of the multi-step bound
    top: int = 8  # [-] stage 2 re-scores the `top` worlds of stage 1
    screen_dir: str | None = None  # stage 2: the stage-1 run directory (holds screen.json)
    confirm_dir: str | None = None  # stage 3: the stage-2 run directory (holds confirm.json)
    jobs: int = 2  # [-] worlds scored in parallel (processes, one torch thread each)
    screen: FidelityConfig = field(default_factory=FidelityConfig)
    confirm: FidelityConfig = field(default_factory=lambda: FidelityConfig(3, 400, 16, 200, 8))
    landmarks: LandmarksStageConfig = field(default_factory=LandmarksStageConfig)


@dataclass
class CalibrateRunConfig(BoundsRunConfig):
    """Top level of ``conf/calibrate.yaml``: the bounds' config (the world every candidate starts from)
    plus the calibration."""

    calibrate: CalibrateConfig = field(default_factory=CalibrateConfig)


def register(cs: ConfigStore | None = None) -> None:
    cs = ConfigStore.instance() if cs is None else cs
    sim.register(cs)
    cs.store(name="psdp_schema", node=TrainConfig)
    cs.store(name="win_bounds_schema", node=BoundsRunConfig)
    cs.store(name="calibrate_schema", node=CalibrateRunConfig)
    cs.store(group="schema/policy", name="svm", node=SVMPolicyConfig)
    cs.store(group="schema/policy", name="mlp", node=MLPPolicyConfig)
    cs.store(group="schema/policy", name="value_mlp", node=ValueMLPPolicyConfig)
    cs.store(group="schema/policy", name="value_krr", node=ValueKRRPolicyConfig)
