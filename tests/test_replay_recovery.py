"""The replay's lost-lock rule (``torchslam.replay.Recovery``): a log whose odometry model is wrong and whose
landmarks are out of view for a while loses lock at the gate; the rule notices, inflates the pose
covariance, and the filter comes back; a consistent log never triggers it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from tests.simlog import record_log
from torchslam import EKFSLAM, MotionModel, RangeBearingSensor
from torchslam.datasets import SlamLog
from torchslam.replay import Recovery, replay, replay_batch, replay_metrics

F64 = torch.float64
MOTION = dict(sigma_trans=0.05, sigma_theta=0.05, floor_trans=0.002, floor_theta=0.002)
SENSOR = dict(sigma_range=0.05, sigma_bearing=0.01)
BACK = 0.3  # [m] the stated error: the last 100 steps' largest position error once the rule has recovered


def blind_log(seed: int, *, turn_error: float, T: int = 800, L: int = 12, blind=(300, 400)) -> SlamLog:
    """Loops among random landmarks; the robot turns ``turn_error`` [rad] per step more than its odometry
    says (10 % of the logged 0.02 rad at 0.002: a wrong odometry model) and sees nothing in steps
    ``blind``, so that the heading error grows unseen and every reading after the gap fails the gate."""
    g = torch.Generator().manual_seed(seed)
    motion, sensor = MotionModel(**MOTION), RangeBearingSensor(**SENSOR, max_range=4.0)
    landmarks = (torch.rand(1, L, 2, generator=g, dtype=F64) - 0.5) * 12.0  # [m]
    controls = torch.stack((torch.full((T,), 0.1, dtype=F64), torch.full((T,), 0.02, dtype=F64)), -1)
    pose = torch.tensor([[0.0, -5.0, 0.0]], dtype=F64)
    drift = torch.tensor([[0.0, turn_error]], dtype=F64)
    log = record_log(
        motion, sensor, landmarks, controls, pose, g, dt=0.1, initial_cov=1e-6, landmark_ids=np.arange(L),
        drift=drift,
    )  # fmt: skip
    keep = (log.meas_step < blind[0]) | (log.meas_step >= blind[1])
    return dataclasses.replace(
        log,
        meas_step=log.meas_step[keep],
        meas_landmark=log.meas_landmark[keep],
        meas_range=log.meas_range[keep],
        meas_bearing=log.meas_bearing[keep],
    )


def ekf(gate_prob: float | None = 0.999) -> EKFSLAM:
    return EKFSLAM(MotionModel(**MOTION), RangeBearingSensor(**SENSOR), gate_prob=gate_prob)


def run(log: SlamLog, recovery: Recovery | None) -> tuple[dict, np.ndarray]:
    with torch.inference_mode():
        res = replay(log, ekf(), recovery=recovery)
    err = np.linalg.norm(res.poses[:, :2].numpy() - log.true_poses[:, :2], axis=1)
    return replay_metrics(log, res), err


@pytest.mark.parametrize("seed", [0, 2])
def test_wrong_odometry_loses_lock_and_the_rule_brings_it_back(seed: int) -> None:
    log = blind_log(seed, turn_error=0.002)
    lost, lost_err = run(log, None)
    # without the rule the gate keeps the filter lost: most readings after the gap rejected, metres off
    assert lost["recovery_triggers"] == 0 and lost["lost_lock_detections"] >= 1  # detected, not recovered
    assert lost["measurements_gated"] > 500 and lost_err[-100:].max() > 1.0, lost
    back, err = run(log, Recovery())
    assert back["recovery_triggers"] >= 1 and back["lost_lock_detections"] == back["recovery_triggers"], back
    assert any(k >= 300 for k in back["recovery_steps"])  # it fired after the gap
    assert back["measurements_gated"] < 0.2 * lost["measurements_gated"]
    assert err[-100:].max() < BACK, err[-100:].max()
    assert back["pose_rmse_m"] < 0.5 * lost["pose_rmse_m"]
    assert not back["worse_than_dead_reckoning"]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_consistent_log_never_triggers_it(seed: int) -> None:
    log = blind_log(seed, turn_error=0.0)  # the same gap, the odometry model right
    plain, _ = run(log, None)
    with_rule, _ = run(log, Recovery())
    assert with_rule["recovery_triggers"] == 0 and with_rule["recovery_steps"] == []
    assert plain["lost_lock_detections"] == with_rule["lost_lock_detections"] == 0
    assert with_rule["pose_rmse_m"] == plain["pose_rmse_m"]  # the rule changed nothing


def test_batched_rule_per_filter_equals_the_single_replays() -> None:
    log = blind_log(0, turn_error=0.002, T=500)
    with torch.inference_mode():
        both = replay_batch(log, ekf(), 2, recovery=[None, Recovery(gated_run=5)])
        single = replay(log, ekf(), recovery=Recovery(gated_run=5))
        off = replay(log, ekf())
    torch.testing.assert_close(both[1].poses, single.poses, rtol=0, atol=1e-10)
    torch.testing.assert_close(both[0].poses, off.poses, rtol=0, atol=1e-10)
    assert int(both[1].recoveries.sum()) == int(single.recoveries.sum()) >= 1
    assert int(both[0].recoveries.sum()) == 0


def test_bad_values_are_refused_naming_the_key() -> None:
    for kw, key in (
        ({"gated_run": 0}, "recovery.gated_run"),
        ({"gated_run": 2.5}, "recovery.gated_run"),
        ({"position_std": -1.0}, "recovery.position_std"),
        ({"heading_std": float("nan")}, "recovery.heading_std"),
        ({"position_std": 0.0, "heading_std": 0.0}, "recovery.position_std"),
    ):
        with pytest.raises(ValueError, match=key):
            Recovery(**kw)
    log = blind_log(0, turn_error=0.0, T=20)
    with pytest.raises(ValueError, match="recovery: .*gate"):
        replay(log, ekf(None), recovery=Recovery())


def test_summary_line_counts_the_triggers_and_warns_below_dead_reckoning() -> None:
    from train.replay import summary_line

    m = dict(steps=10, measurements=5, landmarks_seen=2, landmarks_total=3, wall_time_s=1.0,
             pose_rmse_m=1.2, landmark_rmse_m=0.2, dead_reckoning_pose_rmse_m=1.1,
             measurements_gated=378, lost_lock_detections=6, recovery_triggers=4)  # fmt: skip
    line = summary_line(m, "out")
    assert "gated=378, lost_lock=6, recoveries=4" in line
    assert "WARNING: the filter lost lock 2 times without recovery" in line
    assert "WARNING: pose RMSE 1.200 m is worse than dead reckoning's 1.100 m" in line
    assert "WARNING" not in summary_line({**m, "pose_rmse_m": 0.3, "lost_lock_detections": 4}, "out")
    # no truth: no warning, the counts still there
    bare = {k: v for k, v in m.items() if not k.endswith("_m") and k != "lost_lock_detections"}
    assert "no ground truth" in summary_line(bare, "out") and "WARNING" not in summary_line(bare, "out")
