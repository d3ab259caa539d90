"""Schemas of the simulator's configuration groups (the objects are built by :mod:`torchslam.config.build`).

Every number the paper leaves open lives here with its unit; ``docs/model.md`` gives the reasons. The
YAML groups ``conf/{world,noise,sensor,controller,actions,filter}/default.yaml`` extend these schemas, so
scripts reach the values as ``world.size``, ``noise.sigma_theta``, ``sensor.max_range``, ...
The defaults are the calibrated world (``docs/calibration.md``: 10 m sensor with
range-proportional noise, ``sigma_trans`` 0.02, 1 s control step, the wider spline box); the
``short_range`` YAML options restore the pre-calibration values. The library constructors
(``RangeBearingSensor``, ``ControllerParams``, ...) keep their own, pre-calibration, defaults.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from hydra.core.config_store import ConfigStore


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

    sigma_trans: float = 0.02  # [m/m]
    sigma_theta: float = 0.3  # [rad/rad]
    floor_trans: float = 0.0  # [m] per control step
    floor_theta: float = 0.0  # [rad] per control step


@dataclass
class SensorConfig:
    sigma_range: float = 0.1  # [m] (constant) or [m/m] (proportional)
    sigma_bearing: float = 0.035  # [rad] (2 deg)
    max_range: float = 10.0  # [m]
    min_range: float = 0.05  # [m]
    fov: float = 2 * math.pi  # [rad] full field of view (omnidirectional)
    # range std: constant = sigma_range [m]; proportional = sigma_range [m/m] x range (torchslam/sensor.py)
    noise_model: str = "proportional"


@dataclass
class ControllerConfig:
    speed: float = 0.5  # [m/s]
    dt: float = 1.0  # [s] control (and sensing) period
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

    start_scale: list[float] = field(default_factory=lambda: [0.05, 2.5])  # s_0 / D
    arrival_angle: list[float] = field(default_factory=lambda: [-0.75 * math.pi, 0.75 * math.pi])  # [rad]
    end_scale: list[float] = field(default_factory=lambda: [0.05, 2.5])  # s_1 / D
    seed: int = 0  # the action set is a fixed sample for this seed


@dataclass
class FilterConfig:
    initial_pose_std: list[float] = field(default_factory=lambda: [0.1, 0.1, 0.05])  # [m, m, rad]
    gate_prob: float | None = None  # chi-square innovation gate; null disables it
    update: str = "sequential"  # measurement update: sequential (per landmark) or joint (stacked)
    backend: str = "auto"  # sequential filter on CPU: auto (compiled if it builds), torch, cpp
    whole_leg: bool = True  # forward-only CPU legs in the whole-leg compiled pass where it applies


GROUPS = {
    "world": WorldConfig,
    "noise": NoiseConfig,
    "sensor": SensorConfig,
    "controller": ControllerConfig,
    "actions": ActionConfig,
    "filter": FilterConfig,
}


def register(cs: ConfigStore | None = None) -> None:
    """Register every group's schema as ``schema/<group>/<group>`` in Hydra's ConfigStore (not in the group itself, so a schema is not one of the group's options)."""
    cs = ConfigStore.instance() if cs is None else cs
    for group, node in GROUPS.items():
        cs.store(group=f"schema/{group}", name=group, node=node)
