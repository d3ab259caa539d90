"""Schema of ``train/gradient.py``: the gradient-trained neural policy (:mod:`torchslam.gradient`).

``conf/gradient.yaml`` extends :class:`GradientRunConfig`; the simulator groups and ``reward`` are the
ones ``train/psdp.py`` uses (:mod:`torchslam.config.sim`, :class:`~torchslam.config.psdp.RewardConfig`),
so a gradient run and a PSDP run of the same world share every key but their learner's.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from hydra.core.config_store import ConfigStore

from . import sim
from .psdp import RewardConfig


@dataclass
class GradientConfig:
    """The learner (:class:`torchslam.gradient.GradientSettings`; reasons in docs/differentiable.md)."""

    iterations: int = 30  # [-] Adam steps (iterations x batch x T legs: below PSDP's paper scale)
    batch: int = 2048  # [-] start states per iteration; noise fixed within a batch, fresh every iteration
    lr: float = 0.012  # peak learning rate
    lr_final: float = 0.1  # [-] final learning rate / lr (cosine decay)
    warmup_iterations: int = 2  # [-] linear learning-rate warm-up
    grad_clip: float = 1.0  # global gradient-norm clip; 0 disables
    truncate: int = 0  # [legs] backpropagation window (SHAC-style truncation); 0: the whole return
    smooth_saturation: bool = True  # tanh turn-rate saturation in the training pass only
    hidden: list[int] = field(default_factory=lambda: [64, 64])  # actor hidden layers (tanh)
    validation_states: int = 128  # [-] fixed training-seed states scored in the unmodified simulator
    validate_every: int = 2  # [iterations]; 0 disables validation and keep_best
    keep_best: bool = True  # save the best validated actors, not the last
    # with keep_best, save an iterate only if it also ends below gradient.init_policy's policy on more than
    # this fraction of the validation states (docs/differentiable.md); null: the validated mean alone decides
    keep_best_win: float | None = None
    checkpoint_every: int = 25  # [iterations] policy files and resumable trainer state
    init_from: str | None = None  # a gradient run directory: its actors start this run's (warm start)
    # a PSDP run directory of the same world and horizon: the actors are first fitted to its decisions
    # (torchslam.gradient.distill; docs/research/2026-12-25-gradient-warm-start.md)
    init_policy: str | None = None
    distill_states: int = 8192  # [-] training-seed start states the actors are fitted on (init_policy)
    distill_steps: int = 1000  # [-] full-batch Adam steps per actor (init_policy)
    distill_lr: float = 0.01  # peak learning rate of the fit, cosine to a tenth (init_policy)
    # what a leg earns: "power": (u_k^p - u_{k+1}^p) / p of the metric u, between "return" (the drop, p = 1)
    # and "log_ratio" (the relative drop, p -> 0); docs/research/2026-12-25-gradient-power-objective.md
    objective: str = "power"
    objective_power: float = 0.25  # [-] p in (0, 1] of objective=power
    estimator: str = "pathwise"  # "pathwise" (backpropagation) or "zeroth_order" (antithetic smoothing)
    zo_sigma: float = 0.1  # [box widths] zeroth-order smoothing scale
    zo_pairs: int = 4  # [-] zeroth-order antithetic pairs per state
    zo_shaping: str = "difference"  # "difference", "sign" or "mixed" of each pair's returns
    zo_mix: float = 1.0  # [-] kappa of zo_shaping=mixed: sign(d) + kappa d / mean|d| (docs/differentiable.md)
    train_legs: list[int] | None = None  # 1-based legs whose actors are trained (others fixed); null: all
    # the paired term: each state also earns paired_weight * sigmoid((log u_ref - log u) / paired_temperature)
    # of its final uncertainty u against init_policy's policy on the same states and noise (torchslam.gradient)
    paired_weight: float = 0.0  # lambda [reward units]; 0: off (needs gradient.init_policy)
    paired_temperature: float = 0.01  # tau [log uncertainty]: differences of a few % are decided
    # the fallback: where the next waypoint's robot-frame bearing exceeds this, init_policy's action is played
    # (training, validation and the saved policy; torchslam.policy.gated); null: off (needs gradient.init_policy)
    fallback_bearing: float | None = None  # [rad] in (0, pi]
    # the residual: each actor adds its offset to init_policy's action; the actors start fresh (they then
    # play init_policy exactly) instead of distilled (torchslam.policy.gated)
    residual: bool = False


@dataclass
class GradientRunConfig:
    """Top level of ``conf/gradient.yaml``."""

    horizon: int = 1  # T: legs of the return, actors pi_1..pi_T
    seed: int = 0
    device: str = "cpu"  # "cpu" or "cuda"
    dtype: str = "float32"  # simulation dtype (the actors follow)
    num_threads: int = 1  # torch intra-op threads; 0 keeps torch's default
    resume: bool = False  # continue the run in hydra.run.dir from its last checkpoint
    example_episodes: int = 4  # learned-vs-hand trajectories drawn at the end
    log_every_s: float = 10.0  # [s] progress line period
    gradient: GradientConfig = field(default_factory=GradientConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    world: sim.WorldConfig = field(default_factory=sim.WorldConfig)
    noise: sim.NoiseConfig = field(default_factory=sim.NoiseConfig)
    sensor: sim.SensorConfig = field(default_factory=sim.SensorConfig)
    controller: sim.ControllerConfig = field(default_factory=sim.ControllerConfig)
    actions: sim.ActionConfig = field(default_factory=sim.ActionConfig)
    filter: sim.FilterConfig = field(default_factory=sim.FilterConfig)


def register(cs: ConfigStore | None = None) -> None:
    cs = ConfigStore.instance() if cs is None else cs
    sim.register(cs)
    cs.store(name="gradient_schema", node=GradientRunConfig)
