"""Replay runner, metrics, configs and the ``train/replay.py`` entry point (seeded; tolerances explicit)."""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf

from tests.simlog import record_log
from torchslam import EKFSLAM, MotionModel, RangeBearingSensor, initial_belief
from torchslam.config.replay import register
from torchslam.datasets import SlamLog, save_npz_log
from torchslam.datasets.tum import read_tum
from torchslam.replay import FUSED, GATED, INITIALIZED, replay, replay_metrics, trajectory_metrics

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
DATASET6 = SHARED / "data" / "mrclam" / "dataset6"
F64 = torch.float64

# the noise of the simulated robot (and of the filter that replays it)
SIM_MOTION = dict(sigma_trans=0.1, sigma_theta=0.1, floor_trans=0.005, floor_theta=0.01)
SIM_SENSOR = dict(sigma_range=0.05, sigma_bearing=0.01)


def simulate_log(seed: int, *, T: int = 400, L: int = 16, max_range: float = 5.0) -> SlamLog:
    """A robot driving loops among random landmarks, simulated with the package's own noisy models."""
    g = torch.Generator().manual_seed(seed)
    motion, sensor = MotionModel(**SIM_MOTION), RangeBearingSensor(**SIM_SENSOR, max_range=max_range)
    landmarks = (torch.rand(1, L, 2, generator=g, dtype=F64) - 0.5) * 14.0  # [m] in a 14 m square
    k = torch.arange(T, dtype=F64)
    controls = torch.stack(
        (torch.full((T,), 0.1, dtype=F64), 0.02 + 0.03 * torch.sin(2 * math.pi * k / 150)), -1
    )
    pose = torch.tensor([[0.0, -5.0, 0.0]], dtype=F64)  # on a 5 m circle around the square centre
    ids = np.arange(100, 100 + L)
    return record_log(
        motion,
        sensor,
        landmarks,
        controls,
        pose,
        g,
        dt=0.1,
        initial_cov=1e-4,
        landmark_ids=ids,
        source=f"<simulated seed {seed}>",
    )


def sim_ekf(gate_prob: float | None = None) -> EKFSLAM:
    return EKFSLAM(MotionModel(**SIM_MOTION), RangeBearingSensor(**SIM_SENSOR), gate_prob=gate_prob)


# --------------------------------------------------------------------------------------------------
# the runner


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_simulated_log_replays_with_small_error(seed: int) -> None:
    log = simulate_log(seed)
    with torch.inference_mode():
        result = replay(log, sim_ekf())
    m = replay_metrics(log, result)
    assert m["landmarks_seen"] >= 10 and m["measurements_initialized"] == m["landmarks_seen"]
    assert m["measurements_fused"] + m["measurements_initialized"] == m["measurements"]
    assert m["pose_rmse_m"] < 0.1 and m["landmark_rmse_m"] < 0.1 and m["heading_rmse_rad"] < 0.05, m
    # the filter beats dead reckoning by a wide margin and is roughly consistent (3 dof pose NEES, NIS 2 dof)
    assert m["dead_reckoning_pose_rmse_m"] > 8 * m["pose_rmse_m"], m
    # evenly spaced steps: the time-weighted RMSE is the trapezoidal version of the same number
    assert m["pose_rmse_time_weighted_m"] == pytest.approx(m["pose_rmse_m"], rel=0.05)
    assert 0.5 < m["pose_nees_mean"] < 5.0 and 1.7 < m["mean_nis"] < 2.3, m
    assert result.poses.shape == (log.num_steps + 1, 3) and result.pose_covs.shape == (
        log.num_steps + 1,
        3,
        3,
    )
    assert result.final.mean.shape == (1, 3 + 2 * log.num_landmarks)
    assert torch.all(result.pose_cov_trace > 0)


def _small_log(**truth) -> SlamLog:
    """Two steps; readings at step 0, two of landmark 0 at step 1 (one round each), one at step 2."""
    return SlamLog(
        initial_pose=np.array([0.0, 0.0, 0.1]),
        initial_cov=np.diag([1e-3, 1e-3, 1e-3]),
        controls=np.array([[0.2, 0.05], [0.3, -0.1]]),
        meas_step=np.array([0, 1, 1, 1, 2]),
        meas_landmark=np.array([1, 0, 1, 0, 0]),
        meas_range=np.array([2.0, 3.0, 1.9, 3.05, 2.8]),
        meas_bearing=np.array([0.5, -0.2, 0.4, -0.22, -0.25]),
        landmark_ids=np.array([3, 8]),
        **truth,
    )


def test_replay_order_of_operations_matches_manual_filter() -> None:
    log = _small_log()
    ekf = sim_ekf()
    result = replay(log, ekf)
    # by hand: update(step 0) -> predict -> update(round 0: lm 0 and lm 1) -> update(round 1: lm 0) -> ...
    bel = initial_belief(torch.tensor([[0.0, 0.0, 0.1]], dtype=F64), torch.eye(3, dtype=F64) * 1e-3, 2)

    def upd(bel, readings):
        z = torch.zeros(1, 2, 2, dtype=F64)
        vis = torch.zeros(1, 2, dtype=torch.bool)
        for j, r, b in readings:
            z[0, j] = torch.tensor([r, b], dtype=F64)
            vis[0, j] = True
        return ekf.update(bel, z, vis)[0]

    bel = upd(bel, [(1, 2.0, 0.5)])
    bel = ekf.predict(bel, torch.tensor([[0.2, 0.05]], dtype=F64))
    bel = upd(bel, [(0, 3.0, -0.2), (1, 1.9, 0.4)])
    bel = upd(bel, [(0, 3.05, -0.22)])
    pose1 = bel.mean[0, :3].clone()
    bel = ekf.predict(bel, torch.tensor([[0.3, -0.1]], dtype=F64))
    bel = upd(bel, [(0, 2.8, -0.25)])
    torch.testing.assert_close(result.poses[1], pose1, rtol=0, atol=0)
    torch.testing.assert_close(result.final.mean, bel.mean, rtol=0, atol=0)
    torch.testing.assert_close(result.final.cov, bel.cov, rtol=0, atol=0)
    assert result.status.tolist() == [INITIALIZED, INITIALIZED, FUSED, FUSED, FUSED]
    assert math.isnan(result.nis[0]) and math.isnan(result.nis[1]) and torch.all(result.nis[2:] > 0)
    # dead reckoning: the noise-free motion model from the initial pose
    dead = torch.tensor([[0.0, 0.0, 0.1]], dtype=F64)
    for u in log.controls:
        dead = ekf.motion(dead, torch.as_tensor(u)[None])
    torch.testing.assert_close(result.dead_reckoning[-1], dead[0])
    torch.testing.assert_close(result.dead_reckoning[0], torch.tensor([0.0, 0.0, 0.1], dtype=F64))


def test_gating_rejects_an_outlier() -> None:
    log = simulate_log(3, T=150)
    bad = log.meas_range.copy()
    i = int(np.flatnonzero(log.meas_step > 100)[0])  # a landmark seen before
    bad[i] += 2.0  # [m]
    log_bad = dataclasses.replace(log, meas_range=bad)
    with torch.inference_mode():
        gated = replay(log_bad, sim_ekf(gate_prob=0.999))
        plain = replay(log_bad, sim_ekf())
    assert gated.status[i] == GATED and math.isnan(gated.nis[i])
    assert plain.status[i] == FUSED and plain.nis[i] > 100
    m_gated, m_plain = replay_metrics(log_bad, gated), replay_metrics(log_bad, plain)
    assert m_gated["measurements_gated"] >= 1 and m_plain["measurements_gated"] == 0
    assert m_gated["pose_rmse_m"] < m_plain["pose_rmse_m"]


def test_metrics_without_truth_and_by_hand() -> None:
    result = replay(_small_log(), sim_ekf())
    m = replay_metrics(_small_log(), result)
    assert "pose_rmse_m" not in m and "landmark_rmse_m" not in m and m["landmarks_seen"] == 2
    json.dumps(m)  # serialisable
    # truth equal to the estimate except one landmark off by (0.3, 0.4): RMSE over 2 landmarks = 0.5/sqrt(2)
    est = result.final.landmarks[0].numpy()
    truth = est + np.array([[0.3, 0.4], [0.0, 0.0]])
    poses = result.poses.numpy().copy()
    poses[:, 0] += 0.1  # [m]
    poses[1] = np.nan  # no truth at step 1
    m = replay_metrics(_small_log(true_poses=poses, true_landmarks=truth), result)
    assert m["landmark_rmse_m"] == pytest.approx(0.5 / math.sqrt(2)) and m[
        "landmark_max_error_m"
    ] == pytest.approx(0.5)
    assert m["landmark_errors_m"] == {"3": pytest.approx(0.5), "8": pytest.approx(0.0, abs=1e-12)}
    assert m["pose_rmse_m"] == pytest.approx(0.1) and m["heading_rmse_rad"] == pytest.approx(0.0, abs=1e-12)
    assert "pose_rmse_time_weighted_m" not in m  # no step_times
    assert m["pose_truth_steps"] == 2


def test_replay_float32_runs() -> None:
    log = simulate_log(4, T=100)
    m64 = replay_metrics(log, replay(log, sim_ekf()))
    m32 = replay_metrics(log, replay(log, sim_ekf(), dtype=torch.float32))
    assert m32["pose_rmse_m"] == pytest.approx(m64["pose_rmse_m"], abs=5e-3)


# --------------------------------------------------------------------------------------------------
# configs


@pytest.fixture()
def conf():
    register()
    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        yield compose


def test_configs_compose(conf) -> None:
    cfg = conf("replay")
    assert cfg.dataset.name == "mrclam" and cfg.dataset.path == "../shared/data/mrclam/dataset6"
    assert cfg.gate_prob == 0.999 and cfg.dtype == "float64"  # the leave-one-log-out choice (run 6)
    assert cfg.dataset.heading_bias.initial_std == 0.01 and cfg.dataset.init_noise_scale == 2.2
    assert cfg.dataset.error == "invariant"
    MotionModel(**OmegaConf.to_container(cfg.dataset.motion))
    RangeBearingSensor(**OmegaConf.to_container(cfg.dataset.sensor))
    cfg = conf("replay", overrides=["dataset=npz", "dataset.path=x.npz", "gate_prob=null"])
    assert cfg.dataset.name == "npz" and cfg.gate_prob is None
    assert cfg.dataset.heading_bias.initial_std is None and cfg.dataset.init_noise_scale == 1.0  # off
    assert cfg.dataset.error == "additive"  # the schema's default
    with pytest.raises(ConfigCompositionException):
        conf("replay", overrides=["dataset.robott=Robot2"])  # typo: no such key
    with pytest.raises(ConfigCompositionException):
        conf("replay", overrides=["dataset.max_period=fast"])  # wrong type


# --------------------------------------------------------------------------------------------------
# the entry point, end to end


def run_subprocess(*overrides: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    """``train/replay.py`` as a user runs it (the npz smoke below; the other runs go in-process)."""
    env = {**os.environ, "PYTHONHASHSEED": "0"}
    env.pop("HYDRA_FULL_ERROR", None)
    return subprocess.run(
        [sys.executable, str(REPO / "train" / "replay.py"), *overrides],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def test_train_replay_npz_end_to_end(tmp_path: Path) -> None:
    log = simulate_log(5, T=200)
    save_npz_log(log, tmp_path / "sim.npz")
    out = tmp_path / "run"
    noise = [f"dataset.motion.{k}={v}" for k, v in SIM_MOTION.items()]
    noise += [f"dataset.sensor.{k}={v}" for k, v in SIM_SENSOR.items()]
    rule = ["gate_prob=0.999", "dataset.recovery.gated_run=10"]  # the lost-lock rule on: never fires here
    proc = run_subprocess(
        "dataset=npz", f"dataset.path={tmp_path / 'sim.npz'}", f"hydra.run.dir={out}", *noise, *rule
    )
    assert proc.returncode == 0, proc.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["recovery_triggers"] == 0 and m["recovery"]["gated_run"] == 10
    assert "lost_lock=0, recoveries=0" in proc.stdout and "WARNING" not in proc.stdout, proc.stdout
    for key in (
        "pose_rmse_m",
        "landmark_rmse_m",
        "dead_reckoning_pose_rmse_m",
        "landmarks_seen",
        "heading_rmse_rad",
    ):
        assert key in m, key
    assert m["pose_rmse_m"] < 0.15 and m["dead_reckoning_pose_rmse_m"] > m["pose_rmse_m"]
    assert m["noise"]["motion"] == SIM_MOTION and m["noise"]["sensor"] == SIM_SENSOR
    assert m["steps"] == 200 and m["wall_time_s"] > 0
    # the script's numbers are the library's
    with torch.inference_mode():
        ref = replay_metrics(log, replay(log, sim_ekf(gate_prob=0.999)))
    assert m["pose_rmse_m"] == pytest.approx(ref["pose_rmse_m"], rel=1e-9)
    est = np.load(out / "estimate.npz")
    L = log.num_landmarks
    assert est["final_mean"].shape == (3 + 2 * L,) and est["final_cov"].shape == (3 + 2 * L, 3 + 2 * L)
    assert est["landmark_ids"].tolist() == log.landmark_ids.tolist()
    assert (out / "replay.png").stat().st_size > 10_000
    assert (out / ".hydra" / "config.yaml").is_file()
    # the TUM trajectories: the estimate, the truth and dead reckoning, at the log's times
    for name, key in (
        ("estimate", "poses"),
        ("groundtruth", "true_poses"),
        ("dead_reckoning", "dead_reckoning"),
    ):
        t, poses = read_tum(out / f"{name}.txt")
        np.testing.assert_allclose(t, est["step_times"], atol=1e-6)
        np.testing.assert_allclose(poses[:, :2], est[key][:, :2], atol=1e-8)
        np.testing.assert_allclose(np.cos(poses[:, 2] - est[key][:, 2]), 1.0, atol=1e-12)
    assert m["estimator"] == "ekf"


def test_train_replay_gtsam_end_to_end(tmp_path: Path, run_script, capsys) -> None:
    """estimator=gtsam: the smoother's metrics and trajectory, the filter's under "ekf" (in-process)."""
    pytest.importorskip("gtsam", reason="the gtsam extra is not installed (pip install -e '.[gtsam]')")
    log = simulate_log(5, T=200)
    save_npz_log(log, tmp_path / "sim.npz")
    out = tmp_path / "run"
    noise = [f"dataset.motion.{k}={v}" for k, v in SIM_MOTION.items()]
    noise += [f"dataset.sensor.{k}={v}" for k, v in SIM_SENSOR.items()]
    args = ["dataset=npz", f"dataset.path={tmp_path / 'sim.npz'}", "estimator=gtsam", *noise]
    status = run_script("train/replay.py", [*args, f"hydra.run.dir={out}"])
    assert status == 0, capsys.readouterr().err
    m = json.loads((out / "metrics.json").read_text())
    assert m["estimator"] == "gtsam" and m["smoother"]["optimizer"] == "lm"
    assert m["pose_rmse_m"] < m["ekf"]["pose_rmse_m"] < m["dead_reckoning_pose_rmse_m"], m
    assert m["smoother"]["final_error"] < m["smoother"]["initial_error"]
    assert m["smoother"]["readings"] == "kept"  # the readings the filter did not gate
    assert m["smoother"]["readings_used"] == m["measurements"] - m["ekf"]["measurements_gated"]
    for est in (m, m["ekf"]):  # both estimators' maps scored after aligning them to the truth as well
        assert est["landmark_rmse_aligned_m"] <= est["landmark_rmse_m"] and "map_rotation_rad" in est
    est = np.load(out / "estimate.npz")
    _, poses = read_tum(out / "estimate.txt")
    np.testing.assert_allclose(poses[:, :2], est["poses"][:, :2], atol=1e-8)
    assert "ekf_poses" in est and est["pose_covs"].shape == (201, 3, 3)
    assert not (out / "replay.png").exists() and "online" not in m and "online_poses" not in est
    # iSAM2: its online (causal) estimate is scored too, and worse than its smoothed one here
    inc = tmp_path / "isam2"
    isam2 = ["smoother.optimizer=isam2", "smoother.marginals=false"]
    status = run_script("train/replay.py", [*args, *isam2, f"hydra.run.dir={inc}"])
    assert status == 0, capsys.readouterr().err
    m = json.loads((inc / "metrics.json").read_text())
    keys = {"pose_rmse_m", "heading_rmse_rad", "pose_max_error_m", "pose_rmse_time_weighted_m"}
    assert set(m["online"]) == keys, m["online"]
    assert m["pose_rmse_m"] < m["online"]["pose_rmse_m"] < m["dead_reckoning_pose_rmse_m"], m
    est = np.load(inc / "estimate.npz")
    online = trajectory_metrics(
        log, poses=est["online_poses"], pose_covs=None, landmarks=est["landmarks"], seen=est["initialized"]
    )
    assert online["pose_rmse_m"] == m["online"]["pose_rmse_m"]
    capsys.readouterr()
    bad = [*args, f"hydra.run.dir={tmp_path / 'bad'}"]
    assert run_script("train/replay.py", [*bad, "smoother.optimizer=gn"]) == 2
    assert "smoother.optimizer: expected one of lm, isam2, got 'gn'" in capsys.readouterr().err
    assert run_script("train/replay.py", [*bad, "smoother.readings=some"]) == 2
    assert "smoother.readings: expected one of kept, all, got 'some'" in capsys.readouterr().err


@pytest.mark.parametrize("kind", ["npz", "mrclam", "no_path"])
def test_train_replay_malformed_log_is_one_line(tmp_path: Path, kind: str, run_script, capsys) -> None:
    if kind == "no_path":
        args = ["dataset=npz"]
        words = "dataset.path: required for dataset=npz"
    elif kind == "npz":
        np.savez(tmp_path / "bad.npz", controls=np.zeros((3, 2)))
        args = ["dataset=npz", f"dataset.path={tmp_path / 'bad.npz'}"]
        words = "bad.npz, key 'initial_pose': required key missing"
    else:
        (tmp_path / "ds").mkdir()
        args = ["dataset=mrclam", f"dataset.path={tmp_path / 'ds'}"]
        words = "Barcodes.dat: file not found"
    status = run_script("train/replay.py", [*args, f"hydra.run.dir={tmp_path / 'run'}"])
    err = capsys.readouterr().err
    assert status == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and words in lines[0], err
    assert "Traceback" not in err and not (tmp_path / "run").exists()


def test_train_replay_mrclam_dataset6(tmp_path: Path, run_script, capsys) -> None:
    """The script with the shipped defaults on MRCLAM dataset 6, Robot1 (docs/replay.md), in-process."""
    if not DATASET6.is_dir():
        pytest.skip(f"MRCLAM dataset 6 not found at {DATASET6}")
    out = tmp_path / "run"
    # plot=false: the figure (matplotlib, over a second on this log) is checked on the npz log above
    args = ["dataset=mrclam", f"dataset.path={DATASET6}", "dataset.robot=Robot1", "plot=false"]
    status = run_script("train/replay.py", [*args, f"hydra.run.dir={out}"])
    assert status == 0, capsys.readouterr().err
    m = json.loads((out / "metrics.json").read_text())
    assert m["landmarks_seen"] == 15 and m["log"]["skipped"]["other_robot"] == 407
    assert m["log"]["files"]["Robot1_Measurement.dat"]["same_time_rows"] == 708  # counted in metrics.json
    assert m["log"]["files"]["Robot1_Odometry.dat"]["duplicates_dropped"] == 0
    assert max(m["pose_rmse_m"], m["landmark_rmse_m"]) < 0.45, m  # docs/replay.md: 0.221, 0.234
    assert m["dead_reckoning_pose_rmse_m"] > 1.5 * m["pose_rmse_m"], m
    assert m["replay_time_s"] < 60
    est = np.load(out / "estimate.npz")
    assert est["landmark_ids"].tolist() == list(range(6, 21)) and est["final_mean"].shape == (33,)
    assert not (out / "replay.png").exists()


SHARED_LOGS = [
    ("dataset6", "Robot1"),  # the shortest (760 s, 1534 readings): in the default suite
    ("dataset6", "Robot2"),
    ("dataset6", "Robot4"),
    ("dataset7", "Robot1"),
    ("dataset7", "Robot3"),
]


def replay_shared(dataset: str, robot: str) -> dict:
    """The shipped defaults (conf/replay.yaml, conf/dataset/mrclam.yaml) on one shared log, in-process (once
    per log and test process: the documented-numbers and the targets tests share the replay)."""
    root = SHARED / "data" / "mrclam" / dataset
    if not root.is_dir():
        pytest.skip(f"MRCLAM {dataset} not found at {root}")
    return dict(_replay_shared(root, robot))


@functools.cache
def _replay_shared(root: Path, robot: str) -> dict:
    from torchslam.config import build
    from torchslam.config.replay import ReplayConfig
    from train.replay import load_log

    register()
    with initialize_config_dir(config_dir=str(REPO / "conf"), version_base="1.3"):
        cfg = compose("replay", overrides=[f"dataset.path={root}", f"dataset.robot={robot}"])
    c: ReplayConfig = OmegaConf.to_object(cfg)
    log = load_log(c)
    ekf, bias, scale = build.replay_filter(c)  # what train/replay.py replays with
    recovery = build.replay_recovery(c)
    with torch.inference_mode():
        return replay_metrics(
            log, replay(log, ekf, heading_bias=bias, init_noise_scale=scale, recovery=recovery)
        )


SHARED_PARAMS = [pytest.param(*k, marks=() if k == SHARED_LOGS[0] else pytest.mark.slow) for k in SHARED_LOGS]
SHARED_IDS = [" ".join(k) for k in SHARED_LOGS]
# docs/replay.md, "MRCLAM defaults", the in-sample table: (pose RMSE, landmark RMSE) [m] with the defaults
DOCUMENTED = {
    ("dataset6", "Robot1"): (0.221, 0.234),
    ("dataset6", "Robot2"): (0.333, 0.253),
    ("dataset6", "Robot4"): (0.390, 0.387),
    ("dataset7", "Robot1"): (0.344, 0.388),
    ("dataset7", "Robot3"): (0.182, 0.247),
}
DOCUMENTED_NEES = {  # the same table's pose NEES
    ("dataset6", "Robot1"): 2.40,
    ("dataset6", "Robot2"): 3.40,
    ("dataset6", "Robot4"): 2.29,
    ("dataset7", "Robot1"): 4.64,
    ("dataset7", "Robot3"): 3.93,
}
# the logs on which the defaults miss the first search's per-log target (< 0.3 m each): strict xfails, so
# that a fix shows
MISSED = "the per-log target (pose and landmark RMSE < 0.3 m) is not met on this log (docs/replay.md)"
TARGET_PARAMS = [
    pytest.param(
        *k,
        marks=([] if k == SHARED_LOGS[0] else [pytest.mark.slow])
        + ([pytest.mark.xfail(strict=True, reason=MISSED)] if max(DOCUMENTED[k]) >= 0.3 else []),
    )
    for k in SHARED_LOGS
]


@pytest.mark.parametrize(("dataset", "robot"), SHARED_PARAMS, ids=SHARED_IDS)
def test_shared_log_replays_as_documented(dataset: str, robot: str) -> None:
    """The shipped defaults on each shared log: all landmarks seen, pose and landmark RMSE as documented
    (docs/replay.md, the in-sample table), pose NEES as documented, and well below
    dead reckoning."""
    m = replay_shared(dataset, robot)
    assert m["landmarks_seen"] == 15  # the gate (0.999) rejects 0-3 readings per log
    assert m["measurements_gated"] <= 0.01 * m["measurements"], m
    pose, landmark = DOCUMENTED[(dataset, robot)]
    assert m["pose_rmse_m"] == pytest.approx(pose, abs=0.01), m
    assert m["landmark_rmse_m"] == pytest.approx(landmark, abs=0.01), m
    assert m["dead_reckoning_pose_rmse_m"] > 1.5 * m["pose_rmse_m"], m
    assert m["pose_nees_mean"] == pytest.approx(DOCUMENTED_NEES[(dataset, robot)], abs=0.01), m


@pytest.mark.parametrize(("dataset", "robot"), TARGET_PARAMS, ids=SHARED_IDS)
def test_shared_log_meets_the_targets(dataset: str, robot: str) -> None:
    """The first search's per-log target with the defaults (docs/research/2026-12-17-replay-lolo.md): pose and
    landmark RMSE < 0.3 m on every shared log."""
    m = replay_shared(dataset, robot)
    assert m["pose_rmse_m"] < 0.3 and m["landmark_rmse_m"] < 0.3, m


# the documented medians decide whether the median target is a strict xfail or a plain assertion
MEDIANS_MET = all(np.median([v[i] for v in DOCUMENTED.values()]) < 0.25 for i in (0, 1))


@pytest.mark.slow
@pytest.mark.xfail(
    not MEDIANS_MET, strict=True, reason="the median target (< 0.25 m) is not met (docs/replay.md)"
)
def test_shared_logs_median_meets_the_target() -> None:
    """...and their median below 0.25 m (pose and landmark RMSE each)."""
    ms = [replay_shared(*k) for k in SHARED_LOGS]
    assert np.median([m["pose_rmse_m"] for m in ms]) < 0.25
    assert np.median([m["landmark_rmse_m"] for m in ms]) < 0.25


def test_replay_is_differentiable_in_the_noise() -> None:
    """Gradients flow through the whole replay (no .item(), no value branching): autograd == finite diff."""
    log = simulate_log(6, T=60)
    truth = torch.as_tensor(log.true_poses[:, :2])

    def loss(sigma_range: float, track: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        ekf = EKFSLAM(MotionModel(**SIM_MOTION), RangeBearingSensor(sigma_range, SIM_SENSOR["sigma_bearing"]))
        param = ekf.sensor.sigma_range.requires_grad_(track)
        return (replay(log, ekf).poses[:, :2] - truth).square().sum(), param

    value, param = loss(0.05, track=True)
    (grad,) = torch.autograd.grad(value, param)
    eps = 1e-6
    with torch.no_grad():
        fd = (loss(0.05 + eps)[0] - loss(0.05 - eps)[0]) / (2 * eps)
    assert torch.isfinite(grad) and grad.abs() > 0
    torch.testing.assert_close(grad, fd.to(grad), rtol=1e-4, atol=1e-8)
