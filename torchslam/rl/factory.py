"""The environment built from the training scripts' config groups, and its Gymnasium registration.

``make_vector(num_envs, **kwargs)`` (the ``vector_entry_point``) and ``make_single(**kwargs)`` (the
``entry_point``) take the keys of ``conf/ppo.yaml``: ``horizon``, ``window``, ``observation``,
``action``, ``num_actions``, ``dtype``, ``device``, and the groups ``world``, ``noise``, ``sensor``,
``controller``, ``actions``, ``filter``, ``reward`` as dicts of the keys to change (the rest keep the
schema defaults of :mod:`torchslam.config.sim`, the calibrated world)::

    env = gymnasium.make("torchslam/Exploration-v0", horizon=4, action="discrete")
    vec = gymnasium.make_vec("torchslam/Exploration-v0", num_envs=256, horizon=4, noise={"sigma_theta": 0.5})

A bad value is a :class:`~torchslam.config.build.ConfigError` naming its key.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym

from ..config import build
from ..config.psdp import RewardConfig
from ..config.sim import GROUPS
from .env import EnvSettings, ExplorationEnv, ExplorationVectorEnv

ENV_ID = "torchslam/Exploration-v0"
_TOP = ("horizon", "window", "observation", "action", "num_actions", "dtype", "device")


def _group(name: str, schema: type, values: Any) -> Any:
    """The schema dataclass of group ``name`` with ``values`` (a dict, a dataclass, or ``None``) applied."""
    if values is None:
        return schema()
    if dataclasses.is_dataclass(values):
        return values
    if not isinstance(values, dict):
        raise build.ConfigError(f"{name}: must be a mapping of its keys, got {values!r}")
    known = {f.name for f in dataclasses.fields(schema)}
    bad = sorted(set(values) - known)
    if bad:
        raise build.ConfigError(f"{name}.{bad[0]}: no such key (keys: {', '.join(sorted(known))})")
    return schema(**values)


def env_kwargs(
    *,
    horizon: int = 1,
    window: int | None = None,
    observation: str = "waypoints",
    action: str = "box",
    num_actions: int = 160,
    dtype: str = "float32",
    device: str = "cpu",
    **groups: Any,
) -> dict[str, Any]:
    """The keyword arguments of :class:`ExplorationVectorEnv` (less ``num_envs``) for these config values."""
    allowed = set(GROUPS) | {"reward"}
    bad = sorted(set(groups) - allowed)
    if bad:
        raise build.ConfigError(f"{bad[0]}: no such key (keys: {', '.join([*_TOP, *sorted(allowed)])})")
    g = {name: _group(name, schema, groups.get(name)) for name, schema in GROUPS.items()}
    reward = _group("reward", RewardConfig, groups.get("reward"))
    world = build.world_settings(g["world"])
    names = {
        "horizon": "horizon",
        "window": "window",
        "observation": "observation",
        "action": "action",
        "metric": "reward.metric",
        "corridor_width": "reward.corridor_width",
        "corridor_penalty": "reward.corridor_penalty",
    }
    with build.keys("", names):
        settings = EnvSettings(
            horizon=horizon,
            window=window,
            observation=observation,
            action=action,
            metric=reward.metric,
            corridor_width=reward.corridor_width,
            corridor_penalty=reward.corridor_penalty,
            world=world,
        )
    dt, dev = build.dtype(dtype), build.device(device)
    sim = build.simulator(
        noise=g["noise"], sensor=g["sensor"], controller=g["controller"], filter=g["filter"]
    )
    return {
        "sim": sim.to(dev),
        "settings": settings,
        "pose_cov": build.pose_cov(g["filter"]),
        "box": build.action_box(g["actions"]),
        "action_set": build.actions(g["actions"], num_actions) if action == "discrete" else None,
        "dtype": dt,
        "device": dev,
    }


def make_vector(num_envs: int = 1, **kwargs: Any) -> ExplorationVectorEnv:
    """The native vector environment of the config values ``kwargs`` (module docstring)."""
    kwargs.pop("render_mode", None)
    return ExplorationVectorEnv(num_envs, **env_kwargs(**kwargs))


def make_single(**kwargs: Any) -> ExplorationEnv:
    """The single-environment view of the config values ``kwargs`` (module docstring)."""
    kwargs.pop("render_mode", None)
    return ExplorationEnv(**env_kwargs(**kwargs))


def register() -> None:
    """Register :data:`ENV_ID` with Gymnasium (idempotent)."""
    if ENV_ID in gym.registry:
        return
    gym.register(
        id=ENV_ID,
        entry_point="torchslam.rl.factory:make_single",
        vector_entry_point="torchslam.rl.factory:make_vector",
        disable_env_checker=False,
    )
