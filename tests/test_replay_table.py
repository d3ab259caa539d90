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


def test_replay_table(tmp_path: Path) -> None:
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
    bad = subprocess.run([sys.executable, str(REPO / "scripts" / "replay_table.py"), str(tmp_path / "none")],
                         capture_output=True, text=True, timeout=60)  # fmt: skip
    assert (
        bad.returncode == 1 and bad.stderr.strip() == f"error: runs: no metrics.json in {tmp_path / 'none'}"
    )
