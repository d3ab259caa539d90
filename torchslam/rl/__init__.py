"""Reinforcement-learning interfaces: the exploration MDP as a natively batched Gymnasium vector
environment (:mod:`~torchslam.rl.env`, registered as ``torchslam/Exploration-v0`` on import), its
Stable-Baselines3 adapter (:mod:`~torchslam.rl.sb3`) and the export of a trained SB3 policy as a
:class:`~torchslam.policy.Policy` (:mod:`~torchslam.rl.export`). Needs the optional extra ``[rl]``
(``gymnasium``; ``stable-baselines3`` for the adapter). Guide: ``docs/rl.md``."""

from .env import EnvSettings, ExplorationEnv, ExplorationVectorEnv
from .factory import ENV_ID, make_single, make_vector, register

register()

__all__ = ["ENV_ID", "EnvSettings", "ExplorationEnv", "ExplorationVectorEnv", "make_single", "make_vector"]
