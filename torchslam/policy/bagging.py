"""Bootstrap aggregation (bagging, Breiman 1996) of a step's classifier: ``M`` members, each fitted on a
bootstrap resample of the step's training states, acting by their plurality vote.

A PSDP step's labels are the argmax of a few noisy rollouts per state, so the classifier fitted on them
varies much from one draw of the data to the next (``docs/research/2026-12-25-psdp-b0-b4-confirmation.md``:
one run's four-step score spreads 0.35-0.67 between training seeds). Averaging the votes of members fitted
on resamples lowers that variance (Breiman 1996, Sec. 4) at ``M`` times the fitting and inference cost and
no extra simulation.

The vote: member ``m`` predicts ``p_m(x)``; its support is ``c_m(x) = #{m' : p_m'(x) = p_m(x)}``; the
ensemble plays ``p_m*(x)`` with ``m* = argmax_m c_m(x)``, the first such member on a tie (a tie between
actions goes to the action of the earliest member that voted for one of them, not to an action index).

Example:
    >>> import numpy as np
    >>> from torchslam.policy.base import ConstantClassifier
    >>> X, y = np.zeros((6, 2)), np.array([1, 1, 1, 1, 2, 2])
    >>> bag = BaggedClassifier(ConstantClassifier, members=5, seed=0).fit(X, y)
    >>> [int(a) for a in bag.predict(X[:2])]
    [1, 1]
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch
from torch import Tensor

from .base import Classifier, ConstantClassifier


def plurality(predictions: Tensor) -> Tensor:
    """``(n,)`` plurality vote of ``predictions (M, n)`` (member ``m``'s label of row ``i``); a tie goes to
    the label of the earliest member among the tied labels' voters."""
    support = (predictions[:, None, :] == predictions[None, :, :]).sum(1)  # (M, n): c_m
    first = support.argmax(0)  # the first maximum: the earliest member with the largest support
    return predictions.gather(0, first[None, :])[0]


class BaggedClassifier:
    """``members`` copies of ``make()`` on bootstrap resamples, by their plurality vote (:func:`plurality`).

    Args:
        make: ``() -> Classifier``, an unfitted member (the step's classifier with its parameters).
        members: ``M >= 1``.
        seed: of the resamples (``numpy.random.default_rng(seed)``; member ``m`` draws ``n`` indices with
            replacement, in member order).
    """

    kind = "bagged"

    def __init__(self, make: Callable[[], Classifier] | None, members: int = 10, seed: int = 0) -> None:
        if not (isinstance(members, int) and members >= 1):
            raise ValueError(f"members: must be an integer >= 1, got {members!r}")
        self.make, self.members, self.seed = make, members, int(seed)
        self.fitted: list[Classifier] = []

    def fit(self, X: np.ndarray, y: np.ndarray, values: np.ndarray | None = None) -> BaggedClassifier:
        """Fit every member on ``n`` of the ``n`` states ``X (n, f)``, labels ``y (n,)`` and ``values (n,
        A)`` drawn with replacement; a resample with one label gets a :class:`ConstantClassifier`."""
        if self.make is None:
            raise ValueError("BaggedClassifier.fit: a loaded ensemble has no member factory")
        X, y = np.asarray(X), np.asarray(y)
        rng = np.random.default_rng(self.seed)
        n = len(X)
        self.fitted = []
        for _ in range(self.members):
            idx = rng.integers(0, n, n)
            member = ConstantClassifier() if len(np.unique(y[idx])) < 2 else self.make()
            self.fitted.append(member.fit(X[idx], y[idx], values=None if values is None else values[idx]))
        return self

    def predict(self, X: np.ndarray) -> np.ndarray:
        """``(n,)`` the vote of the members' reference predictions."""
        P = np.stack([m.predict(X) for m in self.fitted])
        return plurality(torch.as_tensor(P)).numpy().astype(np.int64)

    def predict_torch(self, X: Tensor) -> Tensor:
        """``(n,)`` the vote of the members' batched predictions."""
        return plurality(torch.stack([m.predict_torch(X) for m in self.fitted]))

    def to_arrays(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Member ``m``'s arrays under ``m<m>.<name>``; its metadata in ``meta["members"]``."""
        arrays: dict[str, np.ndarray] = {}
        metas = []
        for i, m in enumerate(self.fitted):
            a, meta = m.to_arrays()
            arrays.update({f"m{i}.{k}": v for k, v in a.items()})
            metas.append(meta)
        return arrays, {"kind": self.kind, "seed": self.seed, "members": metas}

    @classmethod
    def from_members(cls, members: Sequence[Classifier], seed: int = 0) -> BaggedClassifier:
        """A fitted ensemble of loaded ``members`` (:func:`torchslam.policy.io.load_classifier`)."""
        obj = cls(None, members=len(members), seed=seed)
        obj.fitted = list(members)
        return obj
