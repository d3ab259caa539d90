"""The leave-one-log-out machinery: batched candidates equal one replay each; the selection rule."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from test_datasets import write_mrclam
from test_mrclam_odometry import write_robot
from test_replay import REPO, simulate_log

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
    cands[0]["gate_prob"], cands[1]["gate_prob"], cands[2]["gate_prob"] = 0.5, 0.999, None
    for c, (s_v, s_w) in zip(cands[:2], ((0.9, 1.05), (1.02, 0.93))):  # the third: no scale keys (1, 1)
        c["odometry_scale_trans"], c["odometry_scale_theta"] = s_v, s_w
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
            log, controls=log.controls * [c.get("odometry_scale_trans", 1), c.get("odometry_scale_theta", 1)]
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
    assert gated > 0  # the gate_prob=0.5 filter rejects some readings: the per-filter gate is exercised


def test_score_candidates_groups_by_loading_settings() -> None:
    logs = {0.1: simulate_log(8, T=60), 0.2: simulate_log(9, T=60)}
    loads = []

    def load(i: int, period: float):
        loads.append((i, period))
        return logs[period]

    cands = sample_candidates(4, seed=1)
    for c, d in zip(cands, (0.1, 0.2, 0.1, 0.2)):
        c["max_period"] = d
    scores = score_candidates(cands, load, 1, chunk=1)
    assert sorted(set(loads)) == [(0, 0.1), (0, 0.2)] and scores.shape == (4, 1, 4)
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
        assert c["max_period"] == cands[0]["max_period"] and c["gate_prob"] == cands[0]["gate_prob"]
        r = c["sensor.sigma_range"] / cands[0]["sensor.sigma_range"]
        assert 1 / 1.5 <= r <= 1.5
    r = round_candidate({**cands[0], "motion.sigma_trans": 0.012345, "sensor.sigma_bearing": 0.098765})
    assert r["motion.sigma_trans"] == 0.012 and r["sensor.sigma_bearing"] == 0.099


def test_leave_one_log_out_protocol() -> None:
    """Every fold loads the logs with what it fitted on its own training logs, and chooses among the
    stage-1 winner on them and that winner's own neighbours."""
    logs = [simulate_log(20, T=50), simulate_log(21, T=50), simulate_log(22, T=50)]
    fitted_on = []

    def loader(train: tuple[int, ...]):
        fitted_on.append(train)
        return lambda i, period: logs[i]

    stage1 = sample_candidates(6, seed=0)
    res = leave_one_log_out(stage1, loader, 3, neighbours=3, seed=5, chunk=4, workers=1)
    folds = res["folds"]
    assert fitted_on == [(1, 2), (0, 2), (0, 1), (0, 1, 2)]
    assert [f["held_out"] for f in folds] == [0, 1, 2, None]
    for f in folds:
        train, scores, cands = f["train"], f["scores"], f["candidates"]
        assert train == [i for i in range(3) if i != f["held_out"]]
        assert len(cands) == 9 and scores.shape == (9, 3, 4) and np.isfinite(scores).all()
        assert cands[:6] == stage1 and f["stage1"] == select(scores[:6], train)
        own = [f["stage1"], 6, 7, 8]
        assert f["choice"] in own
        assert objective(scores[[f["choice"]]], train)[0] == objective(scores[own], train).min()
        for n in own[1:]:  # neighbours of the fold's own stage-1 winner
            assert cands[n]["max_period"] == cands[f["stage1"]]["max_period"]


@pytest.mark.slow  # ~30 s: six odometry fits and a dozen replays in a subprocess
def test_train_replay_lolo_end_to_end(tmp_path: Path) -> None:
    """train/replay_lolo.py on two tiny synthetic MRCLAM logs: every fold fits its odometry model on its
    training log, and the files and tables come out."""
    for n in (0, 1):
        write_robot(tmp_path / f"d{n}", seed=n, duration=30.0)
        files = write_mrclam(tmp_path / f"m{n}", duration=30.0)
        for name in ("Robot1_Odometry.dat", "Robot1_Groundtruth.dat"):  # the moving robot, same landmarks
            files[name].write_text((tmp_path / f"d{n}" / name).read_text())
    logs = ",".join(f"{{path:{tmp_path / f'm{n}'},robot:Robot1}}" for n in (0, 1))
    out = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, str(REPO / "train" / "replay_lolo.py"), f"logs=[{logs}]", "stage1=2", "neighbours=1",
         "check=1", "workers=1", f"hydra.run.dir={out}"],
        cwd=REPO, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    res = json.loads((out / "results.json").read_text())
    assert [f["held_out"] for f in res["folds"]] == [0, 1, None]
    for f in res["folds"]:
        assert set(f["odometry"]) == {
            "odometry_delay",
            "odometry_scale",
            "odometry_turn_slowdown",
            "odometry_drift",
        }
    assert res["folds"][0]["odometry"] != res["folds"][1]["odometry"]  # fitted on different logs
    assert res["defaults_odometry"]["odometry_delay"] == pytest.approx(
        res["folds"][-1]["odometry"]["odometry_delay"]
    )
    md = (out / "lolo.md").read_text()
    assert "| `odometry_turn_slowdown [m/rad]` |" in md and "The defaults on every log:" in md
    assert np.load(out / "scores.npz")["scores"].shape == (3, 3, 2, 4)  # folds, candidates, logs, metrics
