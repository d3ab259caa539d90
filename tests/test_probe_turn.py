"""train/probe_turn.py: the hand-turn consistency probe runs and its dead-reckoning case is exact."""

import json
import math

from train import probe_turn as probe


def test_probe_without_landmarks_matches_dead_reckoning(tmp_path):
    out = tmp_path / "rows.json"
    assert (
        probe.main(["--trials", "64", "--landmarks", "0", "--angles", "0.3", "2.0", "--json", str(out)]) == 0
    )
    small, big = json.loads(out.read_text())
    # a turn within one command is the same in both modes
    assert small["single_lower_fraction"] == 0.0
    assert math.isclose(small["rate_trace_mean"], small["single_trace_mean"], rel_tol=1e-12)
    # without landmarks the covariance does not depend on the draws: one command of 2 rad has
    # heading variance (0.3 * 2)^2 against 4 * (0.3 * 0.5)^2 for four rate-limited commands
    assert big["single_lower_fraction"] == 0.0
    assert big["single_trace_mean"] > 2.0 * big["rate_trace_mean"]
    assert math.isclose(big["single_trace_median"], big["single_trace_mean"], rel_tol=1e-9)
