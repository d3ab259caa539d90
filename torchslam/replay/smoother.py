"""Batch smoothing of a recorded log with GTSAM: the accuracy the EKF leaves on the table.

The same log, odometry model and noise values as the filter, solved as one nonlinear least-squares
problem over every pose and landmark (a factor graph) instead of recursively. The smoother is the
reference for the filter on real data, not a replacement: it uses the whole log at once and no
real-time bound. GTSAM is an optional extra (``pip install -e .[gtsam]``); this module imports it on
first use.

Factor graph (state: poses ``x_0..x_T`` as ``Pose2``, landmarks ``l_j`` as ``Point2``):

* a prior on ``x_0``: ``N(log.initial_pose, log.initial_cov)``;
* per step ``k = 1..T``, a between factor ``x_{k-1} -> x_k`` with the measured relative pose
  ``(d_trans, 0, d_theta)`` of the translate-then-rotate model (:mod:`torchslam.motion`: drive along the
  current heading, then turn). Its covariance, in the local coordinates of the measured relative pose,
  is ``A diag(s_t^2, s_lat^2, s_th^2) A^T`` with ``s_t = sigma_trans |d_trans| + floor_trans``,
  ``s_th = sigma_theta |d_theta| + floor_theta`` (eqs. 5-6, exactly the filter's), ``A = blockdiag(R(-d_theta), 1)``
  and ``s_lat = lateral_std``: a small sideways std the odometry model has none of (its covariance would
  be singular);
* per reading (all, or those of ``readings``: the replay passes the ones its filter did not gate), a
  bearing-range factor ``x_k -> l_j`` with std ``(sigma_bearing, sigma_range)``; with ``loss="huber"`` or
  ``"cauchy"`` its squared whitened error ``r^2`` becomes GTSAM's M-estimator ``rho(r)`` with threshold
  ``loss_scale`` (``r`` in stds; the default 1.345 and 2.3849 are the 95 %-efficiency constants), so that
  a reading far off its prediction pulls less than in least squares.

With ``heading_bias`` (the filter's heading-rate bias state, :mod:`torchslam.replay`) the graph holds the
bias too, as the filter models it: variables ``b_0..b_T`` [rad/s] (``Vector1``), a prior
``b_0 ~ N(0, initial_std^2)``, per step a between factor ``b_k - b_{k-1} ~ N(0, walk^2 dt_k)`` (with
``walk = 0`` one constant ``b_0`` for every step), and the odometry factor of step ``k`` measures
``(d_trans, 0, d_theta + dt_k b_{k-1})`` (the filter's ``theta += dt_k b`` after the translate-then-rotate
step). That factor is a GTSAM ``CustomFactor`` (Python) with the error of ``BetweenFactorPose2``,
``Local(m(b), x_{k-1}^-1 x_k)``, and GTSAM's own Jacobians of ``between`` and ``localCoordinates``
(``m(b + db) = m Exp(dt_k db e_theta)``; checked against finite differences in the tests). GTSAM's C++
optimisers call Python factors at a cost that grows with the graph (docs/replay.md, "The online
estimate"), so with the bias Levenberg-Marquardt runs as a Python loop over GTSAM's linearisation and
sparse solve (:func:`_levenberg_marquardt`: the same damping schedule as GTSAM's defaults), and iSAM2 is
refused.

Solved by Levenberg-Marquardt (``optimizer="lm"``, from the initial guess given: the replay passes the
EKF's trajectory and map) or incrementally by iSAM2 (``optimizer="isam2"``: poses predicted by the
odometry from the current estimate, landmarks initialised at their first reading; no EKF involved).
iSAM2 also gives the online estimate (``SmootherResult.online_poses``): each pose as known from the data
up to it, what a causal estimator with the same model and noise values could report.

Example:
    >>> import numpy as np
    >>> from torchslam.datasets import SlamLog
    >>> log = SlamLog(initial_pose=np.zeros(3), initial_cov=1e-4 * np.eye(3), controls=np.full((2, 2), 0.1),
    ...               meas_step=np.array([0, 1, 2]), meas_landmark=np.array([0, 0, 0]),
    ...               meas_range=np.array([2.0, 1.9, 1.8]), meas_bearing=np.array([0.5, 0.52, 0.45]),
    ...               landmark_ids=np.array([7]))
    >>> res = smooth(log, MotionNoise(0.1, 0.1, 0.01, 0.01), SensorNoise(0.1, 0.02))  # doctest: +SKIP
    >>> res.poses.shape, bool(res.seen[0])  # doctest: +SKIP
    ((3, 3), True)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from ..datasets.log import SlamLog
from .engine import HeadingBias

__all__ = ["LOSSES", "MotionNoise", "SensorNoise", "SmootherResult", "gtsam_available", "smooth"]

OPTIMIZERS = ("lm", "isam2")
LOSSES = {"l2": None, "huber": 1.345, "cauchy": 2.3849}  # the reading factors' loss: default threshold [std]


class MotionNoise(NamedTuple):
    """The odometry noise of :class:`torchslam.motion.MotionModel`, eqs. (5)-(6), per control step."""

    sigma_trans: float  # [m/m]
    sigma_theta: float  # [rad/rad]
    floor_trans: float  # [m]
    floor_theta: float  # [rad]


class SensorNoise(NamedTuple):
    """The constant range-bearing noise of :class:`torchslam.sensor.RangeBearingSensor`."""

    sigma_range: float  # [m]
    sigma_bearing: float  # [rad]


@dataclass(frozen=True)
class SmootherResult:
    """Output of :func:`smooth` (``T`` steps, ``L`` landmarks; B-less numpy arrays).

    Attributes:
        poses: ``(T + 1, 3)`` smoothed poses (x [m], y [m], theta [rad]).
        pose_covs: ``(T + 1, 3, 3)`` marginal covariances of the poses in the world frame, or ``None``.
        landmarks: ``(L, 2)`` landmark estimates [m], NaN where the landmark was never read.
        seen: ``(L,)`` bool, the landmark is in the graph.
        initial_error, final_error: the graph's error ``0.5 sum ||r||^2`` at the initial guess and at the
            solution.
        iterations: optimiser iterations (LM) or updates (iSAM2).
        online_poses: iSAM2 only (else ``None``): ``(T + 1, 3)`` the pose as an online estimator knows
            it at each step: at a step with readings, iSAM2's estimate of that step's pose from the
            data up to it (the causal maximum a posteriori estimate, up to iSAM2's partial
            relinearisation); between them, that estimate moved on by the odometry. ``poses`` is the
            same solver's smoothed trajectory (every pose from the whole log).
        heading_bias: with ``heading_bias`` (else ``None``): ``(T + 1,)`` the smoothed bias ``b_k``
            [rad/s], the one in force during step ``k + 1``.
    """

    poses: np.ndarray
    pose_covs: np.ndarray | None
    landmarks: np.ndarray
    seen: np.ndarray
    initial_error: float
    final_error: float
    iterations: int
    online_poses: np.ndarray | None = None
    heading_bias: np.ndarray | None = None


def gtsam_available() -> bool:
    """GTSAM can be imported (the ``gtsam`` extra is installed)."""
    try:
        import gtsam  # noqa: F401
    except ImportError:
        return False
    return True


def _gtsam():
    try:
        import gtsam
    except ImportError as exc:
        raise ImportError(
            f"the batch smoother needs GTSAM: pip install -e '.[gtsam]' (or pip install gtsam) ({exc})"
        ) from None
    return gtsam


def _odometry_cov(u: np.ndarray, motion: MotionNoise, lateral_std: float) -> np.ndarray:
    """``(3, 3)`` covariance of the between factor of control ``u = (d_trans, d_theta)``."""
    s_t = motion.sigma_trans * abs(u[0]) + motion.floor_trans
    s_th = motion.sigma_theta * abs(u[1]) + motion.floor_theta
    c, s = math.cos(u[1]), math.sin(u[1])
    A = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])  # R(-d_theta) on the translation
    return A @ np.diag([s_t**2, lateral_std**2, s_th**2]) @ A.T


def _biased_odometry_error(d_trans: float, d_theta: float, dt: float):
    """The error function of the odometry factor with the bias (module docstring), for ``CustomFactor``:
    keys ``(x_{k-1}, x_k, b)``, error ``Local(m(b), x_{k-1}^-1 x_k)``, ``m(b) = (d_trans, 0, d_theta + dt b)``."""
    import gtsam

    def error(this, values, jacobians):
        keys = this.keys()
        x1, x2 = values.atPose2(keys[0]), values.atPose2(keys[1])
        m = gtsam.Pose2(d_trans, 0.0, d_theta + dt * float(values.atVector(keys[2])[0]))
        if jacobians is None:
            return m.localCoordinates(x1.between(x2))
        Hb1, Hb2, Hm, Hh = (np.zeros((3, 3), order="F") for _ in range(4))
        e = m.localCoordinates(x1.between(x2, Hb1, Hb2), Hm, Hh)
        jacobians[0] = Hh @ Hb1
        jacobians[1] = Hh @ Hb2
        jacobians[2] = dt * Hm[:, 2:3]  # m(b + db) = m Exp(dt db e_theta)
        return e

    return error


def _levenberg_marquardt(
    graph, values, max_iterations: int, *, relative_tol: float = 1e-5, absolute_tol: float = 1e-5
):
    """Levenberg-Marquardt as a Python loop over GTSAM's linearisation and sparse solve, for graphs with
    Python factors (module docstring). The damping of GTSAM's defaults: ``lambda`` from 1e-5, times 10
    after a rejected step and divided by 10 after an accepted one, ``lambda I`` added per variable; it
    stops when an iteration lowers the error by less than ``absolute_tol`` or ``relative_tol`` times the
    error, when ``lambda`` exceeds 1e5, or after ``max_iterations``.

    Returns:
        ``(values, iterations)``.
    """
    import gtsam

    size = {"x": 3, "l": 2, "b": 1}  # Pose2, Point2, Vector1 by the keys' symbols (smooth)
    dims = {int(key): size[chr(gtsam.Symbol(key).chr())] for key in values.keys()}
    error = graph.error(values)
    lam, iterations = 1e-5, 0
    while iterations < max_iterations:
        linear = graph.linearize(values)
        iterations += 1
        while True:
            damped = linear.clone()
            for key, d in dims.items():
                damped.add(
                    gtsam.JacobianFactor(
                        key, math.sqrt(lam) * np.eye(d), np.zeros(d), gtsam.noiseModel.Unit.Create(d)
                    )
                )
            trial = values.retract(damped.optimize())
            new_error = graph.error(trial)
            if new_error < error:
                break
            lam *= 10.0
            if lam > 1e5:
                return values, iterations
        lam /= 10.0
        decrease, values, error = error - new_error, trial, new_error
        if decrease < absolute_tol or decrease < relative_tol * (error + decrease):
            break
    return values, iterations


def _compose(p: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The noise-free translate-then-rotate motion (x + d cos th, y + d sin th, th + d_theta)."""
    return np.array([p[0] + u[0] * math.cos(p[2]), p[1] + u[0] * math.sin(p[2]), p[2] + u[1]])


def _sighting(p: np.ndarray, r: float, b: float) -> np.ndarray:
    return np.array([p[0] + r * math.cos(p[2] + b), p[1] + r * math.sin(p[2] + b)])


def smooth(
    log: SlamLog,
    motion: MotionNoise,
    sensor: SensorNoise,
    *,
    lateral_std: float = 1e-3,
    optimizer: str = "lm",
    initial_poses: np.ndarray | None = None,
    initial_landmarks: np.ndarray | None = None,
    max_iterations: int = 100,
    marginals: bool = True,
    readings: np.ndarray | None = None,
    loss: str = "l2",
    loss_scale: float | None = None,
    heading_bias: HeadingBias | None = None,
    initial_bias: np.ndarray | None = None,
) -> SmootherResult:
    """Smooth ``log`` (factor graph of the module docstring).

    Args:
        log: a validated log.
        motion, sensor: the noise values (those of the filter being compared).
        lateral_std: sideways std per step [m] of the between factors (> 0).
        optimizer: ``"lm"`` (Levenberg-Marquardt from the initial guess) or ``"isam2"`` (incremental).
        initial_poses: ``(T + 1, 3)`` LM's initial poses (default: dead reckoning from the initial pose).
        initial_landmarks: ``(L, 2)`` LM's initial landmarks; NaN rows (and the default) are placed at
            their first reading from the initial pose of that step.
        max_iterations: LM iterations at most.
        marginals: compute the pose marginal covariances (``SmootherResult.pose_covs``).
        readings: ``(M,)`` bool, the readings that become factors (default: all); e.g. those the filter
            did not gate, so that both estimators see the same data.
        loss: the reading factors' loss, ``"l2"`` (least squares), ``"huber"`` or ``"cauchy"``.
        loss_scale: the robust loss's threshold in stds of the whitened error (> 0; default: ``LOSSES``).
        heading_bias: the filter's heading-rate bias state, the replay's own (validated) settings
            (module docstring; needs ``log.step_times`` and ``optimizer="lm"``), or ``None``: no bias.
        initial_bias: ``(T + 1,)`` the initial ``b_0..b_T`` [rad/s] (the replay passes the filter's
            estimate; default: zero).

    Returns:
        :class:`SmootherResult`.
    """
    gtsam = _gtsam()
    if optimizer not in OPTIMIZERS:
        raise ValueError(f"optimizer: expected one of {', '.join(OPTIMIZERS)}, got {optimizer!r}")
    if not (math.isfinite(lateral_std) and lateral_std > 0):
        raise ValueError(f"lateral_std: must be finite and > 0 [m], got {lateral_std}")
    if loss not in LOSSES:
        raise ValueError(f"loss: expected one of {', '.join(LOSSES)}, got {loss!r}")
    k = LOSSES[loss] if loss_scale is None else float(loss_scale)
    if loss != "l2" and not (math.isfinite(k) and k > 0):
        raise ValueError(f"loss_scale: must be finite and > 0 [std], got {loss_scale}")
    T, L = log.num_steps, log.num_landmarks
    if heading_bias is not None:
        if log.step_times is None:
            raise ValueError("heading_bias: the log has no step_times (the bias is per second)")
        if optimizer != "lm":
            raise ValueError(
                f"heading_bias: needs optimizer='lm' (iSAM2 would call its Python factor from C++), got {optimizer!r}"
            )
        b_std, b_walk = float(heading_bias.initial_std), float(heading_bias.walk)  # HeadingBias checked them
        step_dt = np.diff(log.step_times)
        try:  # the bias's factor takes GTSAM's Pose2 Jacobians, exposed to Python from GTSAM 4.3 on
            gtsam.Pose2().between(gtsam.Pose2(), np.zeros((3, 3), order="F"), np.zeros((3, 3), order="F"))
        except TypeError:
            raise ValueError(
                "heading_bias: needs GTSAM >= 4.3 (Pose2 Jacobians in Python; pip install -U gtsam), got "
                f"{getattr(gtsam, '__version__', 'an older version')}"
            ) from None
    if initial_bias is not None:
        initial_bias = np.asarray(initial_bias, dtype=float)
        if heading_bias is None or initial_bias.shape != (T + 1,) or not np.isfinite(initial_bias).all():
            raise ValueError(
                f"initial_bias: expected ({T + 1},) finite values with heading_bias, got shape {initial_bias.shape}"
            )
    use = np.ones(log.num_measurements, dtype=bool) if readings is None else np.asarray(readings)
    if use.shape != (log.num_measurements,) or use.dtype != bool:
        raise ValueError(
            f"readings: expected a bool mask of shape ({log.num_measurements},), got {use.dtype} {use.shape}"
        )
    used = np.flatnonzero(use)
    X = lambda k: gtsam.symbol("x", k)  # noqa: E731
    Lm = lambda j: gtsam.symbol("l", j)  # noqa: E731
    # Bk(k): the key of b_k (k = 0..T), the bias in force during step k + 1; one b_0 without a walk
    Bk = lambda k: gtsam.symbol("b", 0 if heading_bias is None or b_walk == 0 else k)  # noqa: E731
    prior_cov = 0.5 * (log.initial_cov + log.initial_cov.T) + 1e-12 * np.eye(3)
    meas_noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([sensor.sigma_bearing, sensor.sigma_range]))
    if loss != "l2":
        estimator = {"huber": gtsam.noiseModel.mEstimator.Huber, "cauchy": gtsam.noiseModel.mEstimator.Cauchy}
        meas_noise = gtsam.noiseModel.Robust.Create(estimator[loss].Create(k), meas_noise)
    by_step: dict[int, list[int]] = {}
    for i in used.tolist():
        by_step.setdefault(int(log.meas_step[i]), []).append(i)

    def odometry_factor(k: int):
        u = log.controls[k - 1]
        noise = gtsam.noiseModel.Gaussian.Covariance(_odometry_cov(u, motion, lateral_std))
        if heading_bias is None:
            return gtsam.BetweenFactorPose2(X(k - 1), X(k), gtsam.Pose2(float(u[0]), 0.0, float(u[1])), noise)
        error = _biased_odometry_error(float(u[0]), float(u[1]), float(step_dt[k - 1]))
        return gtsam.CustomFactor(noise, [X(k - 1), X(k), Bk(k - 1)], error)

    def bias_factors(k: int) -> list:
        """The bias's prior (k = 0) and its random-walk step k (none without a bias or a walk)."""
        if heading_bias is None or (k > 0 and b_walk == 0):
            return []
        if k == 0:
            return [gtsam.PriorFactorVector(Bk(0), np.zeros(1), gtsam.noiseModel.Isotropic.Sigma(1, b_std))]
        sigma = b_walk * math.sqrt(float(step_dt[k - 1]))  # b_k - b_{k-1} ~ N(0, walk^2 dt_k)
        return [
            gtsam.BetweenFactorVector(
                Bk(k - 1), Bk(k), np.zeros(1), gtsam.noiseModel.Isotropic.Sigma(1, sigma)
            )
        ]

    def reading_factor(i: int):
        return gtsam.BearingRangeFactor2D(
            X(int(log.meas_step[i])),
            Lm(int(log.meas_landmark[i])),
            gtsam.Rot2(float(log.meas_bearing[i])),
            float(log.meas_range[i]),
            meas_noise,
        )

    prior = gtsam.PriorFactorPose2(
        X(0), gtsam.Pose2(*map(float, log.initial_pose)), gtsam.noiseModel.Gaussian.Covariance(prior_cov)
    )
    seen = np.zeros(L, dtype=bool)
    seen[np.unique(log.meas_landmark[used])] = True

    if optimizer == "lm":
        # 1. the whole graph and the initial guess
        graph = gtsam.NonlinearFactorGraph()
        graph.add(prior)
        for k in range(T + 1):
            if k > 0:
                graph.add(odometry_factor(k))
            for f in bias_factors(k):
                graph.add(f)
        for i in used.tolist():
            graph.add(reading_factor(i))
        if initial_poses is None:
            initial_poses = np.empty((T + 1, 3))
            initial_poses[0] = log.initial_pose
            for k in range(1, T + 1):
                initial_poses[k] = _compose(initial_poses[k - 1], log.controls[k - 1])
        lm0 = (
            np.full((L, 2), np.nan) if initial_landmarks is None else np.array(initial_landmarks, dtype=float)
        )
        values = gtsam.Values()
        for k in range(T + 1):
            values.insert(X(k), gtsam.Pose2(*map(float, initial_poses[k])))
        for i in used.tolist():  # first reading of a landmark without an initial value
            j = int(log.meas_landmark[i])
            if not np.isfinite(lm0[j]).all():
                lm0[j] = _sighting(
                    initial_poses[int(log.meas_step[i])], log.meas_range[i], log.meas_bearing[i]
                )
        for j in np.flatnonzero(seen):
            values.insert(Lm(int(j)), gtsam.Point2(*map(float, lm0[j])))
        if heading_bias is not None:
            b0 = np.zeros(T + 1) if initial_bias is None else initial_bias
            for k in range(T + 1 if b_walk > 0 else 1):
                values.insert(Bk(k), np.array([b0[k]]))
        # 2. Levenberg-Marquardt (with the bias's Python factors: from Python, module docstring)
        initial_error = graph.error(values)
        if heading_bias is None:
            params = gtsam.LevenbergMarquardtParams()
            params.setMaxIterations(int(max_iterations))
            opt = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
            result = opt.optimize()
            iterations = int(opt.iterations())
        else:
            result, iterations = _levenberg_marquardt(graph, values, int(max_iterations))
    else:
        # 1'. iSAM2: one update per step, new poses from the odometry, landmarks at their first reading
        isam_params = gtsam.ISAM2Params()
        isam_params.setRelinearizeThreshold(0.01)  # relinearise variables that moved by more than this
        isam_params.relinearizeSkip = 1  # check at every update
        isam = gtsam.ISAM2(isam_params)
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        graph.add(prior)
        values.insert(X(0), gtsam.Pose2(*map(float, log.initial_pose)))
        full = gtsam.NonlinearFactorGraph()
        full.add(prior)
        initial = gtsam.Values()
        initial.insert(X(0), gtsam.Pose2(*map(float, log.initial_pose)))
        pose = np.array(log.initial_pose, dtype=float)
        added = np.zeros(L, dtype=bool)
        iterations = 0
        online = np.empty((T + 1, 3))
        for k in range(T + 1):
            if k > 0:
                pose = _compose(pose, log.controls[k - 1])
                f = odometry_factor(k)
                graph.add(f)
                full.add(f)
                values.insert(X(k), gtsam.Pose2(*map(float, pose)))
                initial.insert(X(k), gtsam.Pose2(*map(float, pose)))
            for i in by_step.get(k, ()):
                j = int(log.meas_landmark[i])
                f = reading_factor(i)
                graph.add(f)
                full.add(f)
                if not added[j]:
                    p = _sighting(pose, log.meas_range[i], log.meas_bearing[i])
                    values.insert(Lm(j), gtsam.Point2(*map(float, p)))
                    initial.insert(Lm(j), gtsam.Point2(*map(float, p)))
                    added[j] = True
            if k in by_step or k == T:
                isam.update(graph, values)
                iterations += 1
                graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
                last = isam.calculateEstimatePose2(X(k))
                pose = np.array([last.x(), last.y(), last.theta()])
            online[k] = pose
        isam.update(graph, values)
        for _ in range(10):  # more relinearisations of the whole problem
            isam.update()
            iterations += 1
        result = isam.calculateEstimate()
        graph = full
        initial_error = full.error(initial)

    # 3. read out
    poses = np.array([[p.x(), p.y(), p.theta()] for p in (result.atPose2(X(k)) for k in range(T + 1))])
    landmarks = np.full((L, 2), np.nan)
    for j in np.flatnonzero(seen):
        landmarks[j] = result.atPoint2(Lm(int(j)))
    bias_t = None
    if heading_bias is not None:
        bias_t = np.array([result.atVector(Bk(k))[0] for k in range(T + 1)])
    covs = None
    if marginals:
        # from the graph linearised in Python (GTSAM would linearise the Python factors from C++)
        marg = gtsam.Marginals(graph.linearize(result), result)
        covs = np.empty((T + 1, 3, 3))
        for k in range(T + 1):
            # GTSAM's Pose2 covariance is in the body frame: rotate its translation block to the world
            c, s = math.cos(poses[k, 2]), math.sin(poses[k, 2])
            Rw = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            covs[k] = Rw @ marg.marginalCovariance(X(k)) @ Rw.T
    return SmootherResult(
        poses=poses,
        pose_covs=covs,
        landmarks=landmarks,
        seen=seen,
        initial_error=float(initial_error),
        final_error=float(graph.error(result)),
        iterations=iterations,
        online_poses=online if optimizer == "isam2" else None,
        heading_bias=bias_t,
    )


def smoother_info(result: SmootherResult) -> dict[str, Any]:
    """The smoother's bookkeeping for ``metrics.json``."""
    return {
        "initial_error": result.initial_error,
        "final_error": result.final_error,
        "iterations": result.iterations,
    }
