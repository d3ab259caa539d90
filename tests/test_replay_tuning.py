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
from test_mrclam_sensor import CAMERA, readings_from_truth
from test_replay import REPO, simulate_log
from test_replay_options import biased_log

from torchslam import EKFSLAM, MotionModel, RangeBearingSensor
from torchslam.replay import HeadingBias, replay, replay_batch, replay_metrics
from torchslam.replay.tuning import (
    METRICS,
    OPTIONS,
    SEARCH_SPACE,
    batch_filter,
    leave_one_log_out,
    objective,
    perturb,
    rank_keys,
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
    for c in cands:  # the options off: this test is about the noise values
        c["heading_bias"], c["init_noise_scale"] = False, 1.0
    ekf, kw = batch_filter(cands)
    with torch.inference_mode():
        batch = replay_batch(log, ekf, 3, **kw)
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


def _one_replay(log, c: dict):
    """What train/replay.py computes for candidate ``c`` alone: plain models, the options as given."""
    motion = MotionModel(
        *(c[f"motion.{k}"] for k in ("sigma_trans", "sigma_theta", "floor_trans", "floor_theta"))
    )
    sensor = RangeBearingSensor(c["sensor.sigma_range"], c["sensor.sigma_bearing"])
    bias = HeadingBias(c["heading_bias.initial_std"], c["heading_bias.walk"]) if c["heading_bias"] else None
    error, retraction = c.get("error", "additive"), c.get("retraction", "additive")
    ekf = EKFSLAM(
        motion, sensor, gate_prob=c["gate_prob"], backend="torch", error=error, retraction=retraction
    )
    return replay(log, ekf, heading_bias=bias, init_noise_scale=c["init_noise_scale"])


def _assert_scored_as_alone(log, cands: list[dict], metrics: tuple[str, ...]) -> np.ndarray:
    """score_candidates on one log gives each candidate's ``metrics`` as its own replay does (to 1e-12);
    returns the scores."""
    scores = score_candidates(cands, lambda i, period: log, 1)
    for n, c in enumerate(cands):
        with torch.inference_mode():
            ref = replay_metrics(log, _one_replay(log, c))
        for key in metrics:
            assert scores[n, 0, METRICS.index(key)] == pytest.approx(ref[key], rel=1e-12, abs=1e-12), key
    return scores


@pytest.mark.parametrize("scales", [(1.0, 1.0, 1.0, 1.0), (1.5, 3.0, 1.2, 2.0)])
def test_batched_options_equal_one_replay_each(scales: tuple[float, ...]) -> None:
    """Amendment 3: each filter of a batch has its own heading bias (on with its own prior and walk, or
    off) and its own init_noise_scale, and computes what replay() computes with them alone; an "off"
    filter beside "on" ones (zero prior, zero walk in the shared extra slot) is the replay without the
    bias, to rounding."""
    log = biased_log(3, bias=0.004, T=300)
    cands = sample_candidates(4, seed=2)
    for c, on, std, walk, s in zip(cands, (True, False, True, False), (0.003, 1.0, 0.0005, 1.0),
                                   (1e-4, 1.0, 0.0, 1.0), scales):  # fmt: skip
        c.update({"heading_bias": on, "heading_bias.initial_std": std, "heading_bias.walk": walk})
        c["init_noise_scale"], c["gate_prob"] = s, 0.999
    ekf, kw = batch_filter(cands)
    with torch.inference_mode():
        batch = replay_batch(log, ekf, 4, **kw)
        refs = [_one_replay(log, c) for c in cands]
    for c, got, ref in zip(cands, batch, refs):
        torch.testing.assert_close(got.poses, ref.poses, rtol=0, atol=1e-12)
        torch.testing.assert_close(got.pose_covs, ref.pose_covs, rtol=0, atol=1e-12)
        torch.testing.assert_close(got.final.mean, ref.final.mean, rtol=0, atol=1e-12)
        torch.testing.assert_close(got.final.cov, ref.final.cov, rtol=0, atol=1e-12)
        torch.testing.assert_close(got.nis, ref.nis, equal_nan=True, rtol=0, atol=1e-10)
        assert torch.equal(got.status, ref.status)
        if c["heading_bias"]:
            torch.testing.assert_close(got.heading_bias, ref.heading_bias, rtol=0, atol=1e-12)
        else:
            assert got.heading_bias is None and ref.heading_bias is None
    # the options matter on this log: the four filters differ
    assert len({round(float(r.poses[-1, 2]), 6) for r in refs}) == 4


def test_batches_are_grouped_by_update_order() -> None:
    """init_noise_scale 1 and != 1 take different update orders (torchslam.replay): replay_batch refuses
    a batch that mixes them, and score_candidates replays them in separate batches."""
    log = biased_log(4, bias=0.0, T=80)
    cands = sample_candidates(3, seed=4)
    cands[0]["init_noise_scale"], cands[1]["init_noise_scale"] = 1.0, 2.0
    ekf, kw = batch_filter(cands)
    with pytest.raises(ValueError, match="init_noise_scale: a batch's scales must be all 1 or none 1"):
        replay_batch(log, ekf, 3, **kw)
    _assert_scored_as_alone(log, cands, ("pose_rmse_m", "landmark_rmse_m"))


def test_batches_are_grouped_by_filter_error() -> None:
    """Amendment 4: a batch shares the filter's error (and retraction); candidates of each are scored as
    each alone."""
    log = biased_log(5, bias=0.005, T=120)
    cands = sample_candidates(5, seed=6)
    for c, e in zip(cands, ("invariant", "additive", "invariant", "additive", "invariant")):
        c["error"] = e
    cands[4]["retraction"] = "exponential"
    with pytest.raises(ValueError, match=r"error: a batch's candidates must share the filter's error"):
        batch_filter(cands)
    scores = _assert_scored_as_alone(log, cands, ("pose_rmse_m", "pose_nees_mean"))
    with torch.inference_mode():  # the error matters: the same settings, the other error
        other = replay_metrics(log, _one_replay(log, {**cands[0], "error": "additive"}))
    assert other["pose_nees_mean"] != pytest.approx(scores[0, 0, 2], rel=1e-6)
    with torch.inference_mode():  # and so does the retraction
        other = replay_metrics(log, _one_replay(log, {**cands[4], "retraction": "additive"}))
    assert other["pose_rmse_m"] != pytest.approx(scores[4, 0, 0], rel=1e-9)


def _result(choices: list[list[list[float]]], tag: str) -> dict:
    """A results.json of train/replay_lolo.py on two logs: per fold (held out 0, 1, all) the choice's
    scores ``(logs, 4)``."""
    logs = [{"path": "/d6", "robot": "Robot1"}, {"path": "/d7", "robot": "Robot1"}]
    folds = [
        {"held_out": h, "candidate": {"error": tag, "n": f}, "scores": [[*s, 3.0, 0.1] for s in sc]}
        for f, (h, sc) in enumerate(zip((0, 1, None), choices))
    ]
    from torchslam.replay.lolo import DEFAULTS_KEYS

    return {
        "logs": logs,
        "metrics": ["a"],
        "folds": folds,
        "num_candidates": 10,
        **{k: tag for k in DEFAULTS_KEYS},
        "defaults_config": {"dataset.error": tag},
    }


def test_merge_takes_each_fold_from_the_run_that_did_best_on_its_training_logs() -> None:
    from torchslam.replay.lolo import merge_runs

    a = _result([[[0.9, 0.1], [0.3, 0.3]], [[0.2, 0.2], [0.1, 0.1]], [[0.4, 0.2], [0.3, 0.3]]], "additive")
    b = _result([[[0.1, 0.1], [0.4, 0.2]], [[0.3, 0.3], [0.9, 0.9]], [[0.3, 0.3], [0.3, 0.3]]], "invariant")
    m = merge_runs([a, b], ["a.json", "b.json"])
    # fold 0 trains on log 1: a 0.3 < b 0.4 (b's better held-out score does not count); fold 1 on log 0:
    # b 0.3 > a 0.2; fold "all" (both logs): worst log a 0.4, b 0.3
    assert [f["source"] for f in m["folds"]] == ["a.json", "a.json", "b.json"]
    assert m["defaults"] == "invariant" and m["check_scores"] == "invariant" and m["num_candidates"] == 20
    # a run before amendment 8 read the logged ranges: its overrides say so whatever conf/ says
    assert m["defaults_config"] == {
        "dataset.range_offset": 0.0,
        "dataset.range_bearing_sq": 0.0,
        "dataset.error": "invariant",
    }
    tie = _result([[[0.1, 0.1], [0.3, 0.3]], [[0.2, 0.1], [0.2, 0.2]], [[0.4, 0.1], [0.2, 0.2]]], "tie")
    assert merge_runs([a, tie], ["a", "t"])["folds"][0]["source"] == "a"  # a tie: the earlier run
    assert merge_runs([a, tie], ["a", "t"])["folds"][2]["source"] == "t"  # same worst log 0.4, better mean
    other = {**b, "logs": [*b["logs"][:1], {"path": "/d8", "robot": "Robot1"}]}
    with pytest.raises(ValueError, match="merge: b.json was run on other logs than a.json"):
        merge_runs([a, other], ["a.json", "b.json"])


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
    # two forked workers and other chunks: the same numbers to float64 round-off. Not bitwise: a batched
    # kernel (MKL's) may sum in another order for another batch size or thread count, by CPU (on AMD EPYC
    # 4 of 16 scores differ, by at most 1.4e-14 relative); 1e-12 relative leaves 70x that margin, far
    # below any difference the selection rule could act on (the scores differ by 1e-3 and more)
    np.testing.assert_allclose(
        score_candidates(cands, load, 1, chunk=3, workers=2), scores, rtol=1e-12, atol=0
    )
    ekf, kw = batch_filter(cands[1:2])
    ref = replay_metrics(logs[0.2], replay_batch(logs[0.2], ekf, 1, **kw)[0])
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


def test_targets_rule() -> None:
    """Amendment 5: fewest logs at or above the 0.3 m target, then the median, the worst, the mean."""
    s = np.array(
        [
            [[0.1, 0.1], [0.1, 0.1], [0.9, 0.9]],  # one miss, median 0.1, worst 0.9
            [[0.31, 0.2], [0.31, 0.2], [0.31, 0.2]],  # three misses though the worst log is best
            [[0.28, 0.1], [0.2, 0.29], [0.5, 0.1]],  # one miss, median 0.28
            [[0.1, 0.1], [0.1, 0.1], [0.4, 0.1]],  # one miss, median 0.1, worst 0.4: best
        ]
    )
    assert select(s, [0, 1, 2], rule="targets") == 3 and select(s, [0, 1, 2]) == 1
    assert select(s, [0, 1, 2], among=[0, 2], rule="targets") == 0  # the median decides
    keys = rank_keys(s, [0, 1, 2], "targets")
    assert keys[0].tolist() == [1, 3, 1, 1] and keys[1].tolist() == [0.1, 0.31, 0.29, 0.1]
    with pytest.raises(ValueError, match="rule: must be one of 'worst', 'targets', got 'best'"):
        rank_keys(s, [0], "best")


def test_stage1_scores_are_reused_and_checked() -> None:
    """Stored stage-1 scores give the protocol's choices without replaying stage 1; stored scores that
    are not what the replays give are refused."""
    logs = [simulate_log(30, T=40), simulate_log(31, T=40)]
    loader = lambda train: lambda i, period: logs[i]  # noqa: E731
    stage1 = sample_candidates(5, seed=2)
    kw = dict(neighbours=2, seed=3, chunk=8, workers=1, rule="targets")
    fresh = leave_one_log_out(stage1, loader, 2, **kw)
    stored = [f["scores"][:5] for f in fresh["folds"]]
    again = leave_one_log_out(stage1, loader, 2, stage1_scores=stored, **kw)
    for a, b in zip(fresh["folds"], again["folds"]):
        assert (a["stage1"], a["choice"]) == (b["stage1"], b["choice"])
        np.testing.assert_array_equal(a["scores"], b["scores"])
    bad = [x.copy() for x in stored]
    bad[0][fresh["folds"][0]["stage1"], 0, 0] += 0.05
    with pytest.raises(ValueError, match=r"stage1_scores\[0\]: candidate \d+ replays to"):
        leave_one_log_out(stage1, loader, 2, stage1_scores=bad, **kw)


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
        for key in ("max_period", "gate_prob", "heading_bias"):  # the choices are kept
            assert c[key] == cands[0][key], key
        for key in ("sensor.sigma_range", "heading_bias.walk", "init_noise_scale"):
            assert 1 / 1.5 <= c[key] / cands[0][key] <= 1.5, key
    r = round_candidate(
        {
            **cands[0],
            "motion.sigma_trans": 0.012345,
            "sensor.sigma_bearing": 0.098765,
            "init_noise_scale": 1.96,
        }
    )
    assert (
        r["motion.sigma_trans"] == 0.012
        and r["sensor.sigma_bearing"] == 0.099
        and r["init_noise_scale"] == 2.0
    )


def test_the_options_leave_the_other_draws_as_they_were() -> None:
    """Amendment 3: the new settings come from a generator of their own, so the other settings of stage 1
    (seed 0) are run 4's, e.g. candidate 0's (the values drawn before the options existed)."""
    c0 = sample_candidates(128, seed=0)[0]
    assert c0["motion.sigma_trans"] == 0.12083111989782845 and c0["sensor.sigma_range"] == 0.5715562525909231
    assert c0["gate_prob"] == 0.999
    mixed = sample_candidates(200, seed=0)
    assert {c["heading_bias"] for c in mixed} == {False, True}
    assert all(set(c) == set(SEARCH_SPACE) for c in mixed) and set(OPTIONS) <= set(SEARCH_SPACE)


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


def test_train_replay_lolo_end_to_end(tmp_path: Path, compose_config, run_script, capsys) -> None:
    """train/replay_lolo.py on two tiny synthetic MRCLAM logs: every fold fits its odometry model on its
    training log, and the files and tables come out. The first run is the script's subprocess run; merge,
    reuse and the refused reuse run in-process."""
    for n in (0, 1):
        write_robot(tmp_path / f"d{n}", seed=n, duration=30.0)
        files = write_mrclam(tmp_path / f"m{n}", duration=30.0)
        for name in ("Robot1_Odometry.dat", "Robot1_Groundtruth.dat"):  # the moving robot, same landmarks
            files[name].write_text((tmp_path / f"d{n}" / name).read_text())
        readings_from_truth(tmp_path / f"m{n}")  # read by a camera with a range distortion
    logs = ",".join(f"{{path:{tmp_path / f'm{n}'},robot:Robot1}}" for n in (0, 1))
    out = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, str(REPO / "train" / "replay_lolo.py"), f"logs=[{logs}]", "stage1=2", "neighbours=1",
         "check=1", "workers=1", "error=invariant", "retraction=exponential", "fit_range=true",
         f"hydra.run.dir={out}"],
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
    for f in res["folds"]:  # fit_range: each fold's range distortion fitted on its training logs too
        assert f["range_model"]["range_offset"] == pytest.approx(CAMERA["offset"], abs=0.01)
        assert f["range_model"]["range_bearing_sq"] == pytest.approx(CAMERA["bearing_sq"], abs=0.05)
    assert res["folds"][0]["range_model"] != res["folds"][1]["range_model"]
    assert res["defaults_odometry"]["odometry_delay"] == pytest.approx(
        res["folds"][-1]["odometry"]["odometry_delay"]
    )
    md = (out / "lolo.md").read_text()
    assert "| `odometry_turn_slowdown [m/rad]` |" in md and "The defaults on every log:" in md
    assert "| `heading_bias` |" in md and "| `init_noise_scale` |" in md
    assert np.load(out / "scores.npz")["scores"].shape == (3, 3, 2, 4)  # folds, candidates, logs, metrics
    # the defaults as train/replay.py overrides: they compose with conf/replay.yaml and mean the defaults
    overrides = md.strip().splitlines()[-1].split()
    cfg = compose_config("replay", overrides)
    d, top = res["defaults"], res["defaults_config"]
    assert cfg.dataset.motion.sigma_trans == d["motion.sigma_trans"] and cfg.gate_prob == d["gate_prob"]
    assert cfg.dataset.init_noise_scale == pytest.approx(d["init_noise_scale"], rel=1e-5)
    on = top["dataset.heading_bias.initial_std"] is not None
    assert (cfg.dataset.heading_bias.initial_std is not None) == d["heading_bias"] == on
    assert list(cfg.dataset.odometry_scale) == res["defaults_odometry"]["odometry_scale"]
    assert cfg.dataset.range_bearing_sq == res["defaults_range_model"]["range_bearing_sq"]
    assert "| `range_bearing_sq [1/rad^2]` |" in md
    assert cfg.dataset.error == "invariant" and "| `error` | invariant | invariant | invariant |" in md
    assert cfg.dataset.retraction == "exponential" and "| `retraction` | exponential | exponential |" in md
    # merge: a run merged with itself is that run (every tie goes to the first), without replaying
    merged = tmp_path / "merged"
    status = run_script(
        "train/replay_lolo.py", [f"merge=[{out}/results.json,{out}/results.json]", f"hydra.run.dir={merged}"]
    )
    assert status == 0, capsys.readouterr().err[-2000:]
    assert (merged / "lolo.md").read_text() == md and not (merged / "scores.npz").exists()
    assert json.loads((merged / "results.json").read_text())["merged_from"] == [str(out / "results.json")] * 2
    # reuse: stage 1 of the finished run (its two candidates, scores not replayed), the targets rule
    again = tmp_path / "again"
    status = run_script("train/replay_lolo.py", [f"logs=[{logs}]", "neighbours=1", "check=1", "workers=1",
                        "rule=targets", "fit_range=true", f"reuse=[{out}]", f"hydra.run.dir={again}"])  # fmt: skip
    assert status == 0, capsys.readouterr().err[-2000:]
    res2 = json.loads((again / "results.json").read_text())
    assert res2["rule"] == "targets" and res2["reused"] == [str(out)]
    assert "| training logs >= 0.3 m | median on the training logs [m] |" in (again / "lolo.md").read_text()
    assert np.load(again / "scores.npz")["scores"].shape == (3, 3, 2, 4)  # 2 reused + 1 neighbour
    # ... not from a run whose fold fitted another range model (its scores are of other readings) ...
    import shutil

    tampered = tmp_path / "tampered"
    shutil.copytree(out, tampered)
    res_t = json.loads((tampered / "results.json").read_text())
    res_t["folds"][0]["range_model"]["range_offset"] += 0.01
    (tampered / "results.json").write_text(json.dumps(res_t))
    capsys.readouterr()
    status = run_script("train/replay_lolo.py", [f"logs=[{logs}]", "neighbours=1", "check=1", "workers=1",
                        "fit_range=true", f"reuse=[{tampered}]", f"hydra.run.dir={tmp_path / 'refused'}"])  # fmt: skip
    assert status == 2
    assert capsys.readouterr().err.strip().splitlines()[-1] == (
        f"error: reuse: {tampered} fitted another odometry or range model on logs [1]"
    )
    # ... and not into a run that reads the logged ranges
    from torchslam.replay.lolo import reused_stage1

    paths = [(str(tmp_path / f"m{n}"), "Robot1") for n in (0, 1)]
    with pytest.raises(
        ValueError, match=r"^reuse: .* was run with fit_range=True, this run has fit_range=False"
    ):
        reused_stage1([str(out)], paths, fit_range=False)
