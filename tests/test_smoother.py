"""The GTSAM batch smoother (optional extra): factor covariances, recovery of a simulated truth."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch
from test_replay import SIM_MOTION, SIM_SENSOR, sim_ekf, simulate_log

from torchslam.replay import replay, replay_metrics, trajectory_metrics

gtsam = pytest.importorskip("gtsam", reason="the gtsam extra is not installed (pip install -e '.[gtsam]')")

from torchslam.replay.smoother import MotionNoise, SensorNoise, _odometry_cov, smooth  # noqa: E402

MOTION, SENSOR = MotionNoise(**SIM_MOTION), SensorNoise(**SIM_SENSOR)


@pytest.mark.parametrize("u", [(0.3, 0.0), (0.2, 0.8), (0.05, -1.2)])
def test_odometry_factor_covariance_matches_the_motion_model(u: tuple[float, float]) -> None:
    """The between factor's covariance is that of GTSAM's error of the realised relative pose (to first
    order: small noise, where the Logmap's coupling of heading and translation is negligible)."""
    rng = np.random.default_rng(0)
    motion = MotionNoise(*(0.1 * v for v in MOTION))
    std = np.array(
        [
            motion.sigma_trans * abs(u[0]) + motion.floor_trans,
            motion.sigma_theta * abs(u[1]) + motion.floor_theta,
        ]
    )
    measured = gtsam.Pose2(u[0], 0.0, u[1])
    errs = []
    for e in rng.standard_normal((4000, 2)) * std:
        realised = gtsam.Pose2(u[0] + e[0], 0.0, u[1] + e[1])  # drive d + e_d, then turn d_theta + e_theta
        errs.append(measured.localCoordinates(realised))
    sample = np.cov(np.asarray(errs).T)
    model = _odometry_cov(np.asarray(u), motion, 1e-9)
    scale = np.sqrt(np.diag(model) + (0.01 * std.max()) ** 2)
    assert np.abs((sample - model) / np.outer(scale, scale)).max() < 0.1, (sample, model)


def test_smoother_recovers_the_truth_better_than_dead_reckoning_and_the_filter() -> None:
    log = simulate_log(11, T=300)
    with torch.inference_mode():
        ekf = replay(log, sim_ekf())
    m_ekf = replay_metrics(log, ekf)
    # Levenberg-Marquardt from the filter's trajectory and map, as train/replay.py starts it
    res = smooth(
        log,
        MOTION,
        SENSOR,
        lateral_std=1e-3,
        initial_poses=ekf.poses.numpy(),
        initial_landmarks=ekf.final.landmarks[0].numpy(),
    )
    m = trajectory_metrics(
        log,
        poses=res.poses,
        pose_covs=res.pose_covs,
        landmarks=res.landmarks,
        seen=res.seen,
        dead_reckoning=ekf.dead_reckoning.numpy(),
    )
    assert m["pose_rmse_m"] < 0.1 * m["dead_reckoning_pose_rmse_m"], m
    assert m["pose_rmse_m"] < 0.7 * m_ekf["pose_rmse_m"], (m["pose_rmse_m"], m_ekf["pose_rmse_m"])
    assert m["landmark_rmse_m"] < 0.9 * m_ekf["landmark_rmse_m"], (
        m["landmark_rmse_m"],
        m_ekf["landmark_rmse_m"],
    )
    assert res.final_error < res.initial_error and res.seen.sum() == m_ekf["landmarks_seen"]
    # consistent on its own model: pose NEES near 3 (3 dof), loose bounds for one run
    assert 1.0 < m["pose_nees_mean"] < 6.0, m
    # the same optimum from the truth itself (so not a local minimum near the EKF's guess)
    ref = smooth(log, MOTION, SENSOR, initial_poses=log.true_poses, initial_landmarks=log.true_landmarks)
    np.testing.assert_allclose(res.poses[:, :2], ref.poses[:, :2], atol=1e-4)
    # iSAM2, without the EKF's initial guess, reaches it too
    inc = smooth(log, MOTION, SENSOR, optimizer="isam2", marginals=False)
    np.testing.assert_allclose(inc.poses[:, :2], res.poses[:, :2], atol=2e-3)
    np.testing.assert_allclose(inc.landmarks[res.seen], res.landmarks[res.seen], atol=2e-3)


def test_smoother_bad_arguments() -> None:
    log = simulate_log(12, T=20)
    with pytest.raises(ValueError, match="optimizer: expected one of lm, isam2, got 'gn'"):
        smooth(log, MOTION, SENSOR, optimizer="gn")
    with pytest.raises(ValueError, match="lateral_std: must be finite and > 0"):
        smooth(log, MOTION, SENSOR, lateral_std=0.0)
    assert math.isfinite(smooth(log, MOTION, SENSOR, marginals=False).final_error)
    with pytest.raises(ValueError, match=r"^readings: expected a bool mask of shape \("):
        smooth(log, MOTION, SENSOR, readings=np.ones(3, dtype=bool))
    with pytest.raises(ValueError, match="loss: expected one of l2, huber, cauchy, got 'l1'"):
        smooth(log, MOTION, SENSOR, loss="l1")
    with pytest.raises(ValueError, match="loss_scale: must be finite and > 0"):
        smooth(log, MOTION, SENSOR, loss="huber", loss_scale=0.0)


@pytest.mark.parametrize("optimizer", ["lm", "isam2"])
def test_smoother_uses_only_the_readings_given(optimizer: str) -> None:
    """``readings``: the masked-out readings are no factors (a landmark without any is not estimated), and
    dropping a corrupted reading is what fixes the estimate."""
    log = simulate_log(13, T=120)
    bad = log.meas_range.copy()
    bad[5] += 20.0  # a wild outlier
    corrupt = dataclasses.replace(log, meas_range=bad)
    keep = np.ones(log.num_measurements, dtype=bool)
    keep[5] = False
    clean = smooth(log, MOTION, SENSOR, optimizer=optimizer, marginals=False)
    masked = smooth(corrupt, MOTION, SENSOR, optimizer=optimizer, marginals=False, readings=keep)
    wild = smooth(corrupt, MOTION, SENSOR, optimizer=optimizer, marginals=False)
    err = lambda r: np.abs(r.poses[:, :2] - log.true_poses[:, :2]).max()  # noqa: E731
    assert err(masked) < 2 * err(clean) + 0.05 < err(wild)
    # a robust loss keeps the outlier as a factor but bounds its pull (LM only: iSAM2 takes it too, untested)
    if optimizer == "lm":
        for loss in ("huber", "cauchy"):
            robust = smooth(corrupt, MOTION, SENSOR, marginals=False, loss=loss)
            assert err(robust) < 2 * err(clean) + 0.05, loss
        same = smooth(log, MOTION, SENSOR, marginals=False, loss="huber", loss_scale=1e6)  # never reached
        np.testing.assert_allclose(same.poses, clean.poses, atol=1e-9)
    j = int(log.meas_landmark[0])
    only = np.flatnonzero(log.meas_landmark == j)
    none_of_j = np.ones(log.num_measurements, dtype=bool)
    none_of_j[only] = False
    assert not smooth(log, MOTION, SENSOR, optimizer=optimizer, marginals=False, readings=none_of_j).seen[j]


def test_isam2_online_estimate_is_causal() -> None:
    """``online_poses`` (iSAM2): each pose from the data up to it. The same log cut after step ``m`` gives
    the same online poses up to ``m - 1``, to rounding (the cut log has no data after ``m``); before the
    first reading they are dead reckoning; the online estimate is worse than the smoothed one (which
    uses the future too) and better than dead reckoning. LM has none."""
    log = simulate_log(14, T=240)
    full = smooth(log, MOTION, SENSOR, optimizer="isam2", marginals=False)
    assert smooth(log, MOTION, SENSOR, marginals=False).online_poses is None
    m = 150
    keep = log.meas_step <= m
    cut = dataclasses.replace(
        log,
        controls=log.controls[:m],
        meas_step=log.meas_step[keep],
        meas_landmark=log.meas_landmark[keep],
        meas_range=log.meas_range[keep],
        meas_bearing=log.meas_bearing[keep],
        step_times=None if log.step_times is None else log.step_times[: m + 1],
        true_poses=log.true_poses[: m + 1],
    )
    part = smooth(cut, MOTION, SENSOR, optimizer="isam2", marginals=False)
    assert full.online_poses.shape == (log.num_steps + 1, 3) and part.online_poses.shape == (m + 1, 3)
    np.testing.assert_allclose(part.online_poses[:m], full.online_poses[:m], atol=1e-9)
    assert np.abs(part.poses[:m] - full.poses[:m]).max() > 1e-3  # the smoothed poses do use the future
    first = int(log.meas_step[0])
    dead = np.empty((first + 1, 3))
    dead[0] = log.initial_pose
    for k in range(1, first + 1):
        d, dth = log.controls[k - 1]
        dead[k] = dead[k - 1] + (d * math.cos(dead[k - 1, 2]), d * math.sin(dead[k - 1, 2]), dth)
    np.testing.assert_allclose(full.online_poses[:first], dead[:first], atol=1e-12)

    def rmse(poses: np.ndarray) -> float:
        return trajectory_metrics(log, poses=poses, pose_covs=None, landmarks=full.landmarks, seen=full.seen)[
            "pose_rmse_m"
        ]

    with torch.inference_mode():
        dr = replay(log, sim_ekf()).dead_reckoning.numpy()
    assert rmse(full.poses) < rmse(full.online_poses) < 0.5 * rmse(dr)


def test_biased_odometry_factor_jacobians_match_finite_differences() -> None:
    """The bias's odometry factor: GTSAM's linearisation of the custom factor equals central differences
    of its error in each variable's own retraction (poses: Pose2.retract, the bias: +-)."""
    from torchslam.replay.smoother import _biased_odometry_error

    factor = gtsam.CustomFactor(
        gtsam.noiseModel.Unit.Create(3), [1, 2, 3], _biased_odometry_error(0.12, 0.3, 0.1)
    )
    values = gtsam.Values()
    values.insert(1, gtsam.Pose2(0.1, 0.2, 0.3))
    values.insert(2, gtsam.Pose2(0.25, 0.3, 0.62))
    values.insert(3, np.array([0.4]))
    A, _ = factor.linearize(values).jacobian()
    numeric = []
    for key, dim in ((1, 3), (2, 3), (3, 1)):
        for i in range(dim):
            step = np.zeros(dim)
            step[i] = 1e-6
            plus, minus = gtsam.Values(values), gtsam.Values(values)
            if dim == 3:
                plus.update(key, values.atPose2(key).retract(step))
                minus.update(key, values.atPose2(key).retract(-step))
            else:
                plus.update(key, values.atVector(key) + step)
                minus.update(key, values.atVector(key) - step)
            numeric.append((factor.unwhitenedError(plus) - factor.unwhitenedError(minus)) / 2e-6)
    np.testing.assert_allclose(A, np.array(numeric).T, atol=1e-8)
    # with a zero bias it is GTSAM's own between factor
    values.update(3, np.zeros(1))
    own = gtsam.BetweenFactorPose2(1, 2, gtsam.Pose2(0.12, 0.0, 0.3), gtsam.noiseModel.Unit.Create(3))
    np.testing.assert_allclose(factor.unwhitenedError(values), own.unwhitenedError(values), atol=1e-15)


def test_smoother_with_the_heading_bias_state() -> None:
    """``heading_bias``: on a log whose heading drifts (the filter's test log), the smoother with the bias
    state recovers the drift and beats itself without it; a vanishing bias gives the plain smoother's
    optimum (the custom factor and the Python Levenberg-Marquardt against GTSAM's own); refusals."""
    from test_replay_options import MOTION as B_MOTION
    from test_replay_options import SENSOR as B_SENSOR
    from test_replay_options import biased_log

    from torchslam.replay import HeadingBias

    log = biased_log(3, bias=0.01, T=400)
    motion, sensor = MotionNoise(**B_MOTION), SensorNoise(**B_SENSOR)
    plain = smooth(log, motion, sensor, marginals=False)
    res = smooth(log, motion, sensor, heading_bias=HeadingBias(0.02, 1e-4))
    const = smooth(log, motion, sensor, heading_bias=HeadingBias(0.02, 0.0), marginals=False)

    def rmse(r) -> float:
        return trajectory_metrics(log, poses=r.poses, pose_covs=None, landmarks=r.landmarks, seen=r.seen)[
            "pose_rmse_m"
        ]

    assert rmse(res) < 0.7 * rmse(plain) and rmse(const) < 0.7 * rmse(plain), (
        rmse(res),
        rmse(const),
        rmse(plain),
    )
    assert res.heading_bias.shape == (log.num_steps + 1,) and plain.heading_bias is None
    assert abs(res.heading_bias.mean() - 0.01) < 2e-3 and abs(const.heading_bias[0] - 0.01) < 2e-3
    assert np.ptp(const.heading_bias) == 0.0  # one constant bias without a walk
    m = trajectory_metrics(
        log, poses=res.poses, pose_covs=res.pose_covs, landmarks=res.landmarks, seen=res.seen
    )
    assert 1.0 < m["pose_nees_mean"] < 6.0, m
    tiny = smooth(log, motion, sensor, heading_bias=HeadingBias(1e-9, 0.0), marginals=False)
    np.testing.assert_allclose(tiny.poses[:, :2], plain.poses[:, :2], atol=1e-5)
    np.testing.assert_allclose(tiny.landmarks[plain.seen], plain.landmarks[plain.seen], atol=1e-5)
    # from the truth's bias it reaches the same optimum
    again = smooth(
        log,
        motion,
        sensor,
        heading_bias=HeadingBias(0.02, 1e-4),
        initial_bias=np.full(log.num_steps + 1, 0.01),
    )
    np.testing.assert_allclose(again.poses[:, :2], res.poses[:, :2], atol=1e-4)
    with pytest.raises(ValueError, match="heading_bias: needs optimizer='lm'"):
        smooth(log, motion, sensor, optimizer="isam2", heading_bias=HeadingBias(0.02, 1e-4))
    with pytest.raises(ValueError, match=r"heading_bias.walk: must be finite and >= 0 .*got -1.0"):
        smooth(log, motion, sensor, heading_bias=HeadingBias(0.02, -1.0))
    with pytest.raises(ValueError, match=r"^initial_bias: expected \(401,\)"):
        smooth(log, motion, sensor, heading_bias=HeadingBias(0.02, 1e-4), initial_bias=np.zeros(3))
    no_times = dataclasses.replace(log, step_times=None)
    with pytest.raises(ValueError, match="heading_bias: the log has no step_times"):
        smooth(no_times, motion, sensor, heading_bias=HeadingBias(0.02, 1e-4))
