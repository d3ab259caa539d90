"""Hyperparameter search over the keys of a training script, scored on the training seed only.

A study (``train/tune.py``) tunes the learner keys of one of ``train/psdp.py``, ``train/gradient.py`` or
``train/ppo.py``. Every trial trains a run of the script (its own run directory) and is scored by
:func:`validation_return`: the mean ``T``-leg return of the trained policy on ``states`` start states of
PSDP's proposal distribution drawn from the *training* seed's stream ``(seed, "tune-validation")``, its
noise from ``(seed, "tune-validation-noise")``, in the run's world, with the exact corridor penalty (the
objective of :meth:`torchslam.gradient.GradientLearner.validate`, on other states). No evaluation seed
is ever drawn: the held-out comparison (``train/evaluate.py``, ``benchmarks/compare_policies.py``)
stays held out.

The search space is a mapping ``key -> spec`` (:func:`parse_space`); only learner keys may be tuned
(:data:`FROZEN`: the world, the reward, the seed and the horizon define the objective). Leg accounting:
:func:`torchslam.runs.run_legs` counts the legs a run simulated; a study's tuning legs are those of its trials plus
their validations.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import torch

from .gradient import PolicyStep, episode_return
from .mdp import sample_start_states
from .noise import derive_seed
from .policy import Policy
from .rollout import Simulator
from .world import WorldSettings

SCRIPTS = ("psdp", "gradient", "ppo")
# top-level keys and groups that define the problem, not the learner: never tuned
FROZEN = ("world", "noise", "sensor", "controller", "filter", "reward", "actions", "seed", "horizon")
FROZEN += ("device", "dtype", "num_threads", "resume", "example_episodes", "log_every_s", "eval")
TYPES = ("float", "int", "categorical")


@dataclass(frozen=True)
class Param:
    """One dimension of the search space: ``float`` / ``int`` in ``[low, high]`` (``log``: log-uniform)
    or ``categorical`` over ``choices``."""

    key: str
    type: str
    low: float | None = None
    high: float | None = None
    log: bool = False
    choices: tuple[Any, ...] = ()

    def suggest(self, trial) -> Any:
        """The value of this key in an Optuna ``trial``."""
        if self.type == "float":
            return trial.suggest_float(self.key, self.low, self.high, log=self.log)
        if self.type == "int":
            return trial.suggest_int(self.key, int(self.low), int(self.high), log=self.log)
        return trial.suggest_categorical(self.key, list(self.choices))


def parse_space(space: Mapping[str, Mapping[str, Any]], script: str) -> list[Param]:
    """The search space ``{key: {type, low, high, log} | {type: categorical, choices}}``, checked.

    Raises:
        ValueError: a frozen key, an unknown type or a bad range, named by ``space.<key>``.
    """
    if script not in SCRIPTS:
        raise ValueError(f"script: must be one of {list(SCRIPTS)}, got {script!r}")
    if not space:
        raise ValueError("space: empty; give at least one key to tune, e.g. space.ppo.learning_rate")
    out = []
    for key, spec in space.items():
        name = f"space.{key}"
        if key.split(".")[0] in FROZEN:
            raise ValueError(f"{name}: {key.split('.')[0]} defines the objective and is not tuned")
        spec = dict(spec or {})
        t = spec.get("type")
        if t not in TYPES:
            raise ValueError(f"{name}.type: must be one of {list(TYPES)}, got {t!r}")
        if t == "categorical":
            choices = tuple(spec.get("choices") or ())
            if not choices:
                raise ValueError(f"{name}.choices: need at least one choice")
            out.append(Param(key, t, choices=choices))
            continue
        lo, hi, log = spec.get("low"), spec.get("high"), bool(spec.get("log", False))
        if not (
            isinstance(lo, (int, float)) and isinstance(hi, (int, float)) and math.isfinite(lo) and lo <= hi
        ):
            raise ValueError(f"{name}: need finite low <= high, got low {lo}, high {hi}")
        if log and lo <= 0:
            raise ValueError(f"{name}.low: must be > 0 with log: true, got {lo}")
        out.append(Param(key, t, float(lo), float(hi), log))
    return out


def override(key: str, value: Any) -> str:
    """A Hydra command-line override setting ``key`` to ``value``."""
    if isinstance(value, bool):
        v = str(value).lower()
    elif isinstance(value, (list, tuple)):
        v = "[" + ",".join(map(str, value)) + "]"
    else:
        v = repr(value) if isinstance(value, float) else str(value)
    return f"{key}={v}"


def validation_return(
    policy: Policy,
    sim: Simulator,
    *,
    world: WorldSettings,
    pose_cov: torch.Tensor,
    seed: int,
    states: int,
    metric: str = "trace",
    corridor: tuple[float | None, float] = (None, 0.0),
    dtype: torch.dtype = torch.float32,
) -> float:
    """Mean ``T``-leg return of ``policy`` on ``states`` training-seed start states (module docstring)."""
    T = policy.horizon
    g = torch.Generator().manual_seed(derive_seed(seed, "tune-validation"))
    st = sample_start_states(states, num_waypoints=T, world=world, pose_cov=pose_cov, generator=g)
    st = st.to(dtype=dtype)
    with torch.no_grad():
        ret, _ = episode_return(
            sim,
            [PolicyStep(policy, t) for t in range(1, T + 1)],  # Policy.act: each step's own features
            st,
            noise_seed=derive_seed(seed, "tune-validation-noise"),
            world=world,
            metric=metric,
            corridor=(corridor[0], corridor[1], None),
        )
    return float(ret.mean())
