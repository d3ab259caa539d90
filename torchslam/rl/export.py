"""A trained Stable-Baselines3 actor-critic policy as the steps ``pi_1..pi_T`` of a
:class:`~torchslam.policy.Policy` (:class:`~torchslam.policy.network.NetworkStep`, plain arrays).

The actor of an SB3 ``ActorCriticPolicy`` on a flat observation is ``action_net(policy_net(o))``
(``mlp_extractor.policy_net`` a stack of ``Linear`` and activation layers); step ``t`` is that network
with the observation's leg index fixed at ``t - 1``, acting deterministically (the Gaussian's mean, or
the most probable index). :func:`policy_steps` checks the export against SB3's own
``predict(deterministic=True)`` on sampled observations before it returns.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from ..policy.network import NetworkStep
from .env import ExplorationVectorEnv, box_action

_ACTIVATIONS = {nn.Tanh: "tanh", nn.ReLU: "relu"}


def policy_steps(model, env: ExplorationVectorEnv, check: int = 64) -> list[NetworkStep]:
    """The ``T`` steps of the deterministic policy of SB3 ``model`` trained on ``env``.

    Args:
        model: an SB3 on-policy algorithm (``PPO``, ``A2C``) with an MLP ``ActorCriticPolicy``.
        env: the environment it was trained on (its horizon, observation scale and action space).
        check: observations of ``env``'s space on which the export must act as ``model.predict`` does.

    Raises:
        ValueError: an observation other than ``"waypoints"`` (the policy sees only the waypoints), or a
            network this export does not know.
    """
    s = env.settings
    if s.observation != "waypoints":
        raise ValueError(
            f"observation: a Policy sees the waypoints only; {s.observation!r} is an ablation of the "
            "environment and cannot be exported"
        )
    pol = model.policy
    layers = list(pol.mlp_extractor.policy_net) + [pol.action_net]
    W, b, acts = [], [], set()
    for m in layers:
        if isinstance(m, nn.Linear):
            W.append(m.weight.detach().double().cpu().numpy())
            b.append(m.bias.detach().double().cpu().numpy())
        elif type(m) in _ACTIVATIONS:
            acts.add(_ACTIVATIONS[type(m)])
        else:
            raise ValueError(f"policy: cannot export layer {type(m).__name__} (Linear, Tanh, ReLU only)")
    if len(acts) > 1:
        raise ValueError(f"policy: mixed activations {sorted(acts)}")
    output = "box" if s.action == "box" else "discrete"
    box = {"low": env.lo.numpy(), "high": env.hi.numpy()} if output == "box" else {}
    steps = [
        NetworkStep(
            W,
            b,
            activation=acts.pop() if acts else "tanh",
            output=output,
            leg=n,
            horizon=s.horizon,
            travel_scale=s.world.max_travel,
            **box,
        )
        for n in range(s.horizon)
    ]
    if check:
        _check(model, env, steps, check)
    return steps


def _check(model, env: ExplorationVectorEnv, steps: list[NetworkStep], n: int) -> None:
    """The exported steps act as ``model.predict(deterministic=True)`` on ``n`` observations per leg."""
    g = np.random.default_rng(0)
    K = env.settings.K
    r = g.uniform(0.0, 3.0 * K, (n, K)) * env.settings.world.max_travel
    th = g.uniform(-np.pi, np.pi, (n, K))
    feats = np.stack((r, th), -1).reshape(n, 2 * K)
    for step in steps:
        obs = np.concatenate(
            (
                np.stack((r / step.travel_scale, th / np.pi), -1).reshape(n, 2 * K),
                np.full((n, 1), step.leg / step.horizon),
            ),
            axis=1,
        ).astype(np.float32)
        ref, _ = model.predict(obs, deterministic=True)
        x = torch.as_tensor(feats, dtype=torch.float32)
        if step.output == "box":
            got = step.act_torch(x).double()
            want = box_action(
                torch.as_tensor(np.asarray(ref), dtype=torch.float64).reshape(n, 3), env.lo, env.hi
            )
            ok = torch.allclose(got, want, rtol=1e-4, atol=1e-4)
        else:
            ok = bool((step.predict_torch(x).numpy() == np.asarray(ref)).mean() > 0.99)
        if not ok:
            raise ValueError("policy: the exported network does not act as the SB3 model's predict()")
