"""Schema of ``train/ppo.py``: PPO (Stable-Baselines3) on the Gymnasium environment of :mod:`torchslam.rl`.

``conf/ppo.yaml`` extends :class:`PPORunConfig`; the simulator groups and ``reward`` are those of
``train/psdp.py`` and ``train/gradient.py`` (:mod:`torchslam.config.sim`,
:class:`~torchslam.config.psdp.RewardConfig`), so a PPO run of the same world shares their keys.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from hydra.core.config_store import ConfigStore

from . import sim
from .psdp import RewardConfig

PSDP_PAPER_LEGS = 161_000  # [legs] PSDP at the paper's scale, one leg: (160 actions + hand) x 1000 states


@dataclass
class EnvConfig:
    """The environment's options (:class:`torchslam.rl.EnvSettings`; docs/rl.md)."""

    action: str = "box"  # "box": Box(3) over the spline box; "discrete": Discrete(A) on PSDP's action set
    observation: str = (
        "waypoints"  # "waypoints" (the paper's features) or "belief" (ablation, not exportable)
    )
    num_actions: int = 160  # [-] A of action=discrete (PSDP's psdp.num_actions)


@dataclass
class PPOConfig:
    """Stable-Baselines3 PPO (its defaults where not said; reasons in docs/rl.md)."""

    total_legs: int | None = None  # [legs] = SB3 timesteps; null: PSDP's paper scale, 161,000 T(T+1)/2
    n_envs: int = 256  # [-] copies stepped as one batch
    n_steps: int = 8  # [legs per copy] rollout length (n_envs x n_steps legs per update)
    batch_size: int = 256  # [-] minibatch
    n_epochs: int = 10
    learning_rate: float = 3e-4
    gamma: float = 1.0  # the MDP's (undiscounted T-leg return)
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    log_std_init: float = 0.0  # box actions: initial log std of the Gaussian (in normalised units)
    net_arch: list[int] = field(default_factory=lambda: [64, 64])  # actor and critic hidden layers
    activation: str = "tanh"  # "tanh" or "relu"
    checkpoint_every: int = 16384  # [legs] trainer state and exported policy at least this often


@dataclass
class PPORunConfig:
    """Top level of ``conf/ppo.yaml``."""

    horizon: int = 1  # T: legs per episode (steps pi_1..pi_T of the exported policy)
    seed: int = 0
    device: str = "cpu"  # the simulation and the networks
    dtype: str = "float32"  # simulation dtype
    num_threads: int = 1
    resume: bool = False  # continue the run in hydra.run.dir from its last checkpoint
    example_episodes: int = 4
    log_every_s: float = 10.0
    env: EnvConfig = field(default_factory=EnvConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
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
    cs.store(name="ppo_schema", node=PPORunConfig)
