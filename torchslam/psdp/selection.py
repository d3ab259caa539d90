"""Model selection of a PSDP step: fitting its classifier, cross-validating it, the per-step parameter
search by cross-validated policy value and the constant-action fallback (:func:`select_step`).

Every function takes the step's features ``X (n, f)`` and action values ``values (n, A)`` and a classifier
factory ``make(t, **params)``; labels are derived from the training folds only
(:func:`torchslam.labels.make_labels`), so cross-validation never sees the held-out states' labels.

Example:
    >>> param_grid({"C": [1.0, 10.0], "gamma": [], "width": [0.5]})
    [{'C': 1.0, 'width': 0.5}, {'C': 10.0, 'width': 0.5}]
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from ..labels import make_labels
from ..policy.base import BestConstantClassifier, Classifier, ConstantClassifier

__all__ = [
    "bound_factory",
    "constant_cv_value",
    "cross_validate",
    "fit_classifier",
    "param_grid",
    "select_step",
]


def fit_classifier(
    make: Callable[[int], Classifier],
    t: int,
    X: np.ndarray,
    values: np.ndarray,
    *,
    labels: str = "argmax",
    bandwidth: float = 0.0,
    top_k: int = 0,
) -> Classifier:
    """``make(t)`` fitted on the features ``X (n, f)`` and the labels :func:`torchslam.labels.make_labels`
    derives from ``values (n, A)`` (so cross-validation relabels from its training folds only), or a
    constant classifier when every state has the same label. Every classifier also gets ``values``: a
    value regressor (:mod:`torchslam.policy.value`) fits them and ignores the labels."""
    y, _ = make_labels(X, values, labels, bandwidth, top_k)
    clf = ConstantClassifier() if len(np.unique(y)) < 2 else make(t)
    return clf.fit(X, y, values=values)


def cross_validate(
    make: Callable[[int], Classifier],
    t: int,
    X: np.ndarray,
    values: np.ndarray,
    hand_values: np.ndarray,
    *,
    folds: int,
    seed: int,
    labels: str = "argmax",
    bandwidth: float = 0.0,
    target: np.ndarray | None = None,
    top_k: int = 0,
) -> dict[str, float] | None:
    """K-fold cross-validation of step ``t``'s classifier on its own training states ``X (n, f)``, labels
    derived from the training folds only (:func:`fit_classifier`).

    Returns the held-out agreement with ``target (n,)`` (default: the labels of all ``n`` states), mean
    raw value ``V(s, pi(s))``, fraction of states where ``pi`` beats ``hand_values (n,)`` and number of
    distinct predictions; ``None`` when ``folds`` is 0 or exceeds ``n``.
    """
    n = len(X)
    if folds == 0 or n < folds:
        return None
    if target is None:
        target = make_labels(X, values, labels, bandwidth, top_k)[0]
    perm = np.random.default_rng(seed).permutation(n)
    pred = np.zeros(n, dtype=np.int64)
    for f in range(folds):
        test = perm[f::folds]
        train = np.setdiff1d(perm, test)
        clf = fit_classifier(
            make, t, X[train], values[train], labels=labels, bandwidth=bandwidth, top_k=top_k
        )
        pred[test] = clf.predict(X[test])
    v = values[np.arange(n), pred]
    return {
        "accuracy": float((pred == target).mean()),
        "value_policy_mean": float(v.mean()),
        "policy_beats_hand_fraction": float((v > hand_values).mean()),
        "distinct_predictions": int(len(np.unique(pred))),
    }


def param_grid(search: dict[str, Sequence[float]]) -> list[dict[str, float]]:
    """The points of a search grid ``{name: values}`` in the given key order (the first key varies slowest);
    a key with no values is not searched. ``[]`` when nothing is searched."""
    keys = [k for k, v in search.items() if len(v) > 0]
    if not keys:
        return []
    return [dict(zip(keys, p, strict=True)) for p in itertools.product(*(search[k] for k in keys))]


def _constant_held_out(values: np.ndarray, folds: int, perm: np.ndarray) -> np.ndarray:
    """``(n,)`` held-out value of the best constant action of the other folds (the folds ``perm[f::folds]``)."""
    got = np.zeros(len(values))
    for f in range(folds):
        test = perm[f::folds]
        train = np.setdiff1d(perm, test)
        got[test] = values[test, int(values[train].mean(0).argmax())]
    return got


def _split(seed: int, repeat: int, n: int) -> np.ndarray:
    """The permutation of repeat ``repeat`` of the folds: ``default_rng(seed)`` for the first (the folds of
    one split, as before repeats existed), ``default_rng([seed, repeat])`` for the others."""
    return np.random.default_rng(seed if repeat == 0 else [seed, repeat]).permutation(n)


def constant_cv_value(values: np.ndarray, folds: int, seed: int) -> tuple[float, int]:
    """Cross-validated value of the best *constant* action: per fold the action with the best mean value on
    the training folds, scored on the held-out states; returns ``(mean held-out value, the best action on
    all n states)``. ``values``: ``(n, A)``; the folds are those of :func:`select_step` (same ``seed``)."""
    got = _constant_held_out(values, folds, _split(seed, 0, len(values)))
    return float(got.mean()), int(values.mean(0).argmax())


def select_step(
    make: Callable[..., Classifier],
    t: int,
    X: np.ndarray,
    values: np.ndarray,
    *,
    grid: Sequence[dict[str, float]],
    folds: int,
    seed: int,
    fallback: bool,
    labels: str = "argmax",
    bandwidth: float = 0.0,
    workers: int = 1,
    top_k: int = 0,
    repeats: int = 1,
    margin_se: float = 0.0,
) -> dict[str, Any]:
    """The per-step parameter search and the constant-action fallback.

    Every grid point ``p`` (``make(t, **p)``; the configured classifier when ``grid`` is empty) is scored
    by the ``folds``-fold cross-validated *policy value* ``mean_i V(s_i, pi_p(s_i))`` on the step's own
    states ``X (n, f)``, labels derived from the training folds only (:func:`fit_classifier`): the
    quantity PSDP maximises (Bagnell et al. 2003, Sec. 3), not the label accuracy. With ``repeats = r >
    1`` the value is averaged over ``r`` independent splits into folds (repeated cross-validation; the
    first split is that of ``r = 1``). The best point wins (ties: the first in grid order).

    With ``fallback`` the step plays the best constant action instead (:func:`constant_cv_value`, scored
    on the same splits) unless the best point's value exceeds the constant's by more than ``margin_se``
    standard errors of their mean per-state difference ``d_i = v_p(s_i) - v_c(s_i)`` (each state's held-out
    values averaged over the repeats; ``SE = sd(d) / sqrt(n)``); ``margin_se = 0``: unless it is at least
    as high (the fallback of one split fires only when the constant is strictly better, as before).

    The (repeat, grid point, fold) fits are independent: ``workers > 1`` runs them in that many threads
    (libsvm and torch release the GIL), with the same result as one thread.

    Returns ``{"params", "cv_value", "grid": [{"params", "cv_value"}], "constant_action",
    "constant_cv_value", "fallback", "seconds"}`` (``params`` ``None`` when nothing was searched), with
    ``"repeats"``, ``"margin_se"`` and ``"difference_se"`` when either option is on.
    """
    if not (isinstance(repeats, int) and repeats >= 1):
        raise ValueError(f"repeats: must be an integer >= 1, got {repeats!r}")
    if not margin_se >= 0:
        raise ValueError(f"margin_se: must be >= 0, got {margin_se}")
    t0 = time.perf_counter()
    n = len(X)
    points = list(grid) or [{}]
    perms = [_split(seed, r, n) for r in range(repeats)]
    tests = [[perm[f::folds] for f in range(folds)] for perm in perms]
    trains = [[np.setdiff1d(perm, test) for test in ts] for perm, ts in zip(perms, tests, strict=True)]

    def fold_prediction(job: tuple[int, int, int]) -> np.ndarray:
        r, i, f = job
        p, test, train = points[i], tests[r][f], trains[r][f]
        clf = fit_classifier(
            lambda k: make(k, **p),
            t,
            X[train],
            values[train],
            labels=labels,
            bandwidth=bandwidth,
            top_k=top_k,
        )
        return clf.predict(X[test])

    jobs = [(r, i, f) for r in range(repeats) for i in range(len(points)) for f in range(folds)]
    if workers > 1 and len(jobs) > 1:
        with ThreadPoolExecutor(max_workers=min(workers, len(jobs))) as pool:
            fold_preds = list(pool.map(fold_prediction, jobs))
    else:
        fold_preds = [fold_prediction(job) for job in jobs]
    held_out = np.zeros((len(points), n))  # per point and state: its held-out value, mean over repeats
    for (r, i, f), pred in zip(jobs, fold_preds, strict=True):
        test = tests[r][f]
        held_out[i, test] += values[test, pred] / repeats
    rows = [
        {"params": dict(p) if grid else None, "cv_value": float(held_out[i].mean())}
        for i, p in enumerate(points)
    ]
    best = max(range(len(rows)), key=lambda i: (rows[i]["cv_value"], -i))
    const = np.mean([_constant_held_out(values, folds, perm) for perm in perms], axis=0)
    const_v, const_a = float(const.mean()), int(values.mean(0).argmax())
    d = held_out[best] - const
    d_se = float(d.std(ddof=1) / np.sqrt(n)) if n > 1 else 0.0
    if margin_se == 0:
        fell = bool(fallback and const_v > rows[best]["cv_value"])
    else:
        fell = bool(fallback and rows[best]["cv_value"] - const_v <= margin_se * d_se)
    out = {
        "params": rows[best]["params"],
        "cv_value": rows[best]["cv_value"],
        "grid": rows if grid else [],
        "constant_action": const_a,
        "constant_cv_value": const_v,
        "fallback": fell,
        "seconds": time.perf_counter() - t0,
    }
    if repeats > 1 or margin_se > 0:
        out.update(repeats=repeats, margin_se=float(margin_se), difference_se=d_se)
    return out


def bound_factory(
    make: Callable[..., Classifier], selection: dict[str, Any] | None
) -> Callable[[int], Classifier]:
    """``t -> Classifier`` of a step's selection: ``make`` with the chosen parameters, or the best constant
    action when the fallback fired (for the step's cross-validated statistics)."""
    if selection is None:
        return make
    if selection["fallback"]:
        return lambda t: BestConstantClassifier()
    params = selection["params"] or {}
    return lambda t: make(t, **params)
