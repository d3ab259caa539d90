"""Schemas of the simulator's configuration groups and the one place that turns them into objects.

Every number the paper leaves open lives here with its unit; ``docs/model.md`` gives the reasons. The
YAML groups ``conf/{world,noise,sensor,controller,actions,filter}/default.yaml`` extend these schemas, so
scripts reach the values as ``world.size``, ``noise.sigma_theta``, ``sensor.max_range``, ...
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch
from hydra.core.config_store import ConfigStore

from ..controller import ControllerParams
from ..ekf import BACKENDS, UPDATE_MODES
from ..motion import MotionModel
from ..rollout import Simulator
from ..sensor import RangeBearingSensor
from ..spline import ActionRanges, sample_action_set
from ..world import check_travel_range


@dataclass
class WorldConfig:
    size: float = 35.0  # [m] side of the square world (paper: 35 x 35)
    num_landmarks: int = 10  # [-] point landmarks, uniform over the world
    min_travel: float = 7.0  # [m] nearest next waypoint (paper Fig. 3: destinations >= 7 m away)
    max_travel: float = 15.0  # [m] farthest next waypoint ("maximum distance that we expect to travel")
    start_margin: float = 2.0  # [m] sampled start positions keep this distance from the walls


@dataclass
class NoiseConfig:
    """Odometry noise of eqs. (5)-(6): std = sigma * |command| + floor."""

    sigma_trans: float = 0.05  # [m/m]
    sigma_theta: float = 0.3  # [rad/rad]
    floor_trans: float = 0.0  # [m] per control step
    floor_theta: float = 0.0  # [rad] per control step


@dataclass
class SensorConfig:
    sigma_range: float = 0.1  # [m]
    sigma_bearing: float = 0.035  # [rad] (2 deg)
    max_range: float = 6.0  # [m]
    min_range: float = 0.05  # [m]
    fov: float = 2 * math.pi  # [rad] full field of view (omnidirectional)


@dataclass
class ControllerConfig:
    speed: float = 0.5  # [m/s]
    dt: float = 0.5  # [s] control (and sensing) period
    max_turn_rate: float = 1.0  # [rad/s]
    lookahead: float = 1.0  # [m]
    kp: float = 1.5  # [1/s]
    kd: float = 0.1  # [-]
    goal_tolerance: float = 0.3  # [m]
    min_speed_fraction: float = 0.1  # [-]
    path_samples: int = 101  # [-]
    carrot_window: int = 32  # [-] spline samples searched for the look-ahead point per step
    max_steps: int = 400  # [-] control-step cap per leg (reported when hit)
    hand_turn: str = "rate"  # hand point turn: rate (at max_turn_rate) or single (one odometry command)


@dataclass
class ActionConfig:
    """Ranges of the sampled spline action set (see :mod:`torchslam.spline`)."""

    start_scale: list[float] = field(default_factory=lambda: [0.05, 1.5])  # s_0 / D
    arrival_angle: list[float] = field(default_factory=lambda: [-0.5 * math.pi, 0.5 * math.pi])  # [rad]
    end_scale: list[float] = field(default_factory=lambda: [0.05, 1.5])  # s_1 / D
    seed: int = 0  # the action set is a fixed sample for this seed


@dataclass
class FilterConfig:
    initial_pose_std: list[float] = field(default_factory=lambda: [0.1, 0.1, 0.05])  # [m, m, rad]
    gate_prob: float | None = None  # chi-square innovation gate; null disables it
    update: str = "sequential"  # measurement update: sequential (per landmark) or joint (stacked)
    backend: str = "auto"  # sequential filter on CPU: auto (compiled if it builds), torch, cpp


GROUPS = {
    "world": WorldConfig,
    "noise": NoiseConfig,
    "sensor": SensorConfig,
    "controller": ControllerConfig,
    "actions": ActionConfig,
    "filter": FilterConfig,
}


def register(cs: ConfigStore | None = None) -> None:
    """Register every group's schema as ``<group>/<group>_schema`` in Hydra's ConfigStore."""
    cs = ConfigStore.instance() if cs is None else cs
    for group, node in GROUPS.items():
        cs.store(group=group, name=f"{group}_schema", node=node)


def check_device(device: str) -> None:
    """Raise ``ValueError`` naming ``device`` unless it is ``cpu`` or an available ``cuda[:n]``."""
    device = str(device)
    if not (device == "cpu" or device == "cuda" or device.startswith("cuda:")):
        raise ValueError(f"device: unknown device {device}")
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(f"device: {device} requested but CUDA is not available on this machine")


def controller_params(cfg: ControllerConfig) -> ControllerParams:
    return ControllerParams(
        speed=cfg.speed,
        dt=cfg.dt,
        max_turn_rate=cfg.max_turn_rate,
        lookahead=cfg.lookahead,
        kp=cfg.kp,
        kd=cfg.kd,
        goal_tolerance=cfg.goal_tolerance,
        min_speed_fraction=cfg.min_speed_fraction,
        path_samples=cfg.path_samples,
        carrot_window=cfg.carrot_window,
        hand_turn=cfg.hand_turn,
    )


def build_simulator(
    *,
    world: WorldConfig,
    noise: NoiseConfig,
    sensor: SensorConfig,
    controller: ControllerConfig,
    filter: FilterConfig,
) -> Simulator:
    """A :class:`~torchslam.rollout.Simulator` from the config groups (validates every value)."""
    if world.size <= 0 or not math.isfinite(world.size):
        raise ValueError(f"world.size: must be finite and > 0, got {world.size}")
    if world.num_landmarks < 0:
        raise ValueError(f"world.num_landmarks: must be >= 0, got {world.num_landmarks}")
    check_travel_range(
        world.min_travel, world.max_travel, world.size, ("world.min_travel", "world.max_travel")
    )
    motion = MotionModel(noise.sigma_trans, noise.sigma_theta, noise.floor_trans, noise.floor_theta)
    sens = RangeBearingSensor(
        sensor.sigma_range, sensor.sigma_bearing, sensor.max_range, sensor.fov, sensor.min_range
    )
    # item access: on a DictConfig, ``filter.update`` is the mapping's own ``update`` method
    update = filter["update"] if hasattr(filter, "keys") else filter.update
    if update not in UPDATE_MODES:
        raise ValueError(f"filter.update: expected one of {', '.join(UPDATE_MODES)}, got {update!r}")
    backend = filter["backend"] if hasattr(filter, "keys") else filter.backend
    if backend not in BACKENDS:
        raise ValueError(f"filter.backend: expected one of {', '.join(BACKENDS)}, got {backend!r}")
    return Simulator(
        motion,
        sens,
        controller_params(controller),
        controller.max_steps,
        filter.gate_prob,
        update=update,
        backend=backend,
    )


def initial_pose_cov(cfg: FilterConfig, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """``(3, 3)`` diagonal initial pose covariance from ``filter.initial_pose_std``."""
    std = torch.tensor(list(cfg.initial_pose_std), dtype=dtype)
    if std.shape != (3,) or not torch.isfinite(std).all() or (std < 0).any():
        raise ValueError(
            f"filter.initial_pose_std: need three finite values >= 0, got {list(cfg.initial_pose_std)}"
        )
    return torch.diag(std.square())


def action_set(cfg: ActionConfig, num_actions: int, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """``(A, 3)`` the sampled action set for these ranges and seed."""
    ranges = ActionRanges(tuple(cfg.start_scale), tuple(cfg.arrival_angle), tuple(cfg.end_scale))
    return sample_action_set(num_actions, ranges, seed=cfg.seed, dtype=dtype)
