"""A policy step that is a trained network's deterministic action: how a reinforcement-learning policy
(``train/ppo.py``, :mod:`torchslam.rl.export`) becomes step ``pi_t`` of a :class:`~torchslam.policy.Policy`.

The network reads the observation of :func:`torchslam.rl.env.observe` (``observation="waypoints"``)
built from the features the policy is handed (:func:`torchslam.mdp.waypoint_features`, ``(n, 2K)``) and
the step's fixed 0-based leg index ``n = t - 1``:

.. math::

    o = [r_1 / s, b_1 / \\pi, \\dots, r_K / s, b_K / \\pi, n / T], \\qquad
    h = f_L \\circ \\dots \\circ f_1 (o), \\ f_i(x) = \\phi(W_i x + b_i) \\ (\\phi \\text{ off on the last}),

and acts deterministically: ``output="box"``: ``a = lo + (hi - lo) (clip(h, -1, 1) + 1) / 2`` (the mean
of a Gaussian policy, SB3's ``predict(deterministic=True)``, mapped onto the spline box);
``output="discrete"``: the label ``argmax h`` into the policy's action set. No Stable-Baselines3 is
needed to load or run it; the weights are plain arrays (kind ``"rl_mlp"``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from torch import Tensor

ACTIVATIONS = {"tanh": torch.tanh, "relu": torch.relu}
OUTPUTS = ("box", "discrete")


class NetworkStep:
    """Step ``pi_t`` of a trained network policy (module docstring).

    Args:
        weights, biases: the ``L`` linear layers, ``W_i (out, in)``, ``b_i (out,)`` (float64 arrays).
        activation: ``"tanh"`` or ``"relu"`` between layers.
        output: ``"box"`` (3 outputs) or ``"discrete"`` (``A`` outputs).
        leg: the 0-based leg index ``n`` this step observes; horizon: ``T``.
        travel_scale: ``s`` [m], the range scale of the observation.
        low, high: ``(3,)`` the spline box (``output="box"``).
    """

    kind = "rl_mlp"

    def __init__(
        self,
        weights: list[np.ndarray],
        biases: list[np.ndarray],
        *,
        activation: str,
        output: str,
        leg: int,
        horizon: int,
        travel_scale: float,
        low: np.ndarray | None = None,
        high: np.ndarray | None = None,
        device: str = "cpu",
    ) -> None:
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation: must be one of {list(ACTIVATIONS)}, got {activation!r}")
        if output not in OUTPUTS:
            raise ValueError(f"output: must be one of {list(OUTPUTS)}, got {output!r}")
        if not weights or len(weights) != len(biases):
            raise ValueError(
                f"weights: need L >= 1 layers with one bias each, got {len(weights)}, {len(biases)}"
            )
        f64 = torch.float64
        self.W = [torch.as_tensor(np.asarray(w), dtype=f64, device=device) for w in weights]
        self.b = [torch.as_tensor(np.asarray(b), dtype=f64, device=device) for b in biases]
        for i, (w, b) in enumerate(zip(self.W, self.b)):
            if w.dim() != 2 or b.shape != (w.shape[0],) or (i and w.shape[1] != self.W[i - 1].shape[0]):
                raise ValueError(f"weights: layer {i} has shapes {tuple(w.shape)}, {tuple(b.shape)}")
        if not (isinstance(horizon, int) and horizon >= 1 and isinstance(leg, int) and 0 <= leg):
            raise ValueError(f"leg: need 0 <= leg and horizon >= 1, got leg {leg}, horizon {horizon}")
        if not (math.isfinite(travel_scale) and travel_scale > 0):
            raise ValueError(f"travel_scale: must be finite and > 0, got {travel_scale}")
        in_dim = self.W[0].shape[1] - 1
        if in_dim < 2 or in_dim % 2:
            raise ValueError(f"weights: the first layer must read 2K + 1 inputs, got {in_dim + 1}")
        self.in_dim, self.out_dim = in_dim, int(self.W[-1].shape[0])
        self.activation, self.output = activation, output
        self.leg, self.horizon, self.travel_scale = int(leg), int(horizon), float(travel_scale)
        self.continuous = output == "box"  # Policy.act uses act_torch (box) or predict_torch (discrete)
        if output == "box":
            if self.out_dim != 3 or low is None or high is None:
                raise ValueError(
                    f"output: box needs 3 outputs and the box bounds, got {self.out_dim} outputs"
                )
            self.low = torch.as_tensor(np.asarray(low), dtype=f64, device=device)
            self.high = torch.as_tensor(np.asarray(high), dtype=f64, device=device)
            if self.low.shape != (3,) or self.high.shape != (3,) or not bool((self.high > self.low).all()):
                raise ValueError(f"low, high: need (3,) bounds with high > low, got {low}, {high}")
        else:
            self.low = self.high = None

    def _forward(self, features: Tensor) -> Tensor:
        if features.dim() != 2 or features.shape[1] != self.in_dim:
            raise ValueError(f"features: want (n, {self.in_dim}), got {tuple(features.shape)}")
        x = features.to(device=self.W[0].device, dtype=torch.float64)
        scale = x.new_tensor([1.0 / self.travel_scale, 1.0 / math.pi]).repeat(self.in_dim // 2)
        x = x * scale
        x[:, 1::2] = x[:, 1::2].clamp(-1.0, 1.0)
        x = torch.cat((x, x.new_full((x.shape[0], 1), self.leg / self.horizon)), dim=1)
        phi = ACTIVATIONS[self.activation]
        for i, (w, b) in enumerate(zip(self.W, self.b)):
            x = x @ w.T + b
            if i < len(self.W) - 1:
                x = phi(x)
        return x

    def act_torch(self, features: Tensor) -> Tensor:
        """``(n, 3)`` spline actions (``output="box"``) in the dtype and on the device of ``features``."""
        if self.output != "box":
            raise TypeError("NetworkStep: a discrete step has labels, not actions (use predict_torch)")
        with torch.no_grad():
            h = self._forward(features)
            a = self.low + (self.high - self.low) * (h.clamp(-1.0, 1.0) + 1.0) * 0.5
        return a.to(device=features.device, dtype=features.dtype)

    def predict_torch(self, features: Tensor) -> Tensor:
        """``(n,)`` labels ``argmax h`` (``output="discrete"``)."""
        if self.output != "discrete":
            raise TypeError("NetworkStep: a box step has no action labels (use act_torch)")
        with torch.no_grad():
            return self._forward(features).argmax(1).to(features.device)

    def predict(self, X: np.ndarray) -> np.ndarray:
        return self.predict_torch(torch.as_tensor(np.asarray(X))).numpy().astype(np.int64)

    def fit(self, X: np.ndarray, y: np.ndarray, values: np.ndarray | None = None) -> NetworkStep:
        raise TypeError("NetworkStep: trained by reinforcement learning (train/ppo.py), not fitted on labels")

    # (de)serialisation ---------------------------------------------------------------------------------
    def to_arrays(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        arrays = {f"W{i}": w.cpu().numpy() for i, w in enumerate(self.W)}
        arrays.update({f"b{i}": b.cpu().numpy() for i, b in enumerate(self.b)})
        if self.output == "box":
            arrays.update(low=self.low.cpu().numpy(), high=self.high.cpu().numpy())
        meta = {
            "kind": self.kind,
            "layers": len(self.W),
            "activation": self.activation,
            "output": self.output,
            "leg": self.leg,
            "horizon": self.horizon,
            "travel_scale": self.travel_scale,
        }
        return arrays, meta

    @classmethod
    def from_arrays(
        cls, arrays: dict[str, np.ndarray], meta: dict[str, Any], device: str = "cpu"
    ) -> NetworkStep:
        n = int(meta["layers"])
        return cls(
            [arrays[f"W{i}"] for i in range(n)],
            [arrays[f"b{i}"] for i in range(n)],
            activation=meta["activation"],
            output=meta["output"],
            leg=int(meta["leg"]),
            horizon=int(meta["horizon"]),
            travel_scale=float(meta["travel_scale"]),
            low=arrays.get("low"),
            high=arrays.get("high"),
            device=device,
        )
