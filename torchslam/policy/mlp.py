"""A small torch MLP classifier: the swap-in for the SVM.

Cross-entropy on the best-action labels (hard labels), or, when :meth:`fit` is given the value table
``values (n, A)`` of every action, on soft labels ``softmax(values_standardised / temperature)`` so that
near-ties between actions are learned as such. Features are standardised with the training mean and std
(part of the saved model). Trains full-batch-shuffled minibatches with Adam, on CPU or ``device=cuda``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from .base import feature_scaling


class MLPClassifier:
    """MLP with ReLU hidden layers over standardised features.

    Args:
        num_classes: number of actions ``A`` (labels in ``[0, A)``).
        hidden: widths of the hidden layers.
        epochs, lr, batch_size, weight_decay: optimiser settings.
        soft_labels: train on value-weighted soft labels when values are given.
        temperature: softness of the soft labels (in units of the per-state value std).
        seed: initialisation and shuffling seed.
        device: ``"cpu"`` or ``"cuda"``.
    """

    kind = "mlp"

    def __init__(
        self,
        num_classes: int,
        hidden: tuple[int, ...] = (128, 128),
        epochs: int = 200,
        lr: float = 3e-3,
        batch_size: int = 256,
        weight_decay: float = 1e-4,
        soft_labels: bool = False,
        temperature: float = 0.5,
        seed: int = 0,
        device: str = "cpu",
    ) -> None:
        if num_classes < 1:
            raise ValueError(f"num_classes: must be >= 1, got {num_classes}")
        if epochs < 1:
            raise ValueError(f"epochs: must be >= 1, got {epochs}")
        if not temperature > 0:
            raise ValueError(f"temperature: must be > 0, got {temperature}")
        self.num_classes = int(num_classes)
        self.hidden = tuple(int(h) for h in hidden)
        self.epochs, self.lr, self.batch_size, self.weight_decay = (
            int(epochs),
            float(lr),
            int(batch_size),
            float(weight_decay),
        )
        self.soft_labels, self.temperature, self.seed, self.device = (
            bool(soft_labels),
            float(temperature),
            int(seed),
            device,
        )
        self.net: nn.Sequential | None = None
        self.mean = np.zeros(0)
        self.scale = np.zeros(0)

    def _build(self, in_dim: int) -> nn.Sequential:
        layers: list[nn.Module] = []
        d = in_dim
        for h in self.hidden:
            layers += [nn.Linear(d, h), nn.ReLU()]
            d = h
        layers.append(nn.Linear(d, self.num_classes))
        return nn.Sequential(*layers)

    def _targets(self, y: np.ndarray, values: np.ndarray | None) -> Tensor:
        """Training targets on ``device``: the labels ``(n,)``, or soft labels ``(n, A)``."""
        if self.soft_labels and values is not None:
            v = torch.as_tensor(np.asarray(values, dtype=np.float64), device=self.device)
            v = (v - v.mean(-1, keepdim=True)) / v.std(-1, keepdim=True).clamp_min(1e-12)
            return torch.softmax(v / self.temperature, dim=-1)
        return torch.as_tensor(y, device=self.device)

    def _loss(self, out: Tensor, target: Tensor) -> Tensor:
        return nn.functional.cross_entropy(out, target)

    def fit(self, X: np.ndarray, y: np.ndarray, values: np.ndarray | None = None) -> MLPClassifier:
        X = np.asarray(X, dtype=np.float64)
        y = np.asarray(y, dtype=np.int64)
        self.mean, self.scale = feature_scaling(X)
        g = torch.Generator().manual_seed(self.seed)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(self.seed)
            net = self._build(X.shape[1]).double()
        net = net.to(self.device)
        Xt = torch.as_tensor((X - self.mean) / self.scale, device=self.device)
        target = self._targets(y, values)
        opt = torch.optim.Adam(net.parameters(), lr=self.lr, weight_decay=self.weight_decay)
        n = Xt.shape[0]
        for _ in range(self.epochs):
            perm = torch.randperm(n, generator=g).to(self.device)
            for idx in perm.split(self.batch_size):
                loss = self._loss(net(Xt[idx]), target[idx])
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
        self.net = net.eval()
        return self

    def logits_torch(self, X: Tensor) -> Tensor:
        if self.net is None:
            raise RuntimeError("MLPClassifier: not fitted")
        net = self.net
        p = next(net.parameters())
        if p.device != X.device or p.dtype != X.dtype:
            net = net.to(device=X.device, dtype=X.dtype)
            self.net = net
        mean = torch.as_tensor(self.mean, dtype=X.dtype, device=X.device)
        scale = torch.as_tensor(self.scale, dtype=X.dtype, device=X.device)
        with torch.no_grad():
            return net((X - mean) / scale)

    def predict_torch(self, X: Tensor) -> Tensor:
        return self.logits_torch(X).argmax(-1)

    def predict(self, X: np.ndarray) -> np.ndarray:
        return self.predict_torch(torch.as_tensor(np.asarray(X, dtype=np.float64))).cpu().numpy()

    def to_arrays(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        if self.net is None:
            raise RuntimeError("MLPClassifier: not fitted")
        arrays = {"mean": self.mean, "scale": self.scale}
        for k, v in self.net.state_dict().items():
            arrays[f"net.{k}"] = v.detach().double().cpu().numpy()
        meta = {
            "kind": self.kind,
            "num_classes": self.num_classes,
            "hidden": list(self.hidden),
            "in_dim": int(self.mean.shape[0]),
        }
        return arrays, meta

    @classmethod
    def from_arrays(
        cls, arrays: dict[str, np.ndarray], meta: dict[str, Any], device: str = "cpu"
    ) -> MLPClassifier:
        obj = cls(num_classes=int(meta["num_classes"]), hidden=tuple(meta["hidden"]), device=device)
        obj.mean, obj.scale = arrays["mean"].astype(np.float64), arrays["scale"].astype(np.float64)
        net = obj._build(int(meta["in_dim"])).double()
        state = {k[4:]: torch.as_tensor(v) for k, v in arrays.items() if k.startswith("net.")}
        net.load_state_dict(state, strict=True)
        obj.net = net.to(device).eval()
        return obj
