"""The rigid planar alignment of an estimated map (torchslam.alignment) and the aligned replay metrics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_replay import sim_ekf, simulate_log

from torchslam.alignment import RigidTransform2D, align_points
from torchslam.replay import replay, replay_metrics, trajectory_metrics


def test_align_points_recovers_a_rigid_motion() -> None:
    rng = np.random.default_rng(0)
    truth = rng.uniform(-5.0, 5.0, (12, 2))
    move = RigidTransform2D(-0.3, np.array([1.5, -0.7]))
    est = move.apply(truth) + 0.01 * rng.standard_normal((12, 2))  # the map rotated, shifted, a little noise
    fit = align_points(est, truth)
    assert fit.rotation == pytest.approx(0.3, abs=0.01)  # undoes the -0.3 rad
    assert np.sqrt(np.mean(np.sum((fit.apply(est) - truth) ** 2, 1))) < 0.02
    # exact without noise, and the least-squares optimum: no small rotation or shift does better
    exact = align_points(move.apply(truth), truth)
    np.testing.assert_allclose(exact.apply(move.apply(truth)), truth, atol=1e-12)
    sse = lambda f: np.sum((f.apply(est) - truth) ** 2)  # noqa: E731
    for d in (1e-3, -1e-3):
        assert sse(fit) <= sse(RigidTransform2D(fit.rotation + d, fit.translation))
        assert sse(fit) <= sse(RigidTransform2D(fit.rotation, fit.translation + d))


def test_align_points_never_reflects_and_moves_poses() -> None:
    truth = np.array([[0.0, 0.0], [3.0, 0.0], [0.0, 1.0], [2.0, 2.0]])
    mirrored = truth * [1.0, -1.0]  # a reflection is not a rigid motion: the fit stays a rotation
    fit = align_points(mirrored, truth)
    assert np.linalg.det(fit.matrix()) == pytest.approx(1.0)
    poses = np.array([[1.0, 0.0, 3.1], [0.0, 2.0, -0.5]])
    moved = RigidTransform2D(0.2, np.array([0.5, 0.0])).apply_poses(poses)
    c, s = math.cos(0.2), math.sin(0.2)
    np.testing.assert_allclose(moved[0, :2], [c + 0.5, s])
    assert moved[0, 2] == pytest.approx(3.3 - 2 * math.pi) and moved[1, 2] == pytest.approx(-0.3)


def test_align_points_refuses_bad_input() -> None:
    with pytest.raises(ValueError, match=r"expected two \(N, 2\) arrays with N >= 2"):
        align_points(np.zeros((1, 2)), np.zeros((1, 2)))
    with pytest.raises(ValueError, match=r"expected two \(N, 2\) arrays"):
        align_points(np.zeros((3, 2)), np.zeros((4, 2)))
    with pytest.raises(ValueError, match="finite"):
        align_points(np.full((3, 2), np.nan), np.zeros((3, 2)))


def test_metrics_report_the_error_left_after_aligning_the_map() -> None:
    """An estimate that is the truth rotated about a point: the unaligned RMSEs are large, the aligned ones
    zero, and ``map_rotation_rad`` is the rotation that undoes it; the existing keys keep their meaning."""
    log = simulate_log(3, T=120)
    move = RigidTransform2D(0.15, np.array([0.2, -0.1]))
    seen = np.ones(log.num_landmarks, dtype=bool)
    m = trajectory_metrics(
        log,
        poses=move.apply_poses(log.true_poses),
        pose_covs=None,
        landmarks=move.apply(log.true_landmarks),
        seen=seen,
    )
    assert m["map_rotation_rad"] == pytest.approx(-0.15)
    assert m["landmark_rmse_aligned_m"] < 1e-9 and m["pose_rmse_map_aligned_m"] < 1e-9
    assert m["landmark_rmse_m"] > 0.1 and m["pose_rmse_m"] > 0.1  # unaligned, as before
    # one landmark is not enough to align: the keys are absent
    one = trajectory_metrics(log, poses=log.true_poses, pose_covs=None, landmarks=log.true_landmarks,
                             seen=np.arange(log.num_landmarks) == 0)  # fmt: skip
    assert "map_rotation_rad" not in one and one["landmark_rmse_m"] == 0.0
    # the filter's replay carries them too, and aligning never raises the landmark RMSE
    res = replay_metrics(log, replay(log, sim_ekf()))
    assert res["landmark_rmse_aligned_m"] <= res["landmark_rmse_m"] and abs(res["map_rotation_rad"]) < 0.1


def test_a_diverged_estimate_has_undefined_nees_and_no_alignment() -> None:
    """A filter that diverged (non-finite poses or covariances) gets NaN NEES and RMSE, which the
    leave-one-log-out search counts as infinitely bad, instead of stopping the search."""
    log = simulate_log(4, T=60)
    poses = log.true_poses.copy()
    covs = np.broadcast_to(1e-4 * np.eye(3), (log.num_steps + 1, 3, 3)).copy()
    ok = trajectory_metrics(log, poses=poses, pose_covs=covs, landmarks=log.true_landmarks,
                            seen=np.ones(log.num_landmarks, dtype=bool))  # fmt: skip
    assert ok["pose_nees_mean"] == 0.0 and ok["map_rotation_rad"] == pytest.approx(0.0, abs=1e-12)
    poses[30:], covs[30:] = np.nan, np.inf
    lms = log.true_landmarks.copy()
    lms[2] = np.nan
    m = trajectory_metrics(log, poses=poses, pose_covs=covs, landmarks=lms,
                           seen=np.ones(log.num_landmarks, dtype=bool))  # fmt: skip
    assert (
        math.isnan(m["pose_nees_mean"]) and math.isnan(m["pose_rmse_m"]) and math.isnan(m["landmark_rmse_m"])
    )
    assert "map_rotation_rad" not in m
