"""scripts/replay_table.py: the per-log table of docs/replay.md from replay runs' metrics.json."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from test_replay import REPO

EKF = {"pose_rmse_m": 0.2, "landmark_rmse_m": 0.3, "heading_rmse_rad": 0.05, "pose_nees_mean": 3.04,
       "mean_nis": 0.5, "measurements_gated": 2}  # fmt: skip


def _run(root: Path, name: str, robot: str, metrics: dict) -> Path:
    d = root / f"{name}_{robot}"
    d.mkdir(parents=True)
    log = {"path": f"/data/{name}", "robot": robot}
    (d / "metrics.json").write_text(
        json.dumps({"log": log, "steps": 10, "dead_reckoning_pose_rmse_m": 1.5, **metrics})
    )
    return d


def test_replay_table(tmp_path: Path, run_script, capsys) -> None:
    """The one subprocess run of scripts/replay_table.py; the refusal and --nested run in-process."""
    smoothed = _run(tmp_path, "dataset6", "Robot1", {"estimator": "gtsam", "ekf": EKF, **EKF, "pose_rmse_m": 0.1,
                                                      "smoother": {"time_s": 3.4}})  # fmt: skip
    alone = _run(tmp_path, "dataset7", "Robot3", {"estimator": "ekf", **EKF, "landmark_rmse_m": 0.5})
    proc = subprocess.run([sys.executable, str(REPO / "scripts" / "replay_table.py"), str(smoothed), str(alone)],
                          capture_output=True, text=True, timeout=60)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert (
        lines[2]
        == "| dataset6 Robot1 | 1.500 | 0.200 | 0.300 | 0.050 | 3.0 | 0.50 | 2 | 0.100 | 0.300 | 0.050 | 3.0 | 10 | 3 |"
    )
    assert (
        lines[3] == "| dataset7 Robot3 | 1.500 | 0.200 | 0.500 | 0.050 | 3.0 | 0.50 | 2 |  |  |  |  | 10 |  |"
    )
    assert (
        lines[4] == "| median | | 0.200 | 0.400 | | | | |  |  | | | | |"
    )  # smoother medians only of all rows
    assert run_script("scripts/replay_table.py", [str(tmp_path / "none")]) == 1
    assert capsys.readouterr().err.strip() == f"error: runs: no metrics.json in {tmp_path / 'none'}"


def test_replay_table_nested(tmp_path: Path, run_script, capsys) -> None:
    """--nested: the held-out table of a nested leave-one-log-out's results.json."""
    held = {"pose_rmse_m": 0.25, "landmark_rmse_m": 0.2, "landmark_rmse_aligned_m": 0.05, "pose_nees_mean": 3.1,
            "dead_reckoning_pose_rmse_m": 1.0, "recovery_triggers": 2, "measurements_gated": 30}  # fmt: skip
    fold = {"structure_name": "full/invariant/logged/bias/recovery", "values": 0, "train_objective": 0.3,
            "best_by_structure": {"full/invariant/logged/bias/recovery": 0.3},
            "structure": {"execution": "full", "error": "invariant", "ranges": "logged", "states": "bias",
                          "recovery": True},
            "fit": {"odometry": {"odometry_delay": 0.2, "odometry_scale": [1.04123, 0.95],
                                 "odometry_turn_slowdown": 0.09, "odometry_drift": -0.04},
                    "range_model": {"range_offset": 0.03, "range_bearing_sq": -0.4}}}  # fmt: skip
    res = {
        "logs": [{"path": "/d/dataset6", "robot": "Robot1"}, {"path": "/d/dataset7", "robot": "Robot3"}],
        "value_sets": [{**{k: 0.1 for k in ("motion.sigma_trans", "motion.sigma_theta", "motion.floor_trans",
                                             "motion.floor_theta", "sensor.sigma_range", "sensor.sigma_bearing")},
                        "gate_prob": 0.999, "init_noise_scale": 2.2}],
        "folds": [{**fold, "held_out": 0, "held_out_metrics": held},
                  {**fold, "held_out": 1, "held_out_metrics": {**held, "pose_rmse_m": 0.35}},
                  {**fold, "held_out": None, "held_out_metrics": None}],
    }  # fmt: skip
    (tmp_path / "results.json").write_text(json.dumps(res))
    status = run_script("scripts/replay_table.py", ["--nested", str(tmp_path / "results.json")])
    proc = capsys.readouterr()
    assert status == 0, proc.err
    assert "| dataset6 Robot1 | 0.250 | 0.200 | 0.050 | 3.1 | 1.000 | 0.25 | - | 2 | 30 |" in proc.out
    assert "pose RMSE median 0.300 m, worst 0.350 m" in proc.out
    assert "dataset.odometry_scale=[1.04,0.95]" in proc.out and "dataset.range_offset=0 " in proc.out
    assert (
        "dataset.recovery.gated_run=10" in proc.out and "dataset.heading_bias.turn_scale_std=null" in proc.out
    )
    assert run_script("scripts/replay_table.py", []) == 1
    assert capsys.readouterr().err.startswith("error: runs:")
