"""Cost-sensitive per-step policies: regress the value of every action, act by the argmax.

PSDP's step ``t`` is a cost-sensitive classification problem (Bagnell et al. 2003, Sec. 3): find
``pi_t`` maximising ``sum_s V(s, pi_t(s))``. The paper keeps one number of each state's value vector,
its argmax label; a regressor of the whole vector ``V(s, .)`` (one output per action, as public PSDP
code such as Microsoft's Intrepid does) uses all ``A`` values and acts by

.. math::

    \\pi_t(x) = \\arg\\max_a \\hat V(x, a).

The targets are the values centred per state and scaled by one number,

.. math::

    Y_{sa} = \\frac{V(s, a) - \\frac{1}{A} \\sum_{a'} V(s, a')}{\\sigma}, \\qquad
    \\sigma = \\operatorname{std}_{s, a}\\Big(V(s, a) - \\frac{1}{A} \\sum_{a'} V(s, a')\\Big):

the state's mean value does not change its argmax but dominates the variance of ``V`` (the belief a
state starts from, its landmark draw; common random numbers make it shared by all actions), and one
scale for all actions keeps the argmax of the prediction that of the unscaled values. Both regressors
here take the same targets and satisfy :class:`~torchslam.policy.base.Classifier` (labels are ignored,
``values (n, A)`` are required):

* :class:`ValueMLP` (``kind = "value_mlp"``): the MLP of :mod:`~torchslam.policy.mlp` with ``A`` outputs,
  trained by mean squared error on ``Y``.
* :class:`ValueKernelRidge` (``kind = "value_krr"``): kernel ridge regression with an RBF kernel on the
  standardised features, ``\\hat Y(x) = b + k(x)^T c``, ``(K + \\alpha I) c = Y - b``, ``b`` the column
  means of ``Y``; above ``max_centers`` training states the subset-of-regressors solution on ``m`` seeded
  random centres, ``(K_{nm}^T K_{nm} + \\alpha K_{mm}) c = K_{nm}^T (Y - b)`` (equal to the exact one
  when the centres are all states). Fitted and evaluated in torch (float64 fit, inference in the
  dtype and on the device of its input).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from .base import feature_scaling
from .mlp import MLPClassifier


def value_targets(values: np.ndarray) -> tuple[np.ndarray, float]:
    """``(Y, sigma)``: values ``(n, A)`` centred per state, divided by their std ``sigma`` (1 if 0)."""
    v = np.asarray(values, dtype=np.float64)
    if v.ndim != 2:
        raise ValueError(f"values: need shape (n, A), got {v.shape}")
    c = v - v.mean(1, keepdims=True)
    sigma = float(c.std())
    sigma = sigma if sigma > 0 else 1.0
    return c / sigma, sigma


def _check_values(values: np.ndarray | None, n: int, num_actions: int, who: str) -> np.ndarray:
    if values is None:
        raise ValueError(f"{who}.fit: values (n, A) are required (a value regressor ignores labels)")
    values = np.asarray(values, dtype=np.float64)
    if values.shape != (n, num_actions):
        raise ValueError(f"{who}.fit: values must have shape ({n}, {num_actions}), got {values.shape}")
    return values


class ValueMLP(MLPClassifier):
    """MLP with one output per action, fitted by MSE to the standardised values (module docstring).

    Args:
        num_classes: number of actions ``A``.
        hidden, epochs, lr, batch_size, weight_decay, seed, device: as :class:`MLPClassifier`.
    """

    kind = "value_mlp"

    def __init__(
        self,
        num_classes: int,
        hidden: tuple[int, ...] = (128, 128),
        epochs: int = 200,
        lr: float = 3e-3,
        batch_size: int = 256,
        weight_decay: float = 1e-4,
        seed: int = 0,
        device: str = "cpu",
    ) -> None:
        super().__init__(
            num_classes,
            hidden=hidden,
            epochs=epochs,
            lr=lr,
            batch_size=batch_size,
            weight_decay=weight_decay,
            seed=seed,
            device=device,
        )
        self.value_scale = 1.0  # sigma of the targets [value units]

    def _targets(self, y: np.ndarray, values: np.ndarray | None) -> Tensor:
        values = _check_values(values, len(y), self.num_classes, "ValueMLP")
        Y, self.value_scale = value_targets(values)
        return torch.as_tensor(Y, device=self.device)

    def _loss(self, out: Tensor, target: Tensor) -> Tensor:
        return nn.functional.mse_loss(out, target)

    def predict_values(self, X: Tensor) -> Tensor:
        """``(n, A)`` predicted values relative to the state's mean over actions [value units]."""
        return self.logits_torch(X) * self.value_scale

    def to_arrays(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        arrays, meta = super().to_arrays()
        arrays["value_scale"] = np.array([self.value_scale])
        return arrays, meta

    @classmethod
    def from_arrays(
        cls, arrays: dict[str, np.ndarray], meta: dict[str, Any], device: str = "cpu"
    ) -> ValueMLP:
        obj = super().from_arrays(arrays, meta, device=device)
        obj.value_scale = float(arrays["value_scale"][0])
        return obj


class ValueKernelRidge:
    """RBF kernel ridge regression of the standardised values (module docstring).

    Args:
        num_actions: ``A``, the number of outputs.
        gamma: RBF width ``exp(-gamma |z - z'|^2)`` on standardised features ``z``.
        alpha: ridge penalty (in kernel units: the kernel's diagonal is 1).
        max_centers: at most this many kernel centres (seeded random training states above it).
        seed: choice of the centres.
        device: where the fit runs (inference follows its input).
    """

    kind = "value_krr"
    chunk = 2048  # rows per kernel block in predict_torch

    def __init__(
        self,
        num_actions: int,
        gamma: float = 0.5,
        alpha: float = 1.0,
        max_centers: int = 2000,
        seed: int = 0,
        device: str = "cpu",
    ) -> None:
        if num_actions < 1:
            raise ValueError(f"num_actions: must be >= 1, got {num_actions}")
        if not (gamma > 0 and np.isfinite(gamma)):
            raise ValueError(f"gamma: must be finite and > 0, got {gamma}")
        if not (alpha > 0 and np.isfinite(alpha)):
            raise ValueError(f"alpha: must be finite and > 0, got {alpha}")
        if not (isinstance(max_centers, int) and max_centers >= 1):
            raise ValueError(f"max_centers: must be an integer >= 1, got {max_centers!r}")
        self.num_actions, self.gamma, self.alpha = int(num_actions), float(gamma), float(alpha)
        self.max_centers, self.seed, self.device = max_centers, int(seed), device
        self.centers = np.zeros((0, 0))  # (m, f) standardised
        self.coef = np.zeros((0, self.num_actions))  # (m, A)
        self.offset = np.zeros(self.num_actions)  # (A,) b
        self.mean, self.scale = np.zeros(0), np.zeros(0)
        self.value_scale = 1.0
        self._cache: dict[tuple[str, torch.dtype], tuple[Tensor, ...]] = {}

    def _kernel(self, Z: Tensor, C: Tensor) -> Tensor:
        d2 = (Z.square().sum(-1, keepdim=True) - 2.0 * Z @ C.T + C.square().sum(-1)).clamp_min(0.0)
        return torch.exp(-self.gamma * d2)

    def fit(self, X: np.ndarray, y: np.ndarray, values: np.ndarray | None = None) -> ValueKernelRidge:
        """Fit on features ``(n, f)`` and ``values (n, A)``; the labels ``y`` are not used."""
        X = np.asarray(X, dtype=np.float64)
        values = _check_values(values, len(X), self.num_actions, "ValueKernelRidge")
        Y, self.value_scale = value_targets(values)
        self.offset = Y.mean(0)
        self.mean, self.scale = feature_scaling(X)
        dev = torch.device(self.device)
        Z = torch.as_tensor((X - self.mean) / self.scale, device=dev)
        R = torch.as_tensor(Y - self.offset, device=dev)
        n = Z.shape[0]
        if n <= self.max_centers:  # exact: (K + alpha I) c = Y - b
            C = Z
            A = self._kernel(Z, Z) + self.alpha * torch.eye(n, dtype=Z.dtype, device=dev)
            rhs = R
        else:  # subset of regressors on m random centres
            g = torch.Generator().manual_seed(self.seed)
            idx = torch.randperm(n, generator=g)[: self.max_centers].sort().values.to(dev)
            C = Z[idx]
            Knm = self._kernel(Z, C)
            A = Knm.T @ Knm + self.alpha * self._kernel(C, C)
            A = A + 1e-10 * A.diagonal().mean() * torch.eye(len(idx), dtype=Z.dtype, device=dev)
            rhs = Knm.T @ R
        L, info = torch.linalg.cholesky_ex(A)
        coef = torch.cholesky_solve(rhs, L) if int(info) == 0 else torch.linalg.lstsq(A, rhs).solution
        # C-ordered, as a loaded file is: the same layout gives bitwise the same products
        self.centers = np.ascontiguousarray(C.cpu().numpy())
        self.coef = np.ascontiguousarray(coef.cpu().numpy())
        self._cache = {}
        return self

    def _tables(self, device: torch.device, dtype: torch.dtype) -> tuple[Tensor, ...]:
        key = (str(device), dtype)
        if key not in self._cache:
            arrs = (self.centers, self.coef, self.offset, self.mean, self.scale)
            self._cache[key] = tuple(torch.as_tensor(a, dtype=dtype, device=device) for a in arrs)
        return self._cache[key]

    def decision_torch(self, X: Tensor) -> Tensor:
        """``(n, A)`` predicted standardised values ``b + k(x)^T c``, in row blocks of :attr:`chunk`."""
        if self.coef.shape[0] == 0:
            raise RuntimeError("ValueKernelRidge: not fitted")
        C, coef, b, mean, scale = self._tables(X.device, X.dtype)
        out = [b + self._kernel((Xc - mean) / scale, C) @ coef for Xc in X.split(self.chunk)]
        return torch.cat(out) if out else X.new_zeros(0, self.num_actions)

    def predict_values(self, X: Tensor) -> Tensor:
        """``(n, A)`` predicted values relative to the state's mean over actions [value units]."""
        return self.decision_torch(X) * self.value_scale

    def predict_torch(self, X: Tensor) -> Tensor:
        return self.decision_torch(X).argmax(-1)

    def predict(self, X: np.ndarray) -> np.ndarray:
        return self.predict_torch(torch.as_tensor(np.asarray(X, dtype=np.float64))).cpu().numpy()

    def to_arrays(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        arrays = {
            "centers": self.centers,
            "coef": self.coef,
            "offset": self.offset,
            "mean": self.mean,
            "scale": self.scale,
            "value_scale": np.array([self.value_scale]),
        }
        meta = {
            "kind": self.kind,
            "num_actions": self.num_actions,
            "gamma": self.gamma,
            "alpha": self.alpha,
            "max_centers": self.max_centers,
        }
        return arrays, meta

    @classmethod
    def from_arrays(
        cls, arrays: dict[str, np.ndarray], meta: dict[str, Any], device: str = "cpu"
    ) -> ValueKernelRidge:
        obj = cls(
            int(meta["num_actions"]),
            gamma=float(meta["gamma"]),
            alpha=float(meta["alpha"]),
            max_centers=int(meta["max_centers"]),
            device=device,
        )
        obj.centers, obj.coef = arrays["centers"].astype(np.float64), arrays["coef"].astype(np.float64)
        obj.offset = arrays["offset"].astype(np.float64)
        obj.mean, obj.scale = arrays["mean"].astype(np.float64), arrays["scale"].astype(np.float64)
        obj.value_scale = float(arrays["value_scale"][0])
        m, f = obj.centers.shape
        if (
            obj.coef.shape != (m, obj.num_actions)
            or obj.offset.shape != (obj.num_actions,)
            or (obj.mean.shape != (f,) or obj.scale.shape != (f,))
        ):
            raise ValueError("value_krr policy file: inconsistent array shapes")
        return obj
