"""train/probe_turn.py: the hand-turn consistency probe runs and its dead-reckoning case is exact."""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from train import probe_turn

ROOT = Path(__file__).resolve().parents[1]


def test_probe_without_landmarks_matches_dead_reckoning(compose_config):
    # the 0.5 s control step of the pre-calibration world: a 2 rad turn is four rate-limited commands
    cfg = compose_config(
        "probe_turn", ["trials=64", "landmarks=[0]", "angles=[0.3,2.0]", "controller=short_range"]
    )
    small, big = probe_turn.probe_all(cfg)
    # a turn within one command is the same in both modes
    assert small["single_lower_fraction"] == 0.0
    assert math.isclose(small["rate_trace_mean"], small["single_trace_mean"], rel_tol=1e-12)
    # without landmarks the covariance does not depend on the draws: one command of 2 rad has
    # heading variance (0.3 * 2)^2 against 4 * (0.3 * 0.5)^2 for four rate-limited commands
    assert big["single_lower_fraction"] == 0.0
    assert big["single_trace_mean"] > 2.0 * big["rate_trace_mean"]
    assert math.isclose(big["single_trace_median"], big["single_trace_mean"], rel_tol=1e-9)
    # the groups are the script's config: another rotation noise changes the numbers
    other = probe_turn.probe_all(
        compose_config(
            "probe_turn",
            ["trials=64", "landmarks=[0]", "angles=[2.0]", "noise.sigma_theta=0.1", "controller=short_range"],
        )
    )
    assert other[0]["single_trace_mean"] < big["single_trace_mean"]


@pytest.mark.parametrize(
    "overrides, needle",
    [
        (["trials=0"], "trials: must be an integer >= 1"),
        (["sensor.sigma_range=0"], "sensor.sigma_range: must be"),
    ],
)
def test_probe_bad_value_is_one_line(compose_config, overrides, needle):
    with pytest.raises(ValueError, match=f"^{needle}"):
        probe_turn.probe_all(compose_config("probe_turn", overrides))


def test_script_end_to_end(tmp_path):
    r = subprocess.run(
        [
            sys.executable,
            str(ROOT / "train" / "probe_turn.py"),
            "trials=8",
            "landmarks=[3]",
            "angles=[1.0]",
            f"hydra.run.dir={tmp_path}",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert "| landmarks | phi [rad] |" in r.stdout and "| 3 | 1 |" in r.stdout
    assert json.loads((tmp_path / "probe_turn.json").read_text())[0]["landmarks"] == 3
