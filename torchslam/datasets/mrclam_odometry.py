"""How an MRCLAM robot executes its logged velocities: the model's parameters fitted against Vicon.

MRCLAM logs the *commanded* forward and angular velocity. :func:`~torchslam.datasets.mrclam.executed_velocities`
maps them to what the robot does (``s_v``, ``s_w``, turn slowdown ``k`` [m/rad], drift ``c`` [rad/m]), and
``load_mrclam(odometry_delay=...)`` shifts them by the delay with which the robot follows its commands.
:func:`fit_odometry_model` chooses those five numbers by least squares against the ground truth of some
logs (the leave-one-log-out search fits them on each fold's training logs only, ``docs/replay.md``):

1. for each delay of a grid, cut every log into windows of ``window`` seconds (those without a Vicon gap
   over 0.1 s) and compute the true forward distance (the displacement along the mid-window heading) and
   heading change of each window;
2. fit ``s_v, k`` by linear least squares of the true distance on ``(∫ v dt, ∫ |ω| [v > 0] dt)``, then
   ``s_w, c`` of the true heading change on ``(∫ ω dt, ∫ v' dt)`` (``v'`` the executed speed of step 2);
3. keep the delay with the smallest heading residual (pooled over the logs) on short windows, then fit
   the four factors at that delay on long windows (:func:`fit_odometry_model` says why).

Example:
    >>> fit = fit_odometry_model([("../shared/data/mrclam/dataset6", "Robot1")])  # doctest: +SKIP
    >>> round(fit.turn_slowdown, 2), round(fit.delay, 2)                           # doctest: +SKIP
    (0.1, 0.2)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .mrclam import executed_velocities, read_groundtruth, read_odometry

__all__ = ["DELAYS", "OdometryFit", "fit_odometry_model", "odometry_windows", "read_log"]

DELAYS = tuple(round(0.05 * i, 2) for i in range(9))  # [s] 0.0 .. 0.4, the delays tried
MAX_GT_GAP = 0.1  # [s] windows spanning a longer gap in the Vicon data are left out


@dataclass(frozen=True)
class OdometryFit:
    """The fitted execution model (the keyword arguments of ``load_mrclam``) and its residuals."""

    delay: float  # [s] odometry_delay
    scale: tuple[float, float]  # (s_v, s_w) odometry_scale
    turn_slowdown: float  # [m/rad] k
    drift: float  # [rad/m] c
    rms_trans: float  # [m] per long window: true distance minus the model's
    rms_theta: float  # [rad] per long window: true heading change minus the model's
    rms_theta_by_delay: dict[float, float] = field(default_factory=dict)  # [rad] per short window, step 3
    windows: int = 0

    def load_kwargs(self) -> dict:
        """``load_mrclam`` keyword arguments."""
        return {
            "odometry_delay": self.delay,
            "odometry_scale": list(self.scale),
            "odometry_turn_slowdown": self.turn_slowdown,
            "odometry_drift": self.drift,
        }


def _integrals(t: np.ndarray, f: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """``∫ f dt`` over each interval of ``grid``, ``f`` held from each of its times ``t`` to the next."""
    cum = np.concatenate(([0.0], np.cumsum(f[:-1] * np.diff(t))))
    return np.diff(np.interp(grid, t, cum))


def read_log(path: str | Path, robot: str) -> tuple[np.ndarray, np.ndarray]:
    """One robot's odometry ``(N, 3)`` and ground truth ``(G, 4)`` (:func:`read_odometry`, :func:`read_groundtruth`)."""
    root = Path(path)
    return read_odometry(root / f"{robot}_Odometry.dat")[0], read_groundtruth(
        root / f"{robot}_Groundtruth.dat"
    )[0]


def odometry_windows(
    odometry: np.ndarray, groundtruth: np.ndarray, *, delay: float, window: float = 1.0, sub: float = 0.1
) -> dict:
    """The windows of step 1 for one log (:func:`read_log`'s arrays): true ``distance``, ``dtheta``.

    The true distance of a window is the sum, over its sub-intervals of ``sub`` seconds, of the
    displacement along each sub-interval's mid heading (the path length, not the chord: over a 5 s arc
    of 2 rad the chord is 16 % shorter).

    Returns:
        ``{"distance" (n,), "dtheta" (n,), "grid" (n + 1,) the window edges, "keep" (n,) bool (no Vicon gap
        over :data:`MAX_GT_GAP` inside), "odometry" (N, 3) delay-shifted}``.
    """
    odo, gt = odometry.copy(), groundtruth
    odo[:, 0] += delay
    per = max(1, round(window / sub))  # sub-intervals per window
    t0, t1 = max(odo[0, 0], gt[0, 0]), min(odo[-1, 0], gt[-1, 0])
    fine = t0 + (window / per) * np.arange(int((t1 - t0) / (window / per)) + 1)
    fine = fine[: (fine.size - 1) // per * per + 1]  # whole windows only
    gap = np.zeros(fine.size - 1, dtype=bool)
    for g in np.flatnonzero(np.diff(gt[:, 0]) > MAX_GT_GAP):
        gap |= (fine[:-1] < gt[g + 1, 0]) & (fine[1:] > gt[g, 0])
    th = np.interp(fine, gt[:, 0], np.unwrap(gt[:, 3]))
    dx, dy = np.diff(np.interp(fine, gt[:, 0], gt[:, 1])), np.diff(np.interp(fine, gt[:, 0], gt[:, 2]))
    mid = th[:-1] + 0.5 * np.diff(th)
    forward = dx * np.cos(mid) + dy * np.sin(mid)
    return {
        "distance": forward.reshape(-1, per).sum(1),
        "dtheta": np.diff(th).reshape(-1, per).sum(1),
        "grid": fine[::per],
        "keep": ~gap.reshape(-1, per).any(1),
        "odometry": odo,
    }


def _fit(wins: list[dict]) -> tuple[float, float, float, float, float, float]:
    """Step 2 on the windows of one delay: ``s_v, k, s_w, c`` and the rms residuals (distance, heading)."""
    F, d = [], []
    for w in wins:  # distance ~ s_v ∫v - k ∫|w|[v > 0]
        t, v, om = w["odometry"].T
        F.append(np.stack((_integrals(t, v, w["grid"]), _integrals(t, np.abs(om) * (v > 0), w["grid"])), -1))
        F[-1], d_w = F[-1][w["keep"]], w["distance"][w["keep"]]
        d.append(d_w)
    (s_v, minus_k), *_ = np.linalg.lstsq(np.concatenate(F), np.concatenate(d), rcond=None)
    k = float(-minus_k)
    G, h, r_trans = [], [], []
    for w, d_w in zip(wins, d):  # then dtheta ~ s_w ∫w + c ∫v'
        t, v, om = w["odometry"].T
        v_exec = executed_velocities(w["odometry"][:, 1:], scale=(s_v, 1.0), turn_slowdown=k)[:, 0]
        G.append(np.stack((_integrals(t, om, w["grid"]), _integrals(t, v_exec, w["grid"])), -1)[w["keep"]])
        h.append(w["dtheta"][w["keep"]])
        r_trans.append(d_w - _integrals(t, v_exec, w["grid"])[w["keep"]])
    (s_w, c), *_ = np.linalg.lstsq(np.concatenate(G), np.concatenate(h), rcond=None)
    r_theta = np.concatenate(h) - np.concatenate(G) @ np.array([s_w, c])
    rms = (float(np.sqrt(np.mean(np.concatenate(r_trans) ** 2))), float(np.sqrt(np.mean(r_theta**2))))
    return float(s_v), k, float(s_w), float(c), *rms


def fit_odometry_model(
    logs: Sequence[tuple[str | Path, str]],
    *,
    delays: Sequence[float] = DELAYS,
    delay_window: float = 0.5,
    window: float = 5.0,
) -> OdometryFit:
    """Fit ``delay, s_v, s_w, k, c`` on ``logs`` (``(dataset directory, robot)`` pairs), steps 1-3 above.

    The delay is chosen on short windows (``delay_window`` [s]: the timing of each command change
    matters there), the four factors on long ones (``window`` [s]: a command change that the model times
    slightly wrong is a small part of a long window, so the least-squares factors are not attenuated
    towards 0 by it: on 1 s windows ``s_w`` comes out 0.93, on 5 s 0.95, in steady arcs 0.96-0.98).

    Raises:
        ValueError: no logs, no delays, or a window not > 0.
    """
    if not logs:
        raise ValueError("logs: expected at least one (path, robot) pair, got none")
    if not delays:
        raise ValueError("delays: expected at least one delay [s], got none")
    for name, value in (("delay_window", delay_window), ("window", window)):
        if not value > 0:
            raise ValueError(f"{name}: must be > 0 [s], got {value}")
    data = [read_log(p, r) for p, r in logs]
    # 1 + 3. the delay with the smallest heading residual on short windows
    by_delay = {
        float(dl): _fit([odometry_windows(o, g, delay=float(dl), window=delay_window) for o, g in data])[5]
        for dl in delays
    }
    delay = min(by_delay, key=by_delay.__getitem__)
    # 2. the factors at that delay on long windows
    wins = [odometry_windows(o, g, delay=delay, window=window) for o, g in data]
    s_v, k, s_w, c, rms_trans, rms_theta = _fit(wins)
    return OdometryFit(
        delay=delay,
        scale=(s_v, s_w),
        turn_slowdown=k,
        drift=c,
        rms_trans=rms_trans,
        rms_theta=rms_theta,
        rms_theta_by_delay=by_delay,
        windows=int(sum(w["keep"].sum() for w in wins)),
    )
