"""torchslam.replay.lolo in-process: the key checks, the tables, the overrides, a merge written to files.

The protocol end to end (odometry fits and replays on synthetic logs, through the script) is
``test_replay_tuning.py::test_train_replay_lolo_end_to_end``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from torchslam.config.replay import LogRef, ReplayLoloConfig
from torchslam.replay.lolo import (
    check,
    merge_runs,
    protocol,
    replay_config,
    reused_stage1,
    rounding_costs_little,
    run,
    tables,
)
from torchslam.replay.tuning import SEARCH_SPACE, sample_candidates

ODOMETRY = {"odometry_delay": 0.12, "odometry_scale": [1.01, 0.97], "odometry_turn_slowdown": 0.02,
            "odometry_drift": 0.001}  # fmt: skip


def _result(worst: float, error: str) -> dict:
    """A results.json of the search on two logs whose choices score ``worst`` on their worst log."""
    cand = {**sample_candidates(1, seed=0)[0], "error": error, "retraction": "additive", "heading_bias": True}
    scores = [[worst, 0.1, 2.0, 0.01], [0.2, 0.1, 1.5, 0.01]]
    folds = [
        {"held_out": h, "odometry": ODOMETRY, "range_model": None, "candidate": cand, "train_objective": worst,
         "train_keys": [worst, 0.15], "held_out_scores": None if h is None else scores[h], "scores": scores}
        for h in (0, 1, None)
    ]  # fmt: skip
    return {
        "logs": [{"path": "/d6", "robot": "Robot1"}, {"path": "/d7", "robot": "Robot3"}],
        "metrics": ["pose_rmse_m", "landmark_rmse_m", "pose_nees_mean", "heading_rmse_rad"],
        "rule": "worst",
        "folds": folds,
        "defaults": cand,
        "defaults_odometry": ODOMETRY,
        "defaults_range_model": None,
        "defaults_config": replay_config(cand, ODOMETRY),
        "defaults_digits": 2,
        "defaults_scores": scores,
        "check_scores": [scores, [[worst + 0.1, 0.1, 2.0, 0.01], [0.2, 0.1, 1.5, 0.01]]],
        "num_candidates": 7,
    }


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"protocol": "grid"}, "protocol: expected one of search, nested, nested_inner, got 'grid'"),
        ({"error": "lie"}, "error: expected one of additive, invariant, got 'lie'"),
        ({"retraction": "exponential"}, "retraction: expected one of additive, exponential (exponential "
         "with error=invariant), got 'exponential'"),
        ({"rule": "best"}, "rule: expected one of worst, targets, got 'best'"),
        ({"protocol": "nested_inner", "tie_break": "safest"}, "tie_break: expected one of simpler, recovery "
         "(recovery with protocol=nested_inner), got 'safest'"),
        ({"protocol": "nested", "tie_break": "recovery"}, "tie_break: expected one of simpler, recovery "
         "(recovery with protocol=nested_inner), got 'recovery'"),
        ({"protocol": "nested", "groups": "inner_additive"}, "groups: expected one of inner, inner_additive "
         "(inner_additive with protocol=nested_inner), got 'inner_additive'"),
    ],
)  # fmt: skip
def test_check_names_the_key(change: dict, message: str) -> None:
    with pytest.raises(ValueError) as e:
        check(ReplayLoloConfig(**change))
    assert str(e.value) == message


def test_check_leaves_the_search_keys_to_a_search() -> None:
    check(ReplayLoloConfig(protocol="nested", error="lie"))  # nested: the structures carry the error
    check(ReplayLoloConfig(protocol="nested_inner", error="lie"))
    check(ReplayLoloConfig(protocol="nested_inner", tie_break="recovery"))
    check(ReplayLoloConfig(protocol="nested_inner", groups="inner_additive"))
    check(ReplayLoloConfig(merge=["a.json"], rule="best"))  # a merge replays nothing
    with pytest.raises(ValueError, match=r"^logs: leave-one-log-out needs at least 2 logs, got 1$"):
        run(ReplayLoloConfig(logs=[LogRef(path="/d6", robot="Robot1")]))


def test_replay_config_spells_out_the_overrides() -> None:
    cand = sample_candidates(1, seed=2)[0]
    off = replay_config({**cand, "heading_bias": False}, ODOMETRY)
    assert off["dataset.heading_bias.initial_std"] is None and off["dataset.heading_bias.walk"] == 0.0
    assert off["dataset.range_offset"] == 0.0 and off["dataset.range_bearing_sq"] == 0.0  # logged ranges
    assert off["dataset.error"] == "additive" and off["gate_prob"] == cand["gate_prob"]
    assert off["dataset.odometry_scale"] == ODOMETRY["odometry_scale"]
    for key in SEARCH_SPACE:
        if key.startswith(("motion.", "sensor.")):
            assert off[f"dataset.{key}"] == cand[key]
    on = replay_config({**cand, "heading_bias": True, "error": "invariant"}, ODOMETRY, {"range_offset": 0.1})
    assert on["dataset.heading_bias.walk"] == cand["heading_bias.walk"] and on["dataset.range_offset"] == 0.1
    assert on["dataset.error"] == "invariant" and "dataset.range_bearing_sq" not in on


def test_rounding_costs_little_by_the_rule() -> None:
    scores = np.array([[0.31, 0.2, 1.0, 0.0], [0.2, 0.1, 1.0, 0.0]])  # worst log 0.31; one log >= 0.3
    assert rounding_costs_little(scores, [0.30, 0.0], "worst")
    assert not rounding_costs_little(scores, [0.29, 0.0], "worst")
    assert rounding_costs_little(scores, [1.0, 0.26], "targets")  # median of max(pose, lm) 0.255
    assert not rounding_costs_little(scores, [0.0, 0.26], "targets")  # one more log misses the target


def test_tables_show_folds_settings_and_overrides() -> None:
    res = _result(0.4, "invariant")
    md = tables(res, ["d6 Robot1", "d7 Robot3"])
    assert "| d6 Robot1 | 0.400 | 0.100 | 0.400 | 2.000 | 0.400 |" in md
    assert "| `odometry_delay [s]` | 0.12 | 0.12 | 0.12 | 0.12 |" in md
    assert "| `range_offset` | - | - | - | - |" in md and "| `error` | invariant | invariant |" in md
    assert "ranges 0.400-0.500 m (median 0.450)" in md
    overrides = md.strip().splitlines()[-1].split()
    assert "dataset.error=invariant" in overrides and "dataset.odometry_scale=[1.01,0.97]" in overrides


def test_protocol_merges_finished_runs_into_files(tmp_path: Path) -> None:
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text(json.dumps(_result(0.4, "additive")))
    b.write_text(json.dumps(_result(0.3, "invariant")))
    out = tmp_path / "out"
    out.mkdir()
    res, md = protocol(ReplayLoloConfig(merge=[str(a), str(b)]), out)
    assert res["merged_from"] == [str(a), str(b)] and res["num_candidates"] == 14
    # fold 0 trains on log 1, where both score 0.2 (a tie: the earlier run); b is better on log 0
    assert [f["source"] for f in res["folds"]] == [str(a), str(b), str(b)]
    assert json.loads((out / "results.json").read_text())["defaults"]["error"] == "invariant"
    assert (out / "lolo.md").read_text() == md and not (out / "scores.npz").exists()
    assert merge_runs([json.loads(a.read_text())], ["a"])["folds"][0]["source"] == "a"
    with pytest.raises(ValueError, match=r"^merge: no such results.json: .*missing.json$"):
        protocol(ReplayLoloConfig(merge=[str(tmp_path / "missing.json")]), out)


def test_reuse_refuses_a_directory_without_the_run_files(tmp_path: Path) -> None:
    (tmp_path / ".hydra").mkdir()
    (tmp_path / ".hydra" / "config.yaml").write_text("stage1: 2\nseed: 0\n")
    with pytest.raises(ValueError, match=r"^reuse: no results.json in "):
        reused_stage1([str(tmp_path)], [("/d6", "Robot1"), ("/d7", "Robot1")])
