"""scripts/smoother_bound.py: its coordinate search on a known objective, and the script end to end on a
simulated npz log with a tiny grid (a few seconds; skipped without the gtsam extra)."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
from test_replay import SIM_MOTION, SIM_SENSOR, simulate_log

from torchslam.datasets import save_npz_log

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "scripts" / "smoother_bound.py"


def test_coordinate_search_finds_the_minimum_of_a_separable_objective() -> None:
    pytest.importorskip("gtsam", reason="the gtsam extra is not installed (pip install -e '.[gtsam]')")
    sys.path.insert(0, str(SCRIPT.parent))
    from smoother_bound import CONTINUOUS, coordinate_search

    target = {k: 2.0 ** (i - 3) for i, k in enumerate(CONTINUOUS)}  # a power of 2 away from 1 each

    def evaluate(s):
        f = sum(math.log2(s[k] / target[k]) ** 2 for k in CONTINUOUS) + (s["loss"] != "cauchy")
        return {"objective": f}

    start = {**dict.fromkeys(CONTINUOUS, 1.0), "readings": "kept", "loss": "l2"}
    best, m, trace = coordinate_search(evaluate, start, [(0.25, 0.5, 2.0, 4.0)] * 3)
    assert m["objective"] == 0.0 and best["loss"] == "cauchy" and best["readings"] == "kept"
    assert all(best[k] == pytest.approx(target[k]) for k in CONTINUOUS)
    assert trace[0]["setting"] == start and min(t["objective"] for t in trace) == 0.0


def test_smoother_bound_script_on_a_simulated_log(tmp_path: Path) -> None:
    pytest.importorskip("gtsam", reason="the gtsam extra is not installed (pip install -e '.[gtsam]')")
    path = tmp_path / "sim.npz"
    save_npz_log(simulate_log(21, T=150), path)
    noise = [f"dataset.motion.{k}={v}" for k, v in SIM_MOTION.items()]
    noise += [f"dataset.sensor.{k}={v}" for k, v in SIM_SENSOR.items()]
    out = tmp_path / "bound.json"
    proc = subprocess.run(
        [sys.executable, str(SCRIPT), "--npz", str(path), "--quick", "--cross", "--json", str(out), *noise],
        cwd=REPO, capture_output=True, text=True, timeout=300, env={**os.environ, "OMP_NUM_THREADS": "1"},
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    for name in ("EKF", "smoother, filter's noise", "smoother, tuned in-sample"):
        assert f"| sim.npz | {name} |" in proc.stdout, name
    row = json.loads(out.read_text())["logs"][0]
    assert row["solves"] == 1 + 2 * 7  # the start, then factors 1/2 and 2 of the seven values
    assert row["start"]["sigma_range"] == SIM_SENSOR["sigma_range"]  # the overrides reached the start
    assert row["tuned"]["objective"] <= row["smoother"]["objective"]
    # --cross: the tuned setting solved again on its own log gives the same estimate
    cross = json.loads(out.read_text())["cross"]
    assert cross[0]["logs"][0]["objective"] == pytest.approx(row["tuned"]["objective"], abs=1e-12)
    for est in ("ekf", "smoother", "tuned"):  # aligning the map never raises its landmark RMSE
        assert row[est]["landmark_rmse_aligned_m"] <= row[est]["landmark_rmse_m"] + 1e-12
