"""The leave-one-log-out machinery: batched candidates equal one replay each; the selection rule."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from test_replay import simulate_log

from torchslam import EKFSLAM, MotionModel, RangeBearingSensor
from torchslam.replay import replay, replay_batch, replay_metrics
from torchslam.replay_tuning import (
    SEARCH_SPACE,
    batch_filter,
    leave_one_log_out,
    objective,
    perturb,
    round_candidate,
    sample_candidates,
    score_candidates,
    select,
)


def test_batched_candidates_equal_one_replay_each() -> None:
    """Filter b of a batch (its own noise, gate and odometry scale) computes what replay() computes alone."""
    log = simulate_log(7, T=120)
    cands = sample_candidates(3, seed=3)
    cands[0]["gate_prob"], cands[1]["gate_prob"], cands[2]["gate_prob"] = None, 0.999, 0.9
    ekf, scale = batch_filter(cands)
    with torch.inference_mode():
        batch = replay_batch(log, ekf, 3, control_scale=scale)
    gated = 0
    for c, got in zip(cands, batch):
        motion = MotionModel(
            *(c[f"motion.{k}"] for k in ("sigma_trans", "sigma_theta", "floor_trans", "floor_theta"))
        )
        sensor = RangeBearingSensor(c["sensor.sigma_range"], c["sensor.sigma_bearing"])
        scaled = dataclasses.replace(
            log, controls=log.controls * [c["odometry_scale_trans"], c["odometry_scale_theta"]]
        )
        with torch.inference_mode():
            ref = replay(scaled, EKFSLAM(motion, sensor, gate_prob=c["gate_prob"], backend="torch"))
        torch.testing.assert_close(got.poses, ref.poses, rtol=0, atol=1e-10)
        torch.testing.assert_close(got.pose_covs, ref.pose_covs, rtol=0, atol=1e-12)
        torch.testing.assert_close(got.dead_reckoning, ref.dead_reckoning, rtol=0, atol=1e-12)
        torch.testing.assert_close(got.final.mean, ref.final.mean, rtol=0, atol=1e-10)
        assert torch.equal(got.status, ref.status)
        torch.testing.assert_close(got.nis, ref.nis, equal_nan=True, rtol=0, atol=1e-9)
        gated += int((ref.status == 2).sum())
    assert gated > 0  # the gate_prob=0.9 filter rejects some readings: the per-filter gate is exercised


def test_score_candidates_groups_by_loading_settings() -> None:
    logs = {0.1: simulate_log(8, T=60), 0.2: simulate_log(9, T=60)}
    loads = []

    def load(i: int, delay: float, period: float):
        loads.append((i, delay, period))
        return logs[delay]

    cands = sample_candidates(4, seed=1)
    for c, d in zip(cands, (0.1, 0.2, 0.1, 0.2)):
        c["odometry_delay"], c["max_period"] = d, 0.1
    scores = score_candidates(cands, load, 1, chunk=1)
    assert sorted(set(loads)) == [(0, 0.1, 0.1), (0, 0.2, 0.1)] and scores.shape == (4, 1, 4)
    # two forked workers and other chunks: the same numbers
    np.testing.assert_array_equal(score_candidates(cands, load, 1, chunk=3, workers=2), scores)
    ekf, scale = batch_filter(cands[1:2])
    ref = replay_metrics(logs[0.2], replay_batch(logs[0.2], ekf, 1, control_scale=scale)[0])
    assert scores[1, 0, 0] == pytest.approx(ref["pose_rmse_m"], rel=1e-12)


def test_selection_rule() -> None:
    # (candidates, logs, (pose, landmark)): the objective is the worst log's max(pose, landmark)
    s = np.array(
        [
            [[0.2, 0.2], [0.2, 0.9], [0.2, 0.2]],
            [[0.3, 0.3], [0.3, 0.3], [0.3, 0.3]],
            [[0.3, 0.1], [0.3, 0.1], [0.1, 0.1]],  # ties candidate 1 on the worst log, better mean
            [[np.nan, 0.1], [0.1, 0.1], [0.1, 0.1]],  # NaN: infinitely bad
        ]
    )
    assert objective(s, [0, 1, 2]).tolist() == [0.9, 0.3, 0.3, np.inf]
    assert select(s, [0, 1, 2]) == 2 and select(s, [0, 2]) == 0 and select(s, [1, 2]) == 3
    assert select(s, [0, 1, 2], among=[0, 1]) == 1


def test_candidates_stay_in_the_space_and_round() -> None:
    cands = sample_candidates(200, seed=0)
    for name, (kind, spec) in SEARCH_SPACE.items():
        vals = [c[name] for c in cands]
        if kind == "choice":
            assert set(vals) == set(spec), name
        else:
            assert spec[0] <= min(vals) and max(vals) <= spec[1], name
    near = perturb(cands[0], 50, seed=1, factor=1.5, shift=0.03)
    for c in near:
        assert c["odometry_delay"] == cands[0]["odometry_delay"] and c["gate_prob"] == cands[0]["gate_prob"]
        r = c["sensor.sigma_range"] / cands[0]["sensor.sigma_range"]
        assert 1 / 1.5 <= r <= 1.5
        assert abs(c["odometry_scale_trans"] - cands[0]["odometry_scale_trans"]) <= 0.03
    r = round_candidate({**cands[0], "motion.sigma_trans": 0.012345, "odometry_scale_theta": 0.98765})
    assert r["motion.sigma_trans"] == 0.012 and r["odometry_scale_theta"] == 0.99


def test_leave_one_log_out_protocol() -> None:
    """Every fold chooses among the stage-1 winner on its training logs and that winner's own neighbours."""
    logs = [simulate_log(20, T=50), simulate_log(21, T=50), simulate_log(22, T=50)]
    res = leave_one_log_out(
        sample_candidates(6, seed=0), lambda i, d, p: logs[i], 3, neighbours=3, seed=5, chunk=4, workers=1
    )
    cands, scores, folds = res["candidates"], res["scores"], res["folds"]
    assert len(cands) == 6 + 4 * 3 and scores.shape == (18, 3, 4) and np.isfinite(scores).all()
    assert [f["held_out"] for f in folds] == [0, 1, 2, None]
    for f_no, f in enumerate(folds):
        train = [i for i in range(3) if i != f["held_out"]]
        assert f["stage1"] == select(scores[:6], train)
        own = [f["stage1"], *range(6 + 3 * f_no, 9 + 3 * f_no)]
        assert (
            f["choice"] in own
            and objective(scores[[f["choice"]]], train)[0] == objective(scores[own], train).min()
        )
        for n in own[1:]:  # neighbours of the fold's own stage-1 winner
            assert cands[n]["odometry_delay"] == cands[f["stage1"]]["odometry_delay"]
