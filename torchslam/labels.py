"""Training labels of a PSDP step: the paper's argmax, or kernel-smoothed action values.

PSDP reduces each step to cost-sensitive classification (Bagnell et al. 2003, Sec. 3): ``pi_t`` should
maximise ``sum_s V(s, pi_t(s))`` over the sampled states. Kollar & Roy label each state with its best
action, ``y_s = argmax_a V(s, a)``, from ``m2`` rollouts. With ``m2 = 1`` the values of one state are a
single noisy draw (random landmarks, noise), so its argmax is mostly noise: in our paper-scale one-step
run 140 of 160 actions appear as labels and the SVM reproduces 29 % of them (docs/studies.md).

``"smoothed"`` labels pool the values of neighbouring states before the argmax, a Nadaraya-Watson
estimate of the action-value function over the (standardised) features ``x``:

.. math::

    \\hat V(x_i, a) = \\frac{\\sum_{j} w_{ij} V(s_j, a)}{\\sum_j w_{ij}}, \\qquad
    w_{ij} = \\exp\\Big(-\\frac{\\lVert x_i - x_j \\rVert^2}{2 h^2}\\Big), \\qquad
    y_i = \\arg\\max_a \\hat V(x_i, a).

It spends the rollouts of nearby states the way ``m2 > 1`` would spend more rollouts of the same state,
at no simulation cost; ``h -> 0`` gives back the argmax labels. The bandwidth ``h`` is either fixed or
chosen per step by leave-one-out on the step's own data: the ``h`` of the grid whose leave-one-out labels
(``w_ii = 0``) have the highest mean *raw* value ``mean_i V(s_i, y_i)``. Only training data enters the
choice; the classifier is then fitted on ``y`` as in the paper.

With ``top_k = k > 0`` the labels are restricted to the ``k`` actions of the highest mean value over the
given states, ``K = top_k(mean_i V(s_i, .))`` and ``y_i = argmax_{a in K} V(s_i, a)`` (argmax or smoothed
values): a classifier over ``k`` good actions instead of the 160 a noisy argmax scatters its labels over.
The set is computed from the states passed in (in cross-validation: the training folds only).
"""

from __future__ import annotations

import numpy as np

from .policy.base import feature_scaling

LABEL_MODES = ("argmax", "smoothed")
BANDWIDTH_GRID = (0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.6, 0.8, 1.2, 1.6, 2.4)  # standardised feature units


def _standardise(X: np.ndarray) -> np.ndarray:
    mean, scale = feature_scaling(X)
    return (X - mean) / scale


def smoothed_values(X: np.ndarray, values: np.ndarray, bandwidth: float, leave_one_out: bool = False):
    """Nadaraya-Watson action values ``(n, A)`` at the training states.

    Args:
        X: ``(n, f)`` features (standardised here with their own mean and std).
        values: ``(n, A)`` rollout values ``V(s_j, a)``.
        bandwidth: ``h > 0`` in standardised units.
        leave_one_out: exclude each state's own values (``w_ii = 0``).
    """
    if not bandwidth > 0:
        raise ValueError(f"bandwidth: must be > 0, got {bandwidth}")
    Z = _standardise(np.asarray(X, dtype=np.float64))
    sq = (Z * Z).sum(1)
    d2 = np.maximum(sq[:, None] + sq[None, :] - 2.0 * Z @ Z.T, 0.0)
    logw = -d2 / (2.0 * bandwidth**2)
    if leave_one_out:
        np.fill_diagonal(logw, -np.inf)
    logw -= logw.max(1, keepdims=True)  # every row keeps its nearest neighbour at weight 1
    w = np.exp(logw)
    return (w @ values) / w.sum(1, keepdims=True)


def choose_bandwidth(
    X: np.ndarray, values: np.ndarray, grid: tuple[float, ...] = BANDWIDTH_GRID
) -> tuple[float, dict[float, float]]:
    """The grid bandwidth with the best leave-one-out mean raw value, and every grid point's score."""
    n = values.shape[0]
    scores = {}
    for h in grid:
        y = smoothed_values(X, values, h, leave_one_out=True).argmax(1)
        scores[h] = float(values[np.arange(n), y].mean())
    best = max(grid, key=lambda h: (scores[h], -h))  # ties: the narrower kernel
    return best, scores


def top_actions(values: np.ndarray, k: int) -> np.ndarray:
    """``(k,)`` indices of the ``k`` actions of the highest mean value over the states of ``values
    (n, A)``, best first (ties: the lower index); all ``A`` in index order when ``k`` is 0 or >= ``A``."""
    A = values.shape[1]
    if k == 0 or k >= A:
        return np.arange(A)
    return np.argsort(-values.mean(0), kind="stable")[:k]


def make_labels(
    X: np.ndarray, values: np.ndarray, mode: str = "argmax", bandwidth: float = 0.0, top_k: int = 0
) -> tuple[np.ndarray, float | None]:
    """Labels ``(n,)`` of one PSDP step and the bandwidth used.

    Args:
        X: ``(n, f)`` features; values: ``(n, A)`` action values.
        mode: ``"argmax"`` (paper) or ``"smoothed"``.
        bandwidth: for ``"smoothed"``: ``h > 0``, or ``0`` to choose ``h`` by leave-one-out.
        top_k: ``k > 0``: labels among the ``k`` actions of the best mean value (:func:`top_actions`);
            0: all actions (the paper's).

    Returns:
        labels (indices into all ``A`` actions), and the bandwidth (``None`` for ``"argmax"``).
    """
    values = np.asarray(values, dtype=np.float64)
    if not (isinstance(top_k, (int, np.integer)) and top_k >= 0):
        raise ValueError(f"top_k: must be an integer >= 0 (0 = all actions), got {top_k!r}")
    if top_k:
        keep = top_actions(values, int(top_k))
        y, h = make_labels(X, values[:, keep], mode, bandwidth)
        return keep[y], h
    if mode == "argmax":
        return values.argmax(1), None
    if mode != "smoothed":
        raise ValueError(f"mode: must be one of {LABEL_MODES}, got {mode!r}")
    if bandwidth < 0:
        raise ValueError(f"bandwidth: must be >= 0 (0 = leave-one-out choice), got {bandwidth}")
    if values.shape[0] < 2:
        return values.argmax(1), None
    h = choose_bandwidth(X, values)[0] if bandwidth == 0 else float(bandwidth)
    return smoothed_values(X, values, h).argmax(1), h
