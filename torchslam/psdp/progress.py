"""What a PSDP run reports as it trains: each step's statistics and one-line summary
(:func:`step_statistics`, the run's manifest entry) and the elapsed time and ETA (:class:`Progress`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from ..noise import derive_seed
from ..policy.base import Classifier
from .algorithm import PSDPSettings, StepData
from .selection import bound_factory, cross_validate

__all__ = ["Progress", "step_statistics"]


def step_statistics(
    data: StepData,
    clf: Classifier,
    make: Callable[[int], Classifier],
    folds: int,
    settings: PSDPSettings,
    fit_seconds: float,
) -> tuple[dict[str, Any], dict[str, Any] | None, str]:
    """What a run records of step ``data.t`` (its manifest entry): the labels, the classifier on its own
    training states (``train_accuracy``: agreement with the labels it was fitted on, 1.0 for a classifier
    that memorises) and cross-validated (``cv_*``: :func:`cross_validate`, labels from the training
    folds), the mean values of the labels, the policy, every action and the hand controller, and the time
    spent; returns ``(stats, cv, summary)``: the raw :func:`cross_validate` result (``None`` without
    folds) and a one-line account."""
    t, n, A = data.t, len(data.labels), data.values.shape[1]
    t0 = time.perf_counter()
    make = bound_factory(make, data.selection)
    cv = cross_validate(
        make,
        t,
        data.features,
        data.values,
        data.hand_values,
        folds=folds,
        seed=derive_seed(settings.seed, "cv", t),
        labels=settings.labels,
        bandwidth=settings.label_bandwidth,
        target=data.labels,
        top_k=settings.label_top_k,
    )
    cv_s = time.perf_counter() - t0
    pred = clf.predict(data.features)
    hist = np.bincount(data.labels, minlength=A)
    v_pol = data.values[np.arange(n), pred]
    stats: dict[str, Any] = {
        "label_histogram": hist.tolist(),
        "distinct_labels": int((hist > 0).sum()),
        "train_accuracy": float((pred == data.labels).mean()),
        "cv_accuracy": None if cv is None else cv["accuracy"],
        "cv_value_policy_mean": None if cv is None else cv["value_policy_mean"],
        "cv_policy_beats_hand_fraction": None if cv is None else cv["policy_beats_hand_fraction"],
        "labels": settings.labels,
        "label_bandwidth": data.label_bandwidth,
        "label_top_k": settings.label_top_k,
        "value_best_mean": float(data.values.max(1).mean()),
        "value_label_mean": float(data.values[np.arange(n), data.labels].mean()),
        "value_policy_mean": float(v_pol.mean()),
        "value_all_actions_mean": float(data.values.mean()),
        "value_hand_mean": float(data.hand_values.mean()),
        "value_std": float(data.values.std()),
        "policy_beats_hand_fraction": float((v_pol > data.hand_values).mean()),
        "feature_width": int(data.features.shape[1]),
        "selection": data.selection,
        "capped_legs": data.capped_legs,
        "seconds": {
            "simulation": data.sim_seconds,
            "inference": data.inference_seconds,
            "fit": fit_seconds,
            "cross_validation": cv_s,
        },
    }
    cv_txt = "-" if cv is None else f"{cv['accuracy']:.3f}, cv value {cv['value_policy_mean']:.4f}"
    summary = (
        f"{stats['distinct_labels']} distinct labels, train acc {stats['train_accuracy']:.3f}, cv acc {cv_txt}, "
        f"value policy {stats['value_policy_mean']:.4f} vs hand {stats['value_hand_mean']:.4f}, "
        f"sim {data.sim_seconds:.1f} s, fit {fit_seconds:.2f} s"
    )
    sel = data.selection
    if sel is not None:
        chosen = (
            "" if sel["params"] is None else " ".join(f"{k}={v:g}" for k, v in sel["params"].items()) + ", "
        )
        summary += (
            f"; search: {chosen}search cv value {sel['cv_value']:.4f} vs constant action "
            f"{sel['constant_action']} {sel['constant_cv_value']:.4f}"
        )
        if "repeats" in sel:
            summary += (
                f" ({sel['repeats']} splits; difference SE {sel['difference_se']:.4f}, "
                f"margin {sel['margin_se']:g} SE)"
            )
        if sel["fallback"]:
            why = (
                "its cv value is higher"
                if not sel.get("margin_se")
                else "the classifier's lead is within the margin"
            )
            summary += f" -> plays constant action {sel['constant_action']} ({why})"
    if cv is not None and stats["train_accuracy"] - cv["accuracy"] > 0.5:
        summary += " (the classifier memorises its labels: train acc far above cv acc)"
    if data.capped_legs:
        summary += (
            f", {data.capped_legs} legs stopped by the step cap (controller.max_steps) before their goal"
        )
    return stats, cv, summary


class Progress:
    """A ``progress(t, done, total)`` callback for :class:`PSDP` that reports the elapsed time and an ETA.

    A state of step ``t`` costs ``tau_t = (T - t + 1) a + (T - t) b``: its rollouts simulate ``T - t + 1``
    legs (``a`` per leg) and run the learned ``pi_{t+1..T}`` on ``T - t`` of them (``b`` per leg, the
    classifiers' inference inside the rollouts). ``a`` and ``b`` are fitted to the time per state of the
    steps seen so far (least squares over the steps, each step's own mean); the ETA is the remaining states
    of every step times their ``tau_t``. Until a step with ``t < T`` has been seen, ``b`` is unknown and
    taken as 0, and the ETA says it is a lower bound. Fitting and cross-validation between steps are not
    counted. ``report(message, *args)`` is called at most every ``every_s`` seconds and at the end of
    every step.

    Args:
        horizon: ``T``; first: the first step trained (``T`` for a new run, less for a resumed one);
        m1: states per step; every_s: [s] report period; report: e.g. ``logging.Logger.info``.
    """

    def __init__(
        self, horizon: int, first: int, m1: int, every_s: float, report: Callable[..., None]
    ) -> None:
        self.T, self.m1, self.every_s, self.report = horizon, m1, every_s, report
        self.t_start, self.last, self.current = time.perf_counter(), -math.inf, first
        self.step_start = self.t_start
        self.seen: dict[int, tuple[float, int]] = {}  # t -> (seconds, states) of the step so far

    def rates(self) -> tuple[float, float, bool]:
        """``(a, b, b_known)`` fitted to the steps seen (class docstring)."""
        rows = [((self.T - t + 1), (self.T - t), sec / n) for t, (sec, n) in self.seen.items() if n > 0]
        if not rows:
            return 0.0, 0.0, False
        if len({r[1] for r in rows}) < 2:  # one kind of step: no way to tell a from b
            k1, _, tau = rows[0]
            return tau / k1, 0.0, False
        A = torch.tensor([[r[0], r[1]] for r in rows], dtype=torch.float64)
        y = torch.tensor([r[2] for r in rows], dtype=torch.float64)
        a, b = torch.linalg.lstsq(A, y[:, None]).solution[:, 0].tolist()
        return max(a, 0.0), max(b, 0.0), True

    def eta(self, t: int, done: int, total: int) -> tuple[float, bool]:
        """Seconds still to go (simulation and inference) and whether that is only a lower bound."""
        a, b, known = self.rates()
        left = (total - done) * ((self.T - t + 1) * a + (self.T - t) * b)
        left += sum(self.m1 * ((self.T - k + 1) * a + (self.T - k) * b) for k in range(1, t))
        later_inference = any(self.T - k > 0 for k in range(1, t + 1))
        return left, later_inference and not known

    def __call__(self, t: int, done: int, total: int) -> None:
        now = time.perf_counter()
        if t != self.current:  # a new step: the previous one is finished
            self.current, self.step_start = t, now
        self.seen[t] = (now - self.step_start, done)
        if now - self.last >= self.every_s or done == total:
            if not any(n > 0 for _, n in self.seen.values()):  # nothing timed yet: no rate to extrapolate
                fmt, eta_args = "ETA %s", ("after the first states",)
            else:
                eta, lower = self.eta(t, done, total)
                fmt, eta_args = "ETA %s%.0f s", ("at least " if lower else "", eta)
            self.report(
                "  step t=%d/%d: %d/%d states valued, elapsed %.0f s, " + fmt,
                t,
                self.T,
                done,
                total,
                now - self.t_start,
                *eta_args,
            )
            self.last = now
