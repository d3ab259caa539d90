"""Stable-Baselines3 adapter: the native vector environment as an SB3 ``VecEnv`` (no Python env per copy).

SB3 resets a finished copy in the same step (its ``obs`` is the new episode's first, the last one in
``infos[i]["terminal_observation"]``), where Gymnasium's vector env resets it at the next step
(``NEXT_STEP``). The adapter converts: after every step it resets the copies that terminated at once
(``reset(options={"reset_mask": done})``), so SB3 never sees an autoreset step and every SB3 timestep of a
copy is one simulated leg. It also records what ``VecMonitor`` would (``infos[i]["episode"]``: the return
``r``, the legs ``l`` and the wall time ``t`` of a finished episode), and ``TimeLimit.truncated`` is always
false (episodes end by termination at leg ``T``). Isaac Lab's ``Sb3VecEnvWrapper`` and ManiSkill's
``ManiSkillSB3VectorEnv`` adapt their batched simulators the same way.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvStepReturn

from .env import ExplorationVectorEnv


class SB3VecEnv(VecEnv):
    """SB3 view of an :class:`~torchslam.rl.env.ExplorationVectorEnv` (module docstring).

    Args:
        env: the native vector environment.
        seed: the seed of the first reset (SB3's ``seed()`` sets it too).
    """

    def __init__(self, env: ExplorationVectorEnv, seed: int | None = None) -> None:
        self.env = env
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)
        self._first_seed = seed
        self._actions: np.ndarray | None = None
        self._ret = np.zeros(self.num_envs)
        self._len = np.zeros(self.num_envs, dtype=np.int64)
        self._t0 = time.perf_counter()

    @property
    def legs(self) -> int:
        """Legs simulated by the environment (every SB3 timestep of a copy is one leg)."""
        return self.env.legs

    def reset(self) -> np.ndarray:
        seed, self._first_seed = self._first_seed, None  # the adapter's own seed first, then SB3's seed()
        if seed is None and self._seeds and self._seeds[0] is not None:
            seed = self._seeds[0]
        obs, _ = self.env.reset(seed=None if seed is None else int(seed))
        self._reset_seeds()
        self._reset_options()
        self._ret[:], self._len[:] = 0.0, 0
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait: call step_async first")
        actions, self._actions = self._actions, None
        obs, reward, terminated, truncated, info = self.env.step(actions)
        done = terminated | truncated
        self._ret += reward
        self._len += 1
        infos: list[dict[str, Any]] = [
            {k: v[i] for k, v in info.items() if not k.startswith("_")} for i in range(self.num_envs)
        ]
        if done.any():
            now = round(time.perf_counter() - self._t0, 6)
            for i in np.flatnonzero(done):
                infos[i]["terminal_observation"] = obs[i].copy()
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
                infos[i]["episode"] = {"r": float(self._ret[i]), "l": int(self._len[i]), "t": now}
            self._ret[done], self._len[done] = 0.0, 0
            new, _ = self.env.reset(options={"reset_mask": done})
            obs = np.where(done[:, None], new, obs)
        return obs, reward.astype(np.float32), done, infos

    def close(self) -> None:
        self.env.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(self.env, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        if list(self._get_indices(indices)) != list(range(self.num_envs)):
            raise ValueError(f"set_attr: the copies share one batched environment; set {attr_name} on all")
        setattr(self.env, attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        out = getattr(self.env, method_name)(*method_args, **method_kwargs)
        return [out for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None] * self.num_envs
