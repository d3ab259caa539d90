"""The pre-registered calibration (docs/calibration.md): design, objective, selection rule, the script."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from torchslam import calibration as cal
from torchslam.config import build

ROOT = Path(__file__).resolve().parents[1]
TINY = [
    "psdp.num_actions=4",
    "world.num_landmarks=3",
    "calibrate.worlds=1",
    "calibrate.jobs=1",
    "calibrate.horizon=2",
    "calibrate.top=2",
    "calibrate.screen={seed:2,one_step_states:4,one_step_draws:2,multi_step_states:4,multi_step_draws:2}",
    "calibrate.confirm={seed:3,one_step_states:4,one_step_draws:2,multi_step_states:4,multi_step_draws:2}",
]


def test_design_is_a_balanced_seeded_latin_hypercube():
    worlds = cal.design(64, seed=20261215)
    assert len(worlds) == 64 and worlds == cal.design(64, seed=20261215)
    assert worlds != cal.design(64, seed=1)
    for name, (levels, _) in cal.PARAMETERS.items():
        counts = Counter(json.dumps(w[name]) for w in worlds)
        assert len(counts) == len(levels)  # every level visited
        assert max(counts.values()) - min(counts.values()) <= 1, name  # equally often
    # the columns are shuffled independently: not every world repeats one row of levels
    assert len({json.dumps(w) for w in worlds}) == 64


def test_overrides_compose_into_a_config_that_builds(compose_config):
    cfg = compose_config("calibrate", [])
    from torchslam.calibration_stages import world_config

    for world in (*cal.ANCHORS.values(), *cal.design(6, seed=0)):
        c = OmegaConf.to_object(world_config(cfg, world))
        job = build.Training(c)
        o = cal.overrides(world)
        assert c.sensor.max_range == o["sensor.max_range"] and c.controller.dt == o["controller.dt"]
        assert list(c.actions.arrival_angle) == o["actions.arrival_angle"]
        assert job.learner().actions.shape[0] == c.psdp.num_actions
    # today's world is today's config: the overrides change nothing
    base = OmegaConf.to_container(
        compose_config(
            "calibrate",
            ["sensor=short_range", "noise=short_range", "controller=short_range", "actions=short_range"],
        )
    )
    today = OmegaConf.to_container(world_config(compose_config("calibrate", []), cal.TODAY))
    for group in ("sensor", "noise", "controller", "actions"):
        assert today[group] == base[group]


def test_a_level_outside_the_family_is_refused():
    with pytest.raises(ValueError, match=r"world.max_range: 7.0 is not one of the levels"):
        cal.overrides({**cal.TODAY, "max_range": 7.0})
    with pytest.raises(ValueError, match="world: want the parameters"):
        cal.change({"max_range": 6.0})


def test_change_counts_parameters_then_log_distance():
    assert cal.change(cal.TODAY) == (0, 0.0)
    n, d = cal.change({**cal.TODAY, "max_range": 15.0})
    assert n == 1 and d == pytest.approx(math.log(2.5))
    n, d = cal.change({**cal.TODAY, "sensor_noise": ("proportional", 0.1)})
    assert (n, d) == (1, 1.0)
    n, d = cal.change({**cal.TODAY, "sensor_noise": ["constant", 1.0], "dt": 0.2})  # JSON lists too
    assert n == 2 and d == pytest.approx(math.log(10) + math.log(2.5))


def test_objective_is_the_largest_relative_shortfall():
    s = cal.objective({"a": 0.98, "a_map": 0.98, "c": 0.65}, {"a": 10, "a_map": 10, "c": 10})
    assert s.J == pytest.approx(0.0)
    s = cal.objective({"a": 0.90, "a_map": 0.97, "c": 0.52}, {"a": 400, "a_map": 400, "c": 100})
    assert s.term == "c" and s.J == pytest.approx(0.2)
    assert s.se == pytest.approx(math.sqrt(0.52 * 0.48 / 100) / 0.65)
    assert s.shortfalls["a"] == pytest.approx(0.08 / 0.98)


def test_select_breaks_ties_by_least_change():
    far = {**cal.TODAY, "max_range": 50.0, "sigma_theta": 0.1}
    near = {**cal.TODAY, "max_range": 15.0}
    rows = {
        "far": {"J": 0.10, "se": 0.02, "world": far},
        "near": {"J": 0.13, "se": 0.02, "world": near},  # within 2 sqrt(2) 0.02 = 0.057 of the best
        "today": {"J": 0.40, "se": 0.02, "world": cal.TODAY},  # far behind: not tied
    }
    chosen, tied = cal.select(rows)
    assert chosen == "near" and tied == ["far", "near"]
    rows["near"]["J"] = 0.20  # now out of the tie
    assert cal.select(rows) == ("far", ["far"])


def test_script_screens_resumes_and_confirms(compose_config, tmp_path):
    from torchslam.calibration_stages import calibrate, frontier

    cfg = compose_config("calibrate", TINY)
    run = tmp_path / "screen"
    out = calibrate(cfg, run)
    assert set(out["worlds"]) == {"today", "full_range", "w00"}
    for row in out["worlds"].values():
        for k in ("a", "a_map", "c"):
            assert 0.0 <= row["bounds"][k] <= 1.0
        assert row["J"] == pytest.approx(cal.objective(row["bounds"], row["pairs"]).J)
        assert row["pairs"] == {"a": 4, "a_map": 4, "c": 4}
    table = frontier(out)
    assert table.count("\n") == 4 and "| today | (none) |" in table
    # a rerun in the same directory scores nothing again: the saved worlds are read back
    (run / "worlds" / "w00.json").write_text(json.dumps({**out["worlds"]["w00"], "J": -1.0}))
    again = calibrate(cfg, run)
    assert again["worlds"]["w00"]["J"] == -1.0 and again["worlds"]["today"] == out["worlds"]["today"]
    (run / "worlds" / "w00.json").write_text(json.dumps(out["worlds"]["w00"]))
    (run / "screen.json").write_text(json.dumps(out))
    # stage 2 re-scores the top 2 on fresh states and applies the rule
    conf = compose_config("calibrate", [*TINY, "calibrate.stage=confirm", f"calibrate.screen_dir={run}"])
    res = calibrate(conf, tmp_path / "confirm")
    top2 = sorted(out["worlds"], key=lambda k: (out["worlds"][k]["J"], k))[:2]
    assert sorted(res["worlds"]) == sorted(top2)
    assert res["chosen"] in top2 and res["chosen_overrides"] == res["worlds"][res["chosen"]]["overrides"]
    assert all(r["fidelity"]["seed"] == 3 for r in res["worlds"].values())


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (
            ["calibrate.stage=screenn"],
            "calibrate.stage: must be one of ('screen', 'confirm', 'landmarks'), got 'screenn'",
        ),
        (["calibrate.stage=confirm"], "calibrate.screen_dir: stage confirm needs the stage-1 run directory"),
        (["calibrate.screen.seed=1"], "calibrate.screen.seed: 1 is the training or the evaluation seed"),
        (["calibrate.confirm.one_step_draws=1"], "calibrate.confirm.one_step_draws: must be an integer >= 2"),
        (["calibrate.jobs=0"], "calibrate.jobs: must be an integer >= 1"),
    ],
)
def test_bad_input_names_the_key(overrides, message, compose_config, tmp_path):
    from torchslam.calibration_stages import calibrate

    with pytest.raises(build.ConfigError, match="^" + message.replace("(", r"\(").replace(")", r"\)")):
        calibrate(compose_config("calibrate", [*TINY, *overrides]), tmp_path)


def test_script_end_to_end(tmp_path):
    run = tmp_path / "run"
    r = subprocess.run(
        [sys.executable, "train/calibrate.py", *TINY, "calibrate.jobs=2", f"hydra.run.dir={run}"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads((run / "screen.json").read_text())
    assert len(out["worlds"]) == 3 and (run / "frontier.md").read_text().startswith("| world |")
    assert sorted(p.name for p in (run / "worlds").iterdir()) == ["full_range.json", "today.json", "w00.json"]


def test_select_level_prefers_the_default_among_tied_levels():
    assert cal.select_level({5: 0.900, 10: 0.895, 20: 0.70}, pairs=3200) == (10, [5, 10])
    assert cal.select_level({5: 0.95, 10: 0.80, 20: 0.949}, pairs=3200) == (5, [5, 20])
    assert cal.select_level({5: 0.6, 10: 0.6}, pairs=10, default=5) == (5, [5, 10])
    with pytest.raises(ValueError, match="pairs: must be >= 1, got 0"):
        cal.select_level({5: 0.5}, pairs=0)


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (
            ["calibrate.stage=landmarks"],
            "calibrate.confirm_dir: stage landmarks needs the stage-2 run directory",
        ),
        (
            ["calibrate.stage=landmarks", "calibrate.confirm_dir=nowhere"],
            "calibrate.confirm_dir: no confirm.json in nowhere",
        ),
        (
            ["calibrate.landmarks.seed=0"],
            "calibrate.landmarks.seed: 0 is the training or the evaluation seed",
        ),
        (
            ["calibrate.landmarks.default=7"],
            r"calibrate.landmarks.default: 7 is not one of the levels \[5, 10, 20\]",
        ),
        (["calibrate.landmarks.levels=[]"], r"calibrate.landmarks.levels: want integers >= 1, got \[\]"),
        (["calibrate.landmarks.states=1"], "calibrate.landmarks.states: must be an integer >= 2, got 1"),
    ],
)
def test_landmarks_stage_bad_input_names_the_key(overrides, message, compose_config, tmp_path):
    from torchslam.calibration_stages import calibrate

    with pytest.raises(build.ConfigError, match="^" + message):
        calibrate(compose_config("calibrate", [*TINY, *overrides]), tmp_path)


@pytest.mark.slow
def test_landmarks_stage_trains_scores_and_resumes(compose_config, tmp_path):
    """Stage 3 on a tiny budget: one training run and one score per level, then a rerun reads them back."""
    from torchslam.calibration_stages import calibrate, frontier

    confirm = tmp_path / "confirm"
    confirm.mkdir()
    world = {**cal.TODAY, "max_range": 10.0, "dt": 1.0}
    (confirm / "confirm.json").write_text(
        json.dumps({"chosen": "wX", "chosen_overrides": cal.overrides(world)})
    )
    tiny = [
        "calibrate.stage=landmarks",
        f"calibrate.confirm_dir={confirm}",
        "calibrate.landmarks.levels=[2,3]",
        "calibrate.landmarks.default=3",
        "calibrate.landmarks.score_landmarks=3",
        "calibrate.landmarks.states=4",
        "calibrate.landmarks.draws=2",
        "calibrate.landmarks.train=['horizon=1','psdp.m1=6','psdp.num_actions=4','psdp.cv_folds=2','num_threads=1']",
    ]
    run = tmp_path / "run"
    out = calibrate(compose_config("calibrate", [*TINY, *tiny]), run)
    assert sorted(out["levels"]) == ["2", "3"] and out["pairs"] == 8
    assert out["chosen"] in (2, 3) and out["chosen"] in out["tied"]
    for level in (2, 3):
        cfg = OmegaConf.load(run / f"L0{level}" / "train" / "config.yaml")
        assert cfg.world.num_landmarks == level and cfg.sensor.max_range == 10.0 and cfg.controller.dt == 1.0
        score = json.loads((run / f"L0{level}" / "score" / "bounds.json").read_text())["config"]
        assert score["world"]["num_landmarks"] == 3 and score["seed"] == 4
        assert score["bounds"]["checkpoint"] == str(run / f"L0{level}" / "train")
        assert 0.0 <= out["levels"][str(level)]["pose"] <= 1.0
    assert "| 3" in frontier(out)
    # a rerun reads every level back instead of training again
    (run / "L02" / "score" / "bounds.json").write_text(
        json.dumps({**json.loads((run / "L02" / "score" / "bounds.json").read_text()), "policy": 0.0})
    )
    again = calibrate(compose_config("calibrate", [*TINY, *tiny]), run)
    assert again["levels"]["2"]["pose"] == 0.0 and again["levels"]["3"] == out["levels"]["3"]
