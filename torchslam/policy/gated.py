"""A step that plays a reference policy's action where the next waypoint lies behind the robot: the
gradient actor's *fallback* (``gradient.fallback_bearing``).

On the legs whose next waypoint is behind the robot (a U-turn of 8-14 m), a small change of the spline
changes which landmarks stay in view, and the final pose uncertainty of the same trial (the same noise)
jumps by up to 15x between two nearly equal splines: the pathwise gradient there is the derivative of a
function that is smooth only piecewise (Suh et al., "Do differentiable simulators give better policy
gradients?", ICML 2022, Sec. 3: empirical bias of the first-order estimate on stiff / discontinuous
returns). On the development trials of issue 30 the actor's mean loss against PSDP-SVM came from a
handful of such legs (``docs/research/2026-12-25-gradient-paired.md``). The gated step keeps the actor
where its gradient is trustworthy and hands the rest to the reference:

.. math::

    \\pi(x) = \\begin{cases} \\pi_\\text{ref}(x) & |b_1(x)| > \\beta \\\\ \\pi_\\text{actor}(x) & \\text{else}
    \\end{cases}

with ``b_1`` the robot-frame bearing of the next waypoint (column 1 of
:func:`torchslam.mdp.waypoint_features`) and ``beta = max_bearing`` [rad]. The reference is any
step of a policy over an action set (PSDP's SVM, MLP, constant, ...), read through its own
``input_width``; its decision carries no gradient.

**Residual** (``residual=True``; residual policy learning, Silver et al., arXiv:1812.06298, 2018): where
the actor decides, it adds its offset from the box centre to the reference's action,

.. math::

    \\pi_\\text{actor}(x) = \\mathrm{clip}\\big(\\pi_\\text{ref}(x) + a(x) - c,\\ \\text{low},\\ \\text{high}\\big),
    \\qquad c = \\text{low} + (\\text{high} - \\text{low}) / 2,

so an actor whose output layer is zero (a fresh :class:`~torchslam.policy.actor.SplineActor`: ``a = c``,
to the bit wherever torch's ``sigmoid(0)`` is ``1/2``) plays the reference exactly, however discontinuous the reference's decisions are (an SVM over
160 actions, which an MLP fitted to it cannot reproduce), and training learns corrections to it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from torch import Tensor

from .actor import SplineActor
from .base import step_action


class GatedStep:
    """``actor`` where ``|b_1| <= max_bearing``, ``reference`` (over ``actions``) elsewhere (module docstring).

    Args:
        actor: the continuous step (features ``(B, actor.in_dim)``, the leading columns of the features).
        reference: a step over an action set (``predict_torch`` labels) or a continuous one (``act_torch``).
        actions: ``(A, 3)`` the reference's action set (``(0, 3)`` for a continuous reference).
        max_bearing: ``beta`` in ``(0, pi]`` [rad] (``pi``: no state falls back).
        residual: the actor's rows are the reference's action plus the actor's offset (module docstring).
    """

    kind = "gated"
    continuous = True  # Policy.act uses act_torch's output

    def __init__(
        self, actor: SplineActor, reference: Any, actions: Tensor, max_bearing: float, residual: bool = False
    ) -> None:
        b = max_bearing
        if isinstance(b, bool) or not isinstance(b, (int, float)) or not (0 < b <= math.pi):
            raise ValueError(f"max_bearing: must be in (0, pi] rad, got {b!r}")
        if getattr(reference, "continuous", False) is False and (actions.dim() != 2 or actions.shape[1] != 3):
            raise ValueError(f"actions: want the reference's (A, 3) action set, got {tuple(actions.shape)}")
        if not isinstance(residual, bool):
            raise ValueError(f"residual: must be true or false, got {residual!r}")
        self.actor, self.reference, self.actions, self.max_bearing = actor, reference, actions, float(b)
        self.residual = residual

    def fallback(self, features: Tensor) -> Tensor:
        """``(B,)`` bool: the rows of ``features (B, F)`` the reference decides (``|b_1| > beta``)."""
        return features[:, 1].abs() > self.max_bearing

    def reference_action(self, features: Tensor) -> Tensor:
        """``(B, 3)`` the reference's actions for ``features (B, F)``, without a graph."""
        with torch.no_grad():
            return step_action(self.reference, features.detach(), self.actions)

    def __call__(self, features: Tensor) -> Tensor:
        """``(B, 3)`` actions for ``features (B, F)``, differentiable through the actor's rows."""
        a = self.actor
        own = a(features[:, : a.in_dim])
        gate = self.fallback(features)
        if self.residual:  # the reference plus the actor's offset from the centre (0 for a fresh actor)
            ref = self.reference_action(features).to(own.dtype)
            own = torch.minimum(torch.maximum(ref + (own - (a.low + (a.high - a.low) * 0.5)), a.low), a.high)
            return torch.where(gate[:, None], ref, own)
        if not bool(gate.any()):
            return own
        return torch.where(gate[:, None], self.reference_action(features).to(own.dtype), own)

    def act_torch(self, features: Tensor) -> Tensor:
        """``(B, 3)`` actions without a graph, in the dtype and on the device of ``features``."""
        if self.actor.low.device != features.device:
            self.actor.to(features.device)
        with torch.no_grad():
            return self(features).to(features.dtype)

    def predict_torch(self, features: Tensor) -> Tensor:
        raise TypeError("GatedStep: a continuous policy step has no action labels (use act_torch)")

    # (de)serialisation: the two steps' arrays prefixed "actor." / "reference.", their metadata nested
    def to_arrays(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        a_arr, a_meta = self.actor.to_arrays()
        r_arr, r_meta = self.reference.to_arrays()
        width = getattr(self.reference, "input_width", None)
        if width is not None:
            r_meta = {**r_meta, "input_width": int(width)}
        arrays = {f"actor.{k}": v for k, v in a_arr.items()}
        arrays.update({f"reference.{k}": v for k, v in r_arr.items()})
        arrays["reference_actions"] = self.actions.detach().double().cpu().numpy()
        meta = {
            "kind": self.kind,
            "max_bearing": self.max_bearing,
            "residual": self.residual,
            "actor": a_meta,
            "reference": r_meta,
        }
        return arrays, meta
