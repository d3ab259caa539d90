"""The MRCLAM execution model: what the loader does with it, and its fit recovering a known robot."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_datasets import HEADER, SHARED, V, W, write_mrclam

from torchslam.datasets import load_mrclam
from torchslam.datasets.mrclam import executed_velocities
from torchslam.datasets.mrclam_odometry import fit_odometry_model

TRUE = {"delay": 0.2, "s_v": 1.05, "s_w": 0.95, "k": 0.09, "c": -0.04}  # the synthetic robot


def test_executed_velocities() -> None:
    cmd = np.array([[0.086, 0.4], [0.086, -0.4], [0.067, 0.0], [0.0, 0.57], [0.01, 0.4], [-0.05, 0.1]])
    out = executed_velocities(cmd, scale=(1.0, 0.9), turn_slowdown=0.09, drift=-0.05)
    v = np.array([0.086 - 0.036, 0.086 - 0.036, 0.067, 0.0, 0.0, -0.05])  # an arc slows; never below 0
    np.testing.assert_allclose(out[:, 0], v, atol=1e-12)
    np.testing.assert_allclose(out[:, 1], 0.9 * cmd[:, 1] - 0.05 * v, atol=1e-12)
    np.testing.assert_array_equal(executed_velocities(cmd), cmd)  # the defaults: the log as it is


def test_load_mrclam_integrates_the_executed_velocities(tmp_path: Path) -> None:
    write_mrclam(tmp_path)
    log = load_mrclam(tmp_path, odometry_scale=[1.1, 0.9], odometry_turn_slowdown=0.5, odometry_drift=0.2)
    v = 1.1 * V - 0.5 * W
    dt = np.diff(log.step_times)[:, None]
    np.testing.assert_allclose(log.controls, dt * [v, 0.9 * W + 0.2 * v], rtol=1e-6, atol=1e-9)
    assert log.info["odometry_turn_slowdown"] == 0.5 and log.info["odometry_drift"] == 0.2
    for key in ("odometry_turn_slowdown", "odometry_drift"):
        with pytest.raises(ValueError, match=f"^{key}: must be finite, got nan$"):
            load_mrclam(tmp_path, **{key: float("nan")})


def write_robot(root: Path, seed: int, duration: float = 300.0) -> None:
    """Robot1_{Odometry,Groundtruth}.dat of a robot that executes its commands by :data:`TRUE`: commands
    held 1-4 s (straight, arcs, turns in place), odometry at 100 Hz, Vicon at 50 Hz."""
    rng = np.random.default_rng(seed)
    menu = np.array([[0.067, 0.0], [0.067, 0.01], [0.086, 0.4], [0.086, -0.4], [0.0, 0.57], [0.04, 0.0]])
    t_odo = np.round(np.arange(0.0, duration, 0.01), 3)
    switch = np.cumsum(rng.uniform(1.0, 4.0, size=int(duration)))
    cmd = menu[rng.integers(len(menu), size=switch.size + 1)][np.searchsorted(switch, t_odo)]
    fine = np.arange(0.0, duration, 0.001)  # the true motion, 1 ms Euler steps of the delayed commands
    held = cmd[np.clip(np.searchsorted(t_odo, fine - TRUE["delay"], side="right") - 1, 0, None)]
    held[fine < TRUE["delay"]] = 0.0
    ex = executed_velocities(held, scale=(TRUE["s_v"], TRUE["s_w"]), turn_slowdown=TRUE["k"], drift=TRUE["c"])
    th = np.concatenate(([0.0], np.cumsum(ex[:-1, 1] * 0.001)))
    x = np.concatenate(([0.0], np.cumsum(ex[:-1, 0] * np.cos(th[:-1]) * 0.001)))
    y = np.concatenate(([0.0], np.cumsum(ex[:-1, 0] * np.sin(th[:-1]) * 0.001)))
    t_gt = np.round(np.arange(0.0, duration - 0.1, 0.02), 3)
    i = np.round(t_gt / 0.001).astype(int)
    root.mkdir(parents=True, exist_ok=True)
    (root / "Robot1_Odometry.dat").write_text(
        HEADER + "".join(f"{1000 + t:.3f} \t {v:.3f} \t {w:.3f}\n" for t, (v, w) in zip(t_odo, cmd))
    )
    (root / "Robot1_Groundtruth.dat").write_text(
        HEADER
        + "".join(
            f"{1000 + t:.3f} \t {a:.8f} \t {b:.8f} \t {np.arctan2(np.sin(c), np.cos(c)):.8f}\n"
            for t, a, b, c in zip(t_gt, x[i], y[i], th[i])
        )
    )


def test_fit_recovers_a_known_robot(tmp_path: Path) -> None:
    for n in (0, 1):
        write_robot(tmp_path / f"d{n}", seed=n)
    fit = fit_odometry_model([(tmp_path / "d0", "Robot1"), (tmp_path / "d1", "Robot1")])
    assert fit.delay == pytest.approx(TRUE["delay"])
    assert fit.scale == pytest.approx((TRUE["s_v"], TRUE["s_w"]), abs=0.01)
    assert fit.turn_slowdown == pytest.approx(TRUE["k"], abs=0.005)
    assert fit.drift == pytest.approx(TRUE["c"], abs=0.02)
    assert fit.rms_theta < 0.01 and min(fit.rms_theta_by_delay.values()) == fit.rms_theta_by_delay[0.2]
    kw = fit.load_kwargs()
    assert set(kw) == {"odometry_delay", "odometry_scale", "odometry_turn_slowdown", "odometry_drift"}


def test_fit_refuses_bad_arguments(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="^logs: expected at least one"):
        fit_odometry_model([])
    with pytest.raises(ValueError, match="^window: must be > 0 \\[s\\], got 0"):
        fit_odometry_model([(tmp_path, "Robot1")], window=0)
    with pytest.raises(ValueError, match="^delays: expected at least one"):
        fit_odometry_model([(tmp_path, "Robot1")], delays=())


def test_fit_on_the_shared_logs() -> None:
    """On the five shared logs (docs/datasets.md): the robots follow 0.2 s late, an arc loses ~0.09 m/s per
    rad/s of turn, and they drift clockwise."""
    logs = [("dataset6", r) for r in ("Robot1", "Robot2", "Robot4")] + [
        ("dataset7", "Robot1"),
        ("dataset7", "Robot3"),
    ]
    roots = [(SHARED / "data" / "mrclam" / d, r) for d, r in logs]
    if not all(p.is_dir() for p, _ in roots):
        pytest.skip(f"the shared MRCLAM logs not found under {SHARED / 'data' / 'mrclam'}")
    fit = fit_odometry_model(roots)
    assert fit.delay == pytest.approx(0.2)
    assert 0.08 < fit.turn_slowdown < 0.11 and 1.0 < fit.scale[0] < 1.1 and 0.9 < fit.scale[1] < 1.0
    assert -0.07 < fit.drift < -0.02
