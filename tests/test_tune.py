"""The tuner (torchslam.tuning, train/tune.py): the search space's checks, three trials and a resumed
study, and the leg accounting of every learner (the legs a run's manifest reports = the legs the
simulator ran, counted at Simulator.leg)."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from torchslam.rollout import Simulator
from torchslam.runs import read_manifest, run_legs
from torchslam.tuning import parse_space

ROOT = Path(__file__).resolve().parents[1]
PPO_TINY = [
    "ppo.total_legs=256",
    "ppo.n_envs=16",
    "ppo.n_steps=8",
    "ppo.batch_size=64",
    "ppo.n_epochs=2",
    "ppo.net_arch=[8]",
    "ppo.checkpoint_every=128",
    "world.num_landmarks=4",
    "example_episodes=0",
]
PSDP_TINY = ["psdp.m1=12", "psdp.num_actions=6", "psdp.cv_folds=0", "horizon=2", "example_episodes=0"]
GRAD_TINY = [
    "gradient.iterations=3",
    "gradient.batch=5",
    "gradient.validation_states=4",
    "gradient.validate_every=2",
    "gradient.hidden=[4]",
    "horizon=2",
    "example_episodes=0",
]


def test_space_refuses_frozen_keys_and_bad_ranges():
    ok = parse_space({"ppo.learning_rate": {"type": "float", "low": 1e-4, "high": 1e-3, "log": True}}, "ppo")
    assert ok[0].key == "ppo.learning_rate" and ok[0].log
    for space, needle in [
        (
            {"world.size": {"type": "float", "low": 1, "high": 2}},
            "space.world.size: world defines the objective",
        ),
        ({"seed": {"type": "int", "low": 0, "high": 3}}, "space.seed: seed defines the objective"),
        ({"ppo.lr": {"type": "uniform"}}, "space.ppo.lr.type: must be one of"),
        (
            {"ppo.lr": {"type": "float", "low": 0.0, "high": 1.0, "log": True}},
            "space.ppo.lr.low: must be > 0",
        ),
        ({"ppo.lr": {"type": "float", "low": 2.0, "high": 1.0}}, "space.ppo.lr: need finite low <= high"),
        ({}, "space: empty"),
    ]:
        with pytest.raises(ValueError) as e:
            parse_space(space, "ppo")
        assert str(e.value).startswith(needle), str(e.value)


@pytest.mark.parametrize(
    "script,tiny",
    [("psdp", PSDP_TINY), ("gradient", GRAD_TINY), ("ppo", PPO_TINY)],
)
def test_every_learner_counts_the_legs_it_simulates(script, tiny, compose_config, tmp_path, monkeypatch):
    if script == "ppo":
        pytest.importorskip("stable_baselines3", reason="the [rl] extra is not installed")
    import importlib

    counted = {"legs": 0}
    real = Simulator.leg

    def leg(self, **kw):
        counted["legs"] += int(kw["true_pose"].shape[0])
        return real(self, **kw)

    monkeypatch.setattr(Simulator, "leg", leg)
    train = importlib.import_module(f"train.{script}").train
    train(compose_config(script, tiny), tmp_path / "run")
    assert run_legs(read_manifest(tmp_path / "run")[1]) == counted["legs"] > 0


def test_validation_return_reads_each_steps_own_features(compose_config, tmp_path):
    """A PSDP policy over the waypoints still to come (``psdp.features=remaining``, the default): its step
    2 reads fewer columns than the episode's features; the tuner scores it by ``Policy.act`` (it raised a
    shape error when the classifiers were fed every waypoint's features)."""
    from torchslam.runs import Checkpoint
    from train.psdp import train
    from train.tune import scorer

    cfg = compose_config("psdp", PSDP_TINY)
    train(cfg, tmp_path / "run")
    policy = Checkpoint.open(tmp_path / "run").policy
    assert [c.input_width for c in policy.classifiers] == [4, 2]
    score, horizon = scorer(cfg, states=6)
    value = score(policy)
    assert horizon == 2 and math.isfinite(value) and value == score(policy)  # seeded states and noise


def _tune(compose_config, run_dir, extra=()):
    from train.tune import tune

    cfg = compose_config(
        "tune",
        [
            "script=ppo",
            "trials=3",
            "startup_trials=1",
            "validation_states=8",
            "overrides=[" + ",".join(f'"{o}"' for o in PPO_TINY) + "]",
            *extra,
        ],
    )
    return tune(cfg, run_dir)


def test_three_trials_then_the_study_resumes(compose_config, tmp_path, monkeypatch):
    pytest.importorskip("optuna", reason="the [tune] extra is not installed")
    pytest.importorskip("stable_baselines3", reason="the [rl] extra is not installed")
    import train.ppo as ppo_script

    study = tmp_path / "study"
    real, calls = ppo_script.train, {"n": 0}

    def interrupt(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(ppo_script, "train", interrupt)
    with pytest.raises(KeyboardInterrupt):
        _tune(compose_config, study, ["pruner=none"])
    monkeypatch.setattr(ppo_script, "train", real)
    assert (study / "study.db").is_file() and not (study / "study.json").exists()
    from torchslam.config.build import ConfigError

    with pytest.raises(ConfigError, match="^resume: .* already holds a study"):
        _tune(compose_config, study, ["pruner=none"])
    s = _tune(compose_config, study, ["pruner=none", "resume=true"])
    states = [r["state"] for r in s["trials"]]
    assert states == ["COMPLETE", "FAIL", "COMPLETE", "COMPLETE"]  # the interrupted trial is not counted
    done = [r for r in s["trials"] if r["state"] == "COMPLETE"]
    # one validation at the checkpoint after 128 legs (what the pruner sees), one of the final policy
    assert all(r["legs"] == 256 and r["validation_legs"] == 8 * 1 * 2 for r in done)
    assert s["tuning_legs"] == sum(r["legs"] + r["validation_legs"] for r in s["trials"])
    assert s["best"]["value"] == max(r["value"] for r in done)
    assert json.loads((study / "study.json").read_text()) == json.loads(json.dumps(s))
    assert len({json.dumps(r["params"], sort_keys=True) for r in done}) == 3  # the sampler moved on
    again = _tune(compose_config, study, ["pruner=none", "resume=true"])  # nothing left: the same study
    assert [r["number"] for r in again["trials"]] == [0, 1, 2, 3]


def test_script_end_to_end(tmp_path):
    """The one subprocess run of train/tune.py (one PPO trial)."""
    pytest.importorskip("optuna", reason="the [tune] extra is not installed")
    pytest.importorskip("stable_baselines3", reason="the [rl] extra is not installed")
    env = dict(os.environ, HYDRA_FULL_ERROR="0")
    base = [sys.executable, str(ROOT / "train" / "tune.py"), "trials=1", "validation_states=4"]
    overrides = "overrides=[" + ",".join(f'"{o}"' for o in PPO_TINY) + "]"
    r = subprocess.run(
        [*base, overrides, f"hydra.run.dir={tmp_path / 's'}"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    assert json.loads((tmp_path / "s" / "study.json").read_text())["trials"][0]["state"] == "COMPLETE"


def test_script_refused_space_is_one_line(tmp_path, run_script, capsys):
    """The script's refusal, in-process: exit status 2, one line naming the key, no run directory."""
    pytest.importorskip("optuna", reason="the [tune] extra is not installed")
    pytest.importorskip("stable_baselines3", reason="the [rl] extra is not installed")
    args = ["trials=1", "validation_states=4", "+space.world.size={type: float, low: 20, high: 40}"]
    assert run_script("train/tune.py", [*args, f"hydra.run.dir={tmp_path / 'bad'}"]) == 2
    assert capsys.readouterr().err.strip().startswith("error: space.world.size: world defines")
    assert not (tmp_path / "bad").exists()
