"""What ``train/ppo.py`` builds from its config and how a PPO run lives in a run directory.

:class:`PPOTraining` checks every value (a :class:`~torchslam.config.build.ConfigError` naming its key),
builds the environment (:func:`torchslam.rl.factory.env_kwargs`) and its SB3 adapter, and creates or
restores the SB3 ``PPO`` model. The run directory is a :class:`torchslam.runs.TrainingRun` (the layout of a
PSDP or gradient run, so ``torchslam.load_policy`` and ``train/evaluate.py`` take it)::

    <run>/policy/manifest.json    header, config, steps, simulated_legs, trainer_state, complete
    <run>/policy/step_<t>.npz     pi_t: the deterministic actor at leg t (torchslam.policy.NetworkStep)
    <run>/policy/sb3_model.zip    SB3's own save of the model (trainer state; its SHA-256 in the manifest,
                                  verified before it is loaded)
    <run>/tb/                     TensorBoard: SB3's rollout/, train/, time/ scalars and slam/ ones

A checkpoint (every ``ppo.checkpoint_every`` legs, after the update that crosses it, and at the end)
writes the model, the exported steps and the manifest; a resumed run loads the model and continues to
``total_legs`` (the rollouts after the checkpoint are collected anew: resuming is exact in the leg count,
not byte-identical to an uninterrupted run).
"""

from __future__ import annotations

import io
import math
from typing import Any

import torch

from ..config import build
from ..config.ppo import PSDP_PAPER_LEGS, PPORunConfig
from ..policy import Policy
from ..runs import TrainingRun
from .env import ExplorationVectorEnv
from .export import policy_steps
from .factory import env_kwargs
from .sb3 import SB3VecEnv

STATE = "sb3_model.zip"


def psdp_legs(horizon: int) -> int:
    """Legs PSDP simulates at the paper's scale for horizon ``T``: ``161,000 T (T + 1) / 2`` (step ``t``
    values 161 controllers on 1000 states for ``T - t + 1`` legs)."""
    return PSDP_PAPER_LEGS * horizon * (horizon + 1) // 2


def _int(v: Any, key: str, low: int) -> int:
    if not (isinstance(v, int) and not isinstance(v, bool) and v >= low):
        raise build.ConfigError(f"{key}: must be an integer >= {low}, got {v!r}")
    return v


class PPOTraining:
    """Everything ``train/ppo.py`` builds from its config, every value checked.

    Attributes:
        cfg: the config (:class:`~torchslam.config.ppo.PPORunConfig`).
        env_kwargs: the environment's arguments; total_legs: the budget [legs = SB3 timesteps].
    """

    def __init__(self, cfg: PPORunConfig) -> None:
        build.dtype(cfg.dtype)
        build.device(cfg.device)
        build.check_threads(cfg.num_threads)
        if not cfg.log_every_s >= 0:
            raise build.ConfigError(f"log_every_s: must be >= 0, got {cfg.log_every_s}")
        _int(cfg.example_episodes, "example_episodes", 0)
        p = cfg.ppo
        for k in ("n_envs", "n_steps", "n_epochs", "checkpoint_every"):
            _int(getattr(p, k), f"ppo.{k}", 1)
        _int(p.batch_size, "ppo.batch_size", 2)  # SB3 normalises advantages per minibatch
        if p.total_legs is not None:
            _int(p.total_legs, "ppo.total_legs", 1)
        for k in ("learning_rate", "clip_range"):
            v = getattr(p, k)
            if not (math.isfinite(v) and v > 0):
                raise build.ConfigError(f"ppo.{k}: must be finite and > 0, got {v}")
        for k in ("gamma", "gae_lambda"):
            if not 0.0 <= getattr(p, k) <= 1.0:
                raise build.ConfigError(f"ppo.{k}: must be in [0, 1], got {getattr(p, k)}")
        for k in ("ent_coef", "vf_coef", "max_grad_norm"):
            v = getattr(p, k)
            if not (math.isfinite(v) and v >= 0):
                raise build.ConfigError(f"ppo.{k}: must be finite and >= 0, got {v}")
        if not math.isfinite(p.log_std_init):
            raise build.ConfigError(f"ppo.log_std_init: must be finite, got {p.log_std_init}")
        if not p.net_arch or any(not isinstance(h, int) or h < 1 for h in p.net_arch):
            raise build.ConfigError(
                f"ppo.net_arch: need at least one layer width >= 1, got {list(p.net_arch)}"
            )
        if p.activation not in ("tanh", "relu"):
            raise build.ConfigError(f"ppo.activation: must be tanh or relu, got {p.activation!r}")
        if cfg.env.observation != "waypoints":
            raise build.ConfigError(
                f"env.observation: train/ppo.py exports a Policy, which sees the waypoints only; "
                f"{cfg.env.observation!r} is an ablation of the environment (torchslam.rl), got {cfg.env.observation}"
            )
        self.cfg = cfg
        kw = env_kwargs(
            horizon=cfg.horizon,
            observation=cfg.env.observation,
            action=cfg.env.action,
            num_actions=_int(cfg.env.num_actions, "env.num_actions", 1),
            dtype=cfg.dtype,
            device=cfg.device,
            **{g: getattr(cfg, g) for g in ("world", "noise", "sensor", "controller", "actions", "filter")},
            reward=cfg.reward,
        )
        self.env_kwargs = kw
        self.total_legs = psdp_legs(cfg.horizon) if p.total_legs is None else p.total_legs
        self.action_set = kw["action_set"] if cfg.env.action == "discrete" else torch.zeros(0, 3)

    def env(self) -> ExplorationVectorEnv:
        return ExplorationVectorEnv(self.cfg.ppo.n_envs, **self.env_kwargs)

    def vec_env(self, seed: int) -> SB3VecEnv:
        return SB3VecEnv(self.env(), seed=seed)

    def model(self, venv: SB3VecEnv, state: bytes | None = None):
        """A new SB3 ``PPO`` on ``venv`` (seeded by ``seed``), or the one saved in ``state``."""
        from stable_baselines3 import PPO

        p, c = self.cfg.ppo, self.cfg
        if state is not None:
            return PPO.load(io.BytesIO(state), env=venv, device=c.device)
        act = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}[p.activation]
        kwargs: dict[str, Any] = {
            "net_arch": dict(pi=list(p.net_arch), vf=list(p.net_arch)),
            "activation_fn": act,
        }
        if c.env.action == "box":
            kwargs["log_std_init"] = p.log_std_init
        return PPO(
            "MlpPolicy",
            venv,
            learning_rate=p.learning_rate,
            n_steps=p.n_steps,
            batch_size=p.batch_size,
            n_epochs=p.n_epochs,
            gamma=p.gamma,
            gae_lambda=p.gae_lambda,
            clip_range=p.clip_range,
            ent_coef=p.ent_coef,
            vf_coef=p.vf_coef,
            max_grad_norm=p.max_grad_norm,
            policy_kwargs=kwargs,
            seed=c.seed,
            device=c.device,
            verbose=0,
        )

    def policy(self, model, env: ExplorationVectorEnv) -> Policy:
        """The exported deterministic policy ``pi_1..pi_T`` of ``model``."""
        return Policy(policy_steps(model, env), self.action_set)


def load_state(run: TrainingRun) -> bytes | None:
    """The saved SB3 model of a resumed run (checksum-verified), or ``None`` for a new one."""
    return run.trainer_state()


def save_checkpoint(run: TrainingRun, model, policy: Policy, legs: int) -> None:
    """Write the model, the exported steps and the manifest (``simulated_legs`` = ``legs``)."""
    buf = io.BytesIO()
    model.save(buf)
    for t, step in enumerate(policy.classifiers, start=1):
        run.record_step(t, step, {"legs": int(legs)})
    run.record_trainer_state(STATE, buf.getvalue(), timesteps=int(model.num_timesteps), simulated_legs=legs)
