"""The per-step classifier interface shared by the SVM, the MLP and the value regressors (house style:
``fit(X, y)``, ``predict(X)``), and the plain-array (de)serialisation that policy files use.

A classifier maps features ``X (n, f)`` to action labels ``y (n,)`` in ``[0, num_actions)``; a value
regressor (:mod:`~torchslam.policy.value`) is one whose labels are the argmax of its predicted action
values. Saved state is a dict of named numpy arrays plus JSON-able metadata: no pickled objects anywhere.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
import torch
from torch import Tensor


def feature_scaling(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(mean, scale)``, each ``(f,)``, that standardise features ``X (n, f)`` as ``(X - mean) / scale``:
    the column means and standard deviations, a zero std replaced by 1 (a constant feature stays 0)."""
    std = X.std(0)
    return X.mean(0), np.where(std > 0, std, 1.0)


def step_features(clf: Any, features: Tensor) -> Tensor:
    """The columns of ``features (B, F)`` that ``clf`` reads: the leading ``clf.input_width`` (a step of a
    policy over the waypoints still to come, :class:`torchslam.psdp.PSDPSettings` ``features="remaining"``)
    or all of them when it has none."""
    width = getattr(clf, "input_width", None)
    if width is None:
        return features
    if features.shape[-1] < width:
        raise ValueError(f"features: pi_t reads {width} columns, got {features.shape[-1]}")
    return features[..., :width]


def step_action(clf: Any, features: Tensor, actions: Tensor, dtype: torch.dtype | None = None) -> Tensor:
    """``(B, 3)`` the spline actions of step ``clf`` for ``features (B, F)`` (it reads
    :func:`step_features`): a continuous step's own (``act_torch``), else the rows of the ``(A, 3)`` action
    set its labels index, on the features' device in ``dtype`` (default the features')."""
    x = step_features(clf, features)
    if getattr(clf, "continuous", False):
        return clf.act_torch(x)
    labels = clf.predict_torch(x)
    dtype = features.dtype if dtype is None else dtype
    return actions.to(device=features.device, dtype=dtype)[labels.to(features.device)]


class Classifier(Protocol):
    kind: str

    def fit(self, X: np.ndarray, y: np.ndarray, values: np.ndarray | None = None) -> Classifier:
        """Fit on features ``(n, f)`` and integer labels ``(n,)``; ``values (n, A)`` (the value of every
        action) may be used for soft labels and may be ignored (a value regressor fits them instead)."""
        ...

    def predict(self, X: np.ndarray) -> np.ndarray:
        """``(n,)`` int64 labels for ``(n, f)`` features (reference path, numpy)."""
        ...

    def predict_torch(self, X: Tensor) -> Tensor:
        """``(n,)`` long labels for ``(n, f)`` features, batched in torch (the rollout path)."""
        ...

    def to_arrays(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Arrays and JSON metadata that :func:`from_arrays` of the same class restores."""
        ...


class ConstantClassifier:
    """Predicts one label: what a step degenerates to when every training state has the same best action."""

    kind = "constant"

    def __init__(self, label: int = 0) -> None:
        self.label = int(label)

    def fit(self, X: np.ndarray, y: np.ndarray, values: np.ndarray | None = None) -> ConstantClassifier:
        values, counts = np.unique(np.asarray(y), return_counts=True)
        self.label = int(values[counts.argmax()])
        return self

    def predict(self, X: np.ndarray) -> np.ndarray:
        return np.full(len(X), self.label, dtype=np.int64)

    def predict_torch(self, X: Tensor) -> Tensor:
        return torch.full((X.shape[0],), self.label, dtype=torch.long, device=X.device)

    def to_arrays(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        return {}, {"kind": self.kind, "label": self.label}

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> ConstantClassifier:
        return cls(int(meta["label"]))


class BestConstantClassifier(ConstantClassifier):
    """The constant action with the best mean value ``argmax_a mean_i values[i, a]`` (the labels are not
    used): the fallback of a PSDP step (``psdp.constant_fallback``, docs/training.md); saved as a plain
    ``constant`` classifier."""

    def fit(self, X: np.ndarray, y: np.ndarray, values: np.ndarray | None = None) -> BestConstantClassifier:
        if values is None:
            raise ValueError("BestConstantClassifier.fit: needs values (n, A)")
        self.label = int(np.asarray(values).mean(0).argmax())
        return self
