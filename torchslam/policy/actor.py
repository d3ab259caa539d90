"""A continuous spline policy step: an MLP from waypoint features to the three spline parameters.

Where a classifier (:mod:`~torchslam.policy.base`) picks one of the ``A`` sampled actions, a
:class:`SplineActor` outputs the action itself, squashed into the action box
``[lo, hi] = [(s_0^lo, alpha^lo, s_1^lo), (s_0^hi, alpha^hi, s_1^hi)]`` (:class:`~torchslam.spline.ActionRanges`):

.. math::

    a(x) = lo + (hi - lo) \\odot \\sigma\\big(f_\\theta((x - m) / s)\\big),

``f_theta`` an MLP with ``tanh`` hidden layers, ``x (n, 2K)`` the features of
:func:`torchslam.mdp.waypoint_features`, ``m, s`` fixed feature scales (set once from sampled training
states, saved with the weights). The output layer starts at zero, so a fresh actor takes the centre of
the box everywhere. It is differentiable in its parameters and its input, which is what
:mod:`torchslam.gradient` trains it with: the return of the simulated legs, backpropagated through the
simulator. Saved as plain arrays (kind ``"actor_mlp"``), like every policy file.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from ..spline import ACTION_DIM


class SplineActor(nn.Module):
    """MLP actor ``(n, in_dim)`` features -> ``(n, 3)`` spline actions inside the box (module docstring).

    Args:
        in_dim: number of features ``2K``.
        low, high: ``(3,)`` the action box [s_0 (-), alpha (rad), s_1 (-)].
        hidden: widths of the ``tanh`` hidden layers.
        feature_mean, feature_scale: ``(in_dim,)`` standardisation of the features (default 0 and 1).
        seed: initialisation seed.
    """

    kind = "actor_mlp"
    continuous = True  # Policy.act uses the output itself, not an index into an action set

    def __init__(
        self,
        in_dim: int,
        low: Tensor | np.ndarray,
        high: Tensor | np.ndarray,
        hidden: tuple[int, ...] = (64, 64),
        feature_mean: Tensor | np.ndarray | None = None,
        feature_scale: Tensor | np.ndarray | None = None,
        seed: int = 0,
    ) -> None:
        super().__init__()
        if in_dim < 1:
            raise ValueError(f"in_dim: must be >= 1, got {in_dim}")
        if not hidden or any(int(h) < 1 for h in hidden):
            raise ValueError(f"hidden: need at least one layer width >= 1, got {list(hidden)}")
        f64 = torch.float64
        low, high = torch.as_tensor(low, dtype=f64), torch.as_tensor(high, dtype=f64)
        if low.shape != (ACTION_DIM,) or high.shape != (ACTION_DIM,) or not bool((high > low).all()):
            raise ValueError(
                f"low, high: need (3,) bounds with high > low, got {low.tolist()}, {high.tolist()}"
            )
        mean = (
            torch.zeros(in_dim, dtype=f64)
            if feature_mean is None
            else torch.as_tensor(feature_mean, dtype=f64)
        )
        scale = (
            torch.ones(in_dim, dtype=f64)
            if feature_scale is None
            else torch.as_tensor(feature_scale, dtype=f64)
        )
        if mean.shape != (in_dim,) or scale.shape != (in_dim,) or not bool((scale > 0).all()):
            raise ValueError(f"feature_scale: need ({in_dim},) values > 0, got {scale.tolist()}")
        self.in_dim, self.hidden, self.seed = int(in_dim), tuple(int(h) for h in hidden), int(seed)
        self.register_buffer("low", low)
        self.register_buffer("high", high)
        self.register_buffer("feature_mean", mean)
        self.register_buffer("feature_scale", scale)
        layers: list[nn.Module] = []
        d = self.in_dim
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(self.seed)
            for h in self.hidden:
                layers += [nn.Linear(d, h, dtype=f64), nn.Tanh()]
                d = h
            out = nn.Linear(d, ACTION_DIM, dtype=f64)
        nn.init.zeros_(out.weight)
        nn.init.zeros_(out.bias)
        self.net = nn.Sequential(*layers, out)

    def forward(self, features: Tensor) -> Tensor:
        """``(n, 3)`` actions for ``(n, in_dim)`` features, differentiable in both (the actor's dtype)."""
        if features.dim() != 2 or features.shape[1] != self.in_dim:
            raise ValueError(f"features: want (n, {self.in_dim}), got {tuple(features.shape)}")
        z = self.net((features.to(self.low.dtype) - self.feature_mean) / self.feature_scale)
        return self.low + (self.high - self.low) * torch.sigmoid(z)

    def act_torch(self, features: Tensor) -> Tensor:
        """``(n, 3)`` actions without a graph, in the dtype and on the device of ``features``."""
        p = self.low
        if p.device != features.device:
            self.to(features.device)
        with torch.no_grad():
            return self(features).to(features.dtype)

    def predict_torch(self, features: Tensor) -> Tensor:
        raise TypeError("SplineActor: a continuous policy step has no action labels (use act_torch)")

    def widened(self, in_dim: int, feature_mean: Tensor, feature_scale: Tensor, seed: int = 0) -> SplineActor:
        """A copy that reads ``in_dim >= self.in_dim`` features and computes this actor's output from the
        first ``self.in_dim`` of them, exactly: ``widened(x) == self(x[:, :self.in_dim])``.

        The weights of the added inputs start at zero (their standardisation is ``feature_mean``,
        ``feature_scale`` ``(in_dim,)``, of which the first ``self.in_dim`` entries are replaced by this
        actor's), so training can give them weight. This is how a one-step actor starts a ``T``-step one
        (:mod:`torchslam.gradient`, ``init_from``): the features of the next waypoint come first.
        """
        if in_dim < self.in_dim:
            raise ValueError(f"in_dim: must be >= the actor's {self.in_dim}, got {in_dim}")
        k = self.in_dim
        mean = torch.as_tensor(feature_mean, dtype=torch.float64).clone()
        scale = torch.as_tensor(feature_scale, dtype=torch.float64).clone()
        mean[:k], scale[:k] = self.feature_mean.double().cpu(), self.feature_scale.double().cpu()
        out = SplineActor(in_dim, self.low, self.high, self.hidden, mean, scale, seed=seed)
        src = {n: v.detach().double().cpu() for n, v in self.net.state_dict().items()}
        first = out.net[0].weight.detach().clone().zero_()
        first[:, :k] = src["0.weight"]
        src["0.weight"] = first
        out.net.load_state_dict(src)
        return out.to(device=self.low.device, dtype=self.low.dtype)

    # (de)serialisation ---------------------------------------------------------------------------------
    def to_arrays(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        arrays = {k: v.detach().double().cpu().numpy() for k, v in self.state_dict().items()}
        meta = {"kind": self.kind, "in_dim": self.in_dim, "hidden": list(self.hidden)}
        return arrays, meta

    @classmethod
    def from_arrays(
        cls, arrays: dict[str, np.ndarray], meta: dict[str, Any], device: str = "cpu"
    ) -> SplineActor:
        obj = cls(
            int(meta["in_dim"]),
            arrays["low"],
            arrays["high"],
            hidden=tuple(meta["hidden"]),
            feature_mean=arrays["feature_mean"],
            feature_scale=arrays["feature_scale"],
        )
        try:
            obj.load_state_dict({k: torch.as_tensor(v) for k, v in arrays.items()}, strict=True)
        except RuntimeError as e:  # arrays that do not fit the metadata
            raise ValueError(" ".join(str(e).split())[:300]) from None
        return obj.to(device).eval()
