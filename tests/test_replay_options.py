"""The replay's exploratory filter options (off by default): the heading-rate bias state and the inflated
noise of a landmark's initialising reading (``torchslam/replay/engine.py``; docs/replay.md, "Order of operations";
why they were added: docs/research/2026-12-17-replay-lolo.md)."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from tests.simlog import record_log
from torchslam import EKFSLAM, MotionModel, RangeBearingSensor, initial_belief
from torchslam.datasets import SlamLog, save_npz_log
from torchslam.replay import HeadingBias, replay, replay_metrics
from torchslam.replay.engine import _bias_predict
from torchslam.types import Belief

REPO = Path(__file__).resolve().parents[1]
F64 = torch.float64
MOTION = dict(sigma_trans=0.05, sigma_theta=0.05, floor_trans=0.002, floor_theta=0.002)
SENSOR = dict(sigma_range=0.05, sigma_bearing=0.01)
DT = 0.1  # [s] per step


def biased_log(seed: int, *, bias: float, T: int = 600, L: int = 12) -> SlamLog:
    """A robot on loops among random landmarks whose heading drifts at ``bias`` [rad/s] on top of the
    package's own motion noise (the odometry does not show the drift)."""
    g = torch.Generator().manual_seed(seed)
    motion, sensor = MotionModel(**MOTION), RangeBearingSensor(**SENSOR, max_range=4.0)
    landmarks = (torch.rand(1, L, 2, generator=g, dtype=F64) - 0.5) * 12.0  # [m]
    controls = torch.stack((torch.full((T,), 0.1, dtype=F64), torch.full((T,), 0.02, dtype=F64)), -1)
    pose = torch.tensor([[0.0, -5.0, 0.0]], dtype=F64)
    drift = torch.tensor([[0.0, bias * DT]], dtype=F64)
    return record_log(
        motion,
        sensor,
        landmarks,
        controls,
        pose,
        g,
        dt=DT,
        initial_cov=1e-6,
        landmark_ids=np.arange(L),
        drift=drift,
    )


def ekf(error: str = "additive") -> EKFSLAM:
    return EKFSLAM(MotionModel(**MOTION), RangeBearingSensor(**SENSOR), error=error)


def test_bias_predict_is_the_dense_linear_map() -> None:
    # theta += dt b; Sigma -> A Sigma A^T + walk^2 dt e_b e_b^T, A = I + dt e_theta e_b^T
    g = torch.Generator().manual_seed(0)
    d, i, dt, walk = 9, 7, 0.13, 0.02
    X = torch.randn(2, d, d, generator=g, dtype=F64)
    cov = X @ X.mT + 0.1 * torch.eye(d, dtype=F64)
    mean = torch.randn(2, d, generator=g, dtype=F64)
    init = torch.ones(2, 3, dtype=torch.bool)
    out = _bias_predict(Belief(mean, cov, init), i, dt, walk)
    A = torch.eye(d, dtype=F64)
    A[2, i] = dt
    Q = torch.zeros(d, d, dtype=F64)
    Q[i, i] = walk**2 * dt
    torch.testing.assert_close(out.cov, A @ cov @ A.mT + Q, rtol=0, atol=1e-12)
    torch.testing.assert_close(out.mean[:, 2], mean[:, 2] + dt * mean[:, i], rtol=0, atol=1e-12)
    torch.testing.assert_close(out.mean[:, 3:], mean[:, 3:], rtol=0, atol=0)
    torch.testing.assert_close(cov, X @ X.mT + 0.1 * torch.eye(d, dtype=F64), rtol=0, atol=0)  # not in place


def test_defaults_and_a_vanishing_bias_leave_the_replay_as_it_is() -> None:
    log = biased_log(1, bias=0.0, T=200)
    with torch.inference_mode():
        plain = replay(log, ekf())
        neutral = replay(log, ekf(), heading_bias=None, init_noise_scale=1.0)
        tiny = replay(log, ekf(), heading_bias=HeadingBias(initial_std=1e-12, walk=0.0))
    torch.testing.assert_close(neutral.poses, plain.poses, rtol=0, atol=0)
    torch.testing.assert_close(neutral.final.cov, plain.final.cov, rtol=0, atol=0)
    assert plain.heading_bias is None
    torch.testing.assert_close(tiny.poses, plain.poses, rtol=0, atol=1e-9)
    # the bias slot is not part of the final belief: the landmarks only
    assert tiny.final.mean.shape == plain.final.mean.shape and tiny.final.cov.shape == plain.final.cov.shape
    assert tiny.heading_bias.shape == (log.num_steps + 1, 2)


@pytest.mark.parametrize("error", ["additive", "invariant"])
@pytest.mark.parametrize("seed", [0, 1])
def test_bias_state_recovers_a_heading_drift(seed: int, error: str) -> None:
    """With either filter error (the invariant one leaves the bias slot out of its transport)."""
    bias = 0.01  # [rad/s]: 0.6 rad over the log, far above the heading noise per step
    log = biased_log(seed, bias=bias)
    with torch.inference_mode():
        plain = replay_metrics(log, replay(log, ekf(error)))
        res = replay(log, ekf(error), heading_bias=HeadingBias(initial_std=0.02, walk=1e-4))
        with_bias = replay_metrics(log, res)
    b, std = res.heading_bias[-1].tolist()
    assert abs(b - bias) < max(3 * std, 1e-3), (b, std)
    assert std < 0.02  # it learnt something
    assert with_bias["pose_rmse_m"] < 0.7 * plain["pose_rmse_m"], (with_bias, plain)
    assert with_bias["pose_nees_mean"] < plain["pose_nees_mean"]


def test_init_noise_scale_inflates_only_the_initialising_reading() -> None:
    # one reading at step 0 initialises the landmark: Smm = Gx Sxx Gx^T + s^2 Gz R Gz^T
    log = SlamLog(
        initial_pose=np.array([0.0, 0.0, 0.1]),
        initial_cov=np.diag([1e-3, 1e-3, 1e-3]),
        controls=np.array([[0.2, 0.05]]),
        meas_step=np.array([0, 1]),
        meas_landmark=np.array([0, 0]),
        meas_range=np.array([2.0, 1.85]),
        meas_bearing=np.array([0.5, 0.55]),
        landmark_ids=np.array([4]),
    )
    f = ekf()
    with torch.inference_mode():
        one = replay(log, f)
        bel = initial_belief(torch.tensor([[0.0, 0.0, 0.1]], dtype=F64), torch.eye(3, dtype=F64) * 1e-3, 1)
        z = torch.tensor([[[2.0, 0.5]]], dtype=F64)
        _, Gz = f.sensor.inverse_jacobians(bel.mean[:, :3], z)
        R = f.sensor.unit_cov(z)
        extra = 3.0 * Gz[0, 0] @ R @ Gz[0, 0].mT  # (2^2 - 1) Gz R Gz^T
        # the same filter by hand: inflated initialisation, then the plain predict and fusion
        big = EKFSLAM(MotionModel(**MOTION), RangeBearingSensor(sigma_range=0.1, sigma_bearing=0.02))
        seen = torch.ones(1, 1, dtype=torch.bool)
        plain, _ = f.update(bel, z, seen)
        bel, _ = big.update(bel, z, seen)
        torch.testing.assert_close(bel.cov[0, 3:, 3:] - plain.cov[0, 3:, 3:], extra, rtol=0, atol=1e-12)
        torch.testing.assert_close(bel.cov[0, :3], plain.cov[0, :3], rtol=0, atol=0)  # cross terms: Gx Sxx
        bel = f.predict(bel, torch.tensor([[0.2, 0.05]], dtype=F64))
        bel, _ = f.update(bel, torch.tensor([[[1.85, 0.55]]], dtype=F64), torch.ones(1, 1, dtype=torch.bool))
        two = replay(log, f, init_noise_scale=2.0)
    torch.testing.assert_close(two.final.mean, bel.mean, rtol=0, atol=1e-12)
    torch.testing.assert_close(two.final.cov, bel.cov, rtol=0, atol=1e-12)
    assert not torch.equal(two.final.mean, one.final.mean)
    assert two.status.tolist() == one.status.tolist() == [1, 0]


def test_bad_option_values_are_refused_naming_the_key() -> None:
    log = biased_log(0, bias=0.0, T=5)
    for kw, words in (
        (dict(initial_std=0.0), "heading_bias.initial_std: must be finite and > 0"),
        (dict(initial_std=math.nan), "heading_bias.initial_std"),
        (dict(initial_std=0.01, walk=-1.0), "heading_bias.walk: must be finite and >= 0"),
    ):
        with pytest.raises(ValueError, match=words):
            HeadingBias(**kw)
    with pytest.raises(ValueError, match="init_noise_scale: must be finite and > 0, got 0.0"):
        replay(log, ekf(), init_noise_scale=0.0)
    no_times = SlamLog(**{**{k: getattr(log, k) for k in (
        "initial_pose", "initial_cov", "controls", "meas_step", "meas_landmark", "meas_range", "meas_bearing",
        "landmark_ids",
    )}})  # fmt: skip
    with pytest.raises(ValueError, match="heading_bias: the log has no step_times"):
        replay(no_times, ekf(), heading_bias=HeadingBias(0.01))


def test_train_replay_with_the_options(tmp_path: Path, run_script, capsys) -> None:
    """train/replay.py with the filter's options, in-process (its subprocess run: tests/test_replay.py)."""
    log = biased_log(2, bias=0.01, T=150)
    save_npz_log(log, tmp_path / "sim.npz")
    noise = [f"dataset.motion.{k}={v}" for k, v in MOTION.items()]
    noise += [f"dataset.sensor.{k}={v}" for k, v in SENSOR.items()]
    args = ["dataset=npz", f"dataset.path={tmp_path / 'sim.npz'}", "plot=false", "gate_prob=null", *noise]
    out = tmp_path / "run"
    opts = [
        "dataset.heading_bias.initial_std=0.02",
        "dataset.heading_bias.walk=0.0001",
        "dataset.init_noise_scale=1.5",
        "dataset.error=invariant",
    ]
    assert run_script("train/replay.py", [*args, *opts, f"hydra.run.dir={out}"]) == 0, capsys.readouterr().err
    m = json.loads((out / "metrics.json").read_text())
    off = {"turn_scale_std": None, "turn_scale_walk": 0.0}  # the turn-scale state (8fb66bf) left off
    assert m["heading_bias"] == {"initial_std": 0.02, "walk": 0.0001, **off} and m["init_noise_scale"] == 1.5
    assert m["error"] == "invariant"
    with torch.inference_mode():
        ref = replay(log, ekf("invariant"), heading_bias=HeadingBias(0.02, 1e-4), init_noise_scale=1.5)
    assert m["pose_rmse_m"] == pytest.approx(replay_metrics(log, ref)["pose_rmse_m"], rel=1e-9)
    assert m["heading_bias_final"] == pytest.approx(float(ref.heading_bias[-1, 0]), rel=1e-9)
    est = np.load(out / "estimate.npz")
    assert est["heading_bias"].shape == (log.num_steps + 1, 2)
    # a bad value: one line naming the key and the value, exit status 2
    capsys.readouterr()
    status = run_script(
        "train/replay.py",
        [*args, "dataset.heading_bias.initial_std=-0.5", f"hydra.run.dir={tmp_path / 'bad'}"],
    )
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert status == 2 and len(lines) == 1, err
    assert (
        lines[0].startswith("error: dataset.heading_bias.initial_std: must be finite and > 0")
        and "-0.5" in lines[0]
    )
    status = run_script(
        "train/replay.py", [*args, "dataset.error=lie", f"hydra.run.dir={tmp_path / 'bad_error'}"]
    )
    err = capsys.readouterr().err
    assert status == 2 and err.strip().splitlines() == [
        "error: dataset.error: must be one of 'additive', 'invariant', got 'lie'"
    ], err


def test_train_replay_gtsam_with_the_bias_state(tmp_path: Path, run_script, capsys) -> None:
    """estimator=gtsam with the filter's bias state: the smoother takes it too (smoother.heading_bias,
    on by default), and does better than without it; iSAM2 with it is refused in one line."""
    pytest.importorskip("gtsam", reason="the gtsam extra is not installed (pip install -e '.[gtsam]')")
    log = biased_log(4, bias=0.01, T=300)
    save_npz_log(log, tmp_path / "sim.npz")
    noise = [f"dataset.motion.{k}={v}" for k, v in MOTION.items()]
    noise += [f"dataset.sensor.{k}={v}" for k, v in SENSOR.items()]
    args = [
        "dataset=npz",
        f"dataset.path={tmp_path / 'sim.npz'}",
        "estimator=gtsam",
        "gate_prob=null",
        *noise,
    ]
    args += ["dataset.heading_bias.initial_std=0.02", "dataset.heading_bias.walk=0.0001"]
    out = tmp_path / "run"
    assert run_script("train/replay.py", [*args, f"hydra.run.dir={out}"]) == 0, capsys.readouterr().err
    m = json.loads((out / "metrics.json").read_text())
    assert m["smoother"]["heading_bias"] is True and m["smoother"]["heading_bias_state"] is True
    est = np.load(out / "estimate.npz")
    assert est["heading_bias"].shape == (log.num_steps + 1,) and est["ekf_heading_bias"].shape == (
        log.num_steps + 1,
        2,
    )
    assert m["pose_rmse_m"] < m["ekf"]["pose_rmse_m"], m
    capsys.readouterr()
    status = run_script(
        "train/replay.py", [*args, "smoother.optimizer=isam2", f"hydra.run.dir={tmp_path / 'bad'}"]
    )
    err = capsys.readouterr().err
    assert status == 2 and err.strip().splitlines() == [
        "error: smoother.heading_bias: the bias state needs smoother.optimizer=lm, got 'isam2' "
        "(smoother.heading_bias=false smooths without it)"
    ], err


def turn_scaled_log(seed: int, *, factor: float, T: int = 600, L: int = 12) -> SlamLog:
    """Loops left and right among random landmarks; the robot turns ``factor`` times what its odometry
    logs (a wrong turn scale, which a constant heading-rate bias cannot stand for: the turns change sign)."""
    g = torch.Generator().manual_seed(seed)
    motion, sensor = MotionModel(**MOTION), RangeBearingSensor(**SENSOR, max_range=4.0)
    landmarks = (torch.rand(1, L, 2, generator=g, dtype=F64) - 0.5) * 12.0  # [m]
    turn = 0.04 * torch.sign(torch.sin(torch.arange(T, dtype=F64) / 40.0) + 1e-9)
    executed = torch.stack((torch.full((T,), 0.1, dtype=F64), turn), -1)
    pose = torch.tensor([[0.0, -3.0, 0.0]], dtype=F64)
    log = record_log(
        motion, sensor, landmarks, executed, pose, g, dt=DT, initial_cov=1e-6, landmark_ids=np.arange(L)
    )
    logged = executed.numpy() / np.array([1.0, factor])
    return dataclasses.replace(log, controls=logged)


def test_turn_scale_state_recovers_a_wrong_turn_scale() -> None:
    log = turn_scaled_log(0, factor=1.15)
    with torch.inference_mode():
        plain = replay_metrics(log, replay(log, ekf()))
        hb = HeadingBias(initial_std=1e-3, walk=1e-6, turn_scale_std=0.3, turn_scale_walk=1e-4)
        res = replay(log, ekf(), heading_bias=hb)
        with_state = replay_metrics(log, res)
    e, std = res.turn_scale[-1].tolist()
    assert abs(e - 0.15) < max(3 * std, 0.02), (e, std)
    assert std < 0.1  # it learnt something
    assert with_state["pose_rmse_m"] < 0.7 * plain["pose_rmse_m"], (with_state, plain)
    assert res.heading_bias.shape == (log.num_steps + 1, 2)


def test_turn_scale_predict_is_the_dense_linear_map() -> None:
    g = torch.Generator().manual_seed(1)
    d, i, dt, walk, tw = 11, 7, 0.13, 0.02, 0.03
    X = torch.randn(2, d, d, generator=g, dtype=F64)
    cov = X @ X.mT + 0.1 * torch.eye(d, dtype=F64)
    mean = torch.randn(2, d, generator=g, dtype=F64)
    d_theta = torch.tensor([0.05, -0.2], dtype=F64)
    out = _bias_predict(Belief(mean, cov, torch.ones(2, 4, dtype=torch.bool)), i, dt, walk, d_theta, tw)
    for b in range(2):
        A = torch.eye(d, dtype=F64)
        A[2, i], A[2, i + 1] = dt, d_theta[b]
        Q = torch.zeros(d, d, dtype=F64)
        Q[i, i], Q[i + 1, i + 1] = walk**2 * dt, tw**2 * dt
        torch.testing.assert_close(out.cov[b], A @ cov[b] @ A.mT + Q, rtol=0, atol=1e-12)
        want = mean[b, 2] + dt * mean[b, i] + d_theta[b] * mean[b, i + 1]
        torch.testing.assert_close(out.mean[b, 2], torch.atan2(want.sin(), want.cos()), rtol=0, atol=1e-12)


def test_the_initialising_filter_keeps_every_setting_but_the_noise() -> None:
    # the filter of init_noise_scale is a copy of the replay's: only the sensor's noise std is scaled
    from torchslam.replay.engine import _init_filter

    f = EKFSLAM(
        MotionModel(**MOTION),
        RangeBearingSensor(**SENSOR, max_range=4.0),
        gate_prob=0.99,
        error="invariant",
        retraction="exponential",
        backend="torch",
    )
    g = _init_filter(f, 2.0)
    for key in ("joseph", "update_mode", "backend", "error", "retraction", "update_iterations", "gate_prob"):
        assert getattr(g, key) == getattr(f, key), key
    assert g.gate_threshold == f.gate_threshold and g.motion is f.motion
    assert g.sensor.max_range == f.sensor.max_range and g.sensor.noise_model == f.sensor.noise_model
    assert float(g.sensor.sigma_range) == 2.0 * float(f.sensor.sigma_range)
    assert float(g.sensor.sigma_bearing) == 2.0 * float(f.sensor.sigma_bearing)
