"""Multi-class RBF SVM policy (Kollar & Roy Sec. III-A, V: Gaussian kernel, C = 5, gamma = 0.2).

Fitting uses scikit-learn's ``SVC`` (libsvm, one-vs-one). Inference inside rollouts evaluates the same
one-vs-one decision functions in torch from the support vectors, dual coefficients and intercepts:

.. math::

    f_{ij}(x) = \\sum_{s \\in SV_i} \\alpha^{(j)}_s K(s, x) + \\sum_{s \\in SV_j} \\alpha^{(i)}_s K(s, x) + b_{ij},
    \\qquad K(s, x) = \\exp(-\\gamma \\lVert s - x \\rVert^2)

and votes as libsvm does (``f_ij > 0`` votes for ``i``, else ``j``; ties go to the lowest class index),
so the labels equal ``SVC.predict`` (tested on random inputs). On the CPU the same decision runs, by
default, in a compiled kernel (``torchslam/csrc/svm_predict.cpp``, float64, one row at a time, ~4x faster
than the batched torch code at 155 classes); ``backend="torch"`` or ``TORCHSLAM_NO_EXT=1`` keeps the
torch code, which is the tested reference and the fallback when the kernel cannot be built.

Features are used as given (robot-frame range [m] and bearing [rad], see :mod:`torchslam.mdp`); with
``standardize=True`` they are centred and scaled by the training mean and std first (the scaling is part
of the saved model).
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import torch
from torch import Tensor

from .. import csrc
from .base import feature_scaling

WEIGHTS = ("none", "regret")  # the per-state weights of the fit: none (the paper's) or regret_weights


def regret_weights(values: np.ndarray) -> np.ndarray:
    """``(n,)`` per-state weights of cost-sensitive classification (Bagnell et al. 2003, Sec. 3: PSDP's
    step maximises ``sum_i V(s_i, pi(s_i))``, not the label accuracy): the value a random action forgoes
    at state ``i``, ``w_i = max_a V(s_i, a) - mean_a V(s_i, a)`` from ``values (n, A)``, scaled to mean 1
    (so ``C`` keeps its meaning); all ones when every ``w_i`` is 0. A state where the choice matters
    weighs more than one where every action is about as good.

    Example:
        >>> regret_weights(np.array([[0.0, 1.0], [0.0, 3.0]])).tolist()
        [0.5, 1.5]
    """
    v = np.asarray(values, dtype=np.float64)
    w = v.max(1) - v.mean(1)
    m = w.mean()
    return w / m if m > 0 else np.ones(len(v))


class SVMClassifier:
    """RBF-kernel multi-class SVM with a batched torch decision function.

    Args:
        C: soft-margin penalty.
        gamma: RBF width ``exp(-gamma |x - x'|^2)``.
        standardize: scale features to zero mean, unit std before the kernel.
        cache_size: libsvm kernel cache [MB].
        weights: ``"none"`` (every state weighs 1, the paper's) or ``"regret"`` (:func:`regret_weights`).
    """

    kind = "svm"
    backend = "auto"  # predict_torch: compiled kernel when available ("auto") or the torch reference
    small_batch = 32  # rows up to which the pair sums use one scatter-add (see _pair_sums)

    def __init__(
        self,
        C: float = 5.0,
        gamma: float = 0.2,
        standardize: bool = False,
        cache_size: float = 500.0,
        weights: str = "none",
    ):
        if not C > 0:
            raise ValueError(f"C: must be > 0, got {C}")
        if not gamma > 0:
            raise ValueError(f"gamma: must be > 0, got {gamma}")
        if weights not in WEIGHTS:
            raise ValueError(f"weights: must be one of {WEIGHTS}, got {weights!r}")
        self.C, self.gamma, self.standardize, self.cache_size = (
            float(C),
            float(gamma),
            bool(standardize),
            cache_size,
        )
        self.weights = weights
        self._set_empty()

    def _set_empty(self) -> None:
        self.classes = np.zeros(0, dtype=np.int64)
        self.support_vectors = np.zeros((0, 0))
        self.dual_coef = np.zeros((0, 0))
        self.intercept = np.zeros(0)
        self.n_support = np.zeros(0, dtype=np.int64)
        self.mean = np.zeros(0)
        self.scale = np.zeros(0)
        self._torch_cache: dict[tuple[str, torch.dtype], dict[str, Tensor]] = {}

    # fitting -------------------------------------------------------------------------------------------
    def fit(self, X: np.ndarray, y: np.ndarray, values: np.ndarray | None = None) -> SVMClassifier:
        """Fit on features ``(n, f)`` and labels ``(n,)``; ``values (n, A)`` only with ``weights="regret"``
        (:func:`regret_weights`), else not used (hard labels)."""
        X = np.asarray(X, dtype=np.float64)
        y = np.asarray(y, dtype=np.int64)
        w = None
        if self.weights == "regret":
            if values is None:
                raise ValueError("SVMClassifier.fit: weights='regret' needs the action values (n, A)")
            w = regret_weights(values)
        if len(np.unique(y)) < 2:
            raise ValueError("SVMClassifier.fit: need at least two classes (use ConstantClassifier)")
        if self.standardize:
            self.mean, self.scale = feature_scaling(X)
        else:
            self.mean, self.scale = np.zeros(X.shape[1]), np.ones(X.shape[1])
        from sklearn.svm import SVC  # imported here: scikit-learn (with scipy.stats) is slow to import

        svc = SVC(C=self.C, kernel="rbf", gamma=self.gamma, cache_size=self.cache_size)
        with warnings.catch_warnings():
            # PSDP's labels are action indices, often more distinct ones than half the states (140 of 160
            # actions on 1,000 states): a classification problem all the same, not the regression
            # scikit-learn suspects
            warnings.filterwarnings("ignore", message="The number of unique classes is greater than 50%")
            svc.fit((X - self.mean) / self.scale, y, sample_weight=w)
        self._svc = svc
        self.classes = svc.classes_.astype(np.int64)
        self.support_vectors = svc.support_vectors_.astype(np.float64)
        self.dual_coef = svc.dual_coef_.astype(np.float64)
        self.intercept = svc.intercept_.astype(np.float64)
        self.n_support = svc.n_support_.astype(np.int64)
        self._torch_cache = {}
        return self

    @property
    def num_support_vectors(self) -> int:
        return int(self.support_vectors.shape[0])

    # inference -----------------------------------------------------------------------------------------
    def _tables(self, device: torch.device, dtype: torch.dtype) -> dict[str, Tensor]:
        """Per-class coefficient tables in libsvm's convention, cached per device and dtype.

        ``C[s, c']`` is the weight of support vector ``s`` (of class ``c``) in the decision function of the
        pair ``(c, c')`` (libsvm's ``dual_coef[c' if c' < c else c' - 1, s]``), zero for ``c' = c``;
        ``B[i, j] = B[j, i]`` the intercept of pair ``(i, j)``.
        """
        key = (str(device), dtype)
        if key not in self._torch_cache:
            k = len(self.classes)
            start = np.concatenate(([0], np.cumsum(self.n_support)))
            sign = -1.0 if k == 2 else 1.0  # scikit-learn flips the binary problem; back to libsvm's sign
            C = np.zeros((self.num_support_vectors, k))
            B = np.zeros((k, k))
            p = 0
            for i in range(k):
                si = slice(start[i], start[i + 1])
                for j in range(k):
                    if j != i:
                        C[si, j] = sign * self.dual_coef[j if j < i else j - 1, si]
                for j in range(i + 1, k):
                    B[i, j] = B[j, i] = sign * self.intercept[p]
                    p += 1
            t = lambda a, dt=dtype: torch.as_tensor(a, dtype=dt, device=device)  # noqa: E731
            iu, ju = np.triu_indices(k, 1)  # libsvm's pair order (0,1), (0,2), ..., (1,2), ...
            # pair (i, j), i < j, votes for i when f_ij > 0: class c wins pair (c, c') when c < c' and
            # f > 0, or c > c' and f <= 0, i.e. (f > 0) XOR (c > c'), off the diagonal
            lower = np.tril(np.ones((k, k), dtype=bool), -1)
            sv_class = np.repeat(np.arange(k), self.n_support)
            # padded per-class layout for one batched product: slot (c, r) holds support vector
            # start[c] + r, or the zero row appended at index nSV where class c has fewer
            width = int(self.n_support.max())
            pos = np.full((k, width), self.num_support_vectors, dtype=np.int64)
            for c in range(k):
                pos[c, : self.n_support[c]] = np.arange(start[c], start[c + 1])
            C_pad = np.concatenate((C, np.zeros((1, k))))[pos]  # (k, width, k)
            # votes = [f > 0] @ D + base: D[p, i_p] = 1, D[p, j_p] = -1, base = pairs where j is the loser
            D = np.zeros((len(iu), k))
            D[np.arange(len(iu)), iu] = 1.0
            D[np.arange(len(iu)), ju] = -1.0
            base = np.bincount(ju, minlength=k).astype(float)
            self._torch_cache[key] = {
                "sv": t(self.support_vectors),
                "C": t(C),
                "C_pad": t(C_pad),
                "pos": t(pos, torch.long),
                "sv_class": t(sv_class, torch.long),
                "B": t(B),
                "b": t(B[iu, ju]),
                "ij": t(iu * k + ju, torch.long),
                "ji": t(ju * k + iu, torch.long),
                "lower": t(lower, torch.bool),
                "offdiag": t(~np.eye(k, dtype=bool), torch.bool),
                "D": t(D),
                "base": t(base),
                "mean": t(self.mean),
                "scale": t(self.scale),
                "classes": t(self.classes, torch.long),
            }
        return self._torch_cache[key]

    def _pair_sums(self, X: Tensor) -> Tensor:
        """``(n, k, k)`` per-class partial sums ``Q[n, c, c'] = sum_{s in SV_c} C[s, c'] K(s, x_n)``.

        The kernel row of a support vector of class ``c`` only enters the pairs ``(c, .)``, so the pair
        decisions ``f_cc' = Q[c, c'] + Q[c', c] + b_cc'`` cost ``n * nSV * k`` rather than
        ``n * nSV * k(k-1)/2``. Few rows (one policy decision) use one scatter-add over the support
        vectors' classes; batches one batched product over the classes' padded support vectors.
        """
        tb = self._tables(X.device, X.dtype)
        sv = tb["sv"]
        Xs = (X - tb["mean"]) / tb["scale"]
        d2 = (Xs.square().sum(-1, keepdim=True) - 2.0 * Xs @ sv.T + sv.square().sum(-1)).clamp_min(0.0)
        Kx = torch.exp(-self.gamma * d2)  # (n, nSV)
        n, k = X.shape[0], tb["C"].shape[1]
        if n <= self.small_batch:
            return Kx.new_zeros(n, k, k).index_add_(1, tb["sv_class"], Kx[:, :, None] * tb["C"])
        K_pad = torch.cat((Kx, Kx.new_zeros(n, 1)), 1)[:, tb["pos"]]  # (n, k, width)
        return torch.bmm(K_pad.transpose(0, 1), tb["C_pad"]).transpose(0, 1)  # (n, k, k)

    def decision_function_torch(self, X: Tensor) -> Tensor:
        """``(n, k(k-1)/2)`` one-vs-one decision values in libsvm's pair order and sign convention
        (positive votes for the lower class; scikit-learn's binary ``decision_function`` is the negative).
        """
        tb = self._tables(X.device, X.dtype)
        Q = self._pair_sums(X).reshape(X.shape[0], -1)
        return Q.index_select(1, tb["ij"]) + Q.index_select(1, tb["ji"]) + tb["b"]  # faster than Q[:, ij]

    def predict_torch(self, X: Tensor, chunk: int = 512, backend: str | None = None) -> Tensor:
        """``(n,)`` labels, evaluated in chunks of ``chunk`` rows to bound the ``(chunk, k, k)`` sums.

        libsvm's vote: the pair ``(i, j)``, ``i < j``, votes for ``i`` when its decision value is positive,
        else for ``j``; the first class with the most votes wins. Batches count the votes with one matrix
        product (exact: small integers in floating point); a few rows on the symmetric pair matrix
        ``M = Q + Q^T + B``, where class ``c`` has ``sum_{c' != c} [(M[c, c'] > 0) XOR (c > c')]`` votes.

        ``backend`` (default :attr:`backend`): ``"auto"`` evaluates CPU inputs with the compiled kernel of
        ``torchslam/csrc/svm_predict.cpp`` when it builds (the same decision, one row at a time, in
        float64), else this torch code; ``"torch"`` always runs the torch code (the reference).
        """
        backend = self.backend if backend is None else backend
        if backend not in ("auto", "torch"):
            raise ValueError(f"backend: must be 'auto' or 'torch', got {backend!r}")
        if backend == "auto" and X.device.type == "cpu" and X.shape[0] > 0 and not csrc.disabled():
            ext = csrc.svm_extension()
            if ext is not None:
                tb = self._tables(X.device, torch.float64)
                Xs = ((X.double() - tb["mean"]) / tb["scale"]).contiguous()
                idx = ext.svm_predict(Xs, tb["sv"], tb["C"], tb["B"], tb["sv_class"], self.gamma)
                return tb["classes"][idx]
        tb = self._tables(X.device, X.dtype)
        out = []
        for X_c in X.split(chunk):
            if X_c.shape[0] <= self.small_batch:
                Q = self._pair_sums(X_c)
                votes = (((Q + Q.mT + tb["B"] > 0) ^ tb["lower"]) & tb["offdiag"]).sum(-1)
            else:
                votes = (self.decision_function_torch(X_c) > 0).to(X.dtype) @ tb["D"] + tb["base"]
            out.append(tb["classes"][votes.argmax(-1)])  # argmax returns the first maximum, as libsvm
        return torch.cat(out) if out else torch.zeros(0, dtype=torch.long, device=X.device)

    def predict(self, X: np.ndarray) -> np.ndarray:
        """Reference labels from scikit-learn (only available on the fitted object, not after loading)."""
        X = np.asarray(X, dtype=np.float64)
        if hasattr(self, "_svc"):
            return self._svc.predict((X - self.mean) / self.scale).astype(np.int64)
        return self.predict_torch(torch.as_tensor(X)).numpy()

    # (de)serialisation ---------------------------------------------------------------------------------
    def to_arrays(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        arrays = {
            "classes": self.classes,
            "support_vectors": self.support_vectors,
            "dual_coef": self.dual_coef,
            "intercept": self.intercept,
            "n_support": self.n_support,
            "mean": self.mean,
            "scale": self.scale,
        }
        meta = {"kind": self.kind, "C": self.C, "gamma": self.gamma, "standardize": self.standardize}
        if self.weights != "none":  # how it was fitted (inference does not depend on it)
            meta["weights"] = self.weights
        return arrays, meta

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> SVMClassifier:
        obj = cls(
            C=meta["C"],
            gamma=meta["gamma"],
            standardize=meta["standardize"],
            weights=meta.get("weights", "none"),
        )
        obj.classes = arrays["classes"].astype(np.int64)
        obj.support_vectors = arrays["support_vectors"].astype(np.float64)
        obj.dual_coef = arrays["dual_coef"].astype(np.float64)
        obj.intercept = arrays["intercept"].astype(np.float64)
        obj.n_support = arrays["n_support"].astype(np.int64)
        obj.mean = arrays["mean"].astype(np.float64)
        obj.scale = arrays["scale"].astype(np.float64)
        k = len(obj.classes)
        if obj.n_support.sum() != obj.support_vectors.shape[0] or obj.dual_coef.shape != (
            k - 1,
            obj.support_vectors.shape[0],
        ):
            raise ValueError("svm policy file: inconsistent support-vector arrays")
        return obj
