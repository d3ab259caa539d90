"""PPO on the environment (torchslam.rl.sb3, torchslam.rl.export, train/ppo.py): the SB3 adapter's
reset semantics and leg accounting, the exported Policy acting as the SB3 model, a 512-leg run that
trains, is interrupted, resumes, exports, and that load_policy and train/evaluate.py take."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

pytest.importorskip("gymnasium", reason="the [rl] extra (gymnasium) is not installed")
pytest.importorskip("stable_baselines3", reason="the [rl] extra (stable-baselines3) is not installed")

import torchslam  # noqa: E402
from torchslam.rl import make_vector  # noqa: E402
from torchslam.rl.sb3 import SB3VecEnv  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SMALL = {"world": {"num_landmarks": 4}}
TINY = [
    "ppo.total_legs=512",
    "ppo.n_envs=16",
    "ppo.n_steps=8",
    "ppo.batch_size=64",
    "ppo.n_epochs=2",
    "ppo.net_arch=[16]",
    "ppo.checkpoint_every=256",
    "world.num_landmarks=4",
    "example_episodes=0",
]


def test_adapter_resets_a_finished_copy_at_once_and_counts_one_leg_per_timestep():
    venv = SB3VecEnv(make_vector(3, horizon=2, **SMALL), seed=4)
    obs = venv.reset()
    assert obs.shape == (3, 5) and (obs[:, -1] == 0).all()
    a = np.zeros((3, 3), dtype=np.float32)
    obs1, r1, d1, i1 = venv.step(a)
    assert not d1.any() and (obs1[:, -1] == 0.5).all() and "terminal_observation" not in i1[0]
    obs2, r2, d2, i2 = venv.step(a)
    assert d2.all() and venv.legs == 6  # two legs of three copies, no autoreset step in between
    for i in range(3):
        assert i2[i]["terminal_observation"][-1] == 1.0 and not i2[i]["TimeLimit.truncated"]
        assert i2[i]["episode"]["l"] == 2
        assert i2[i]["episode"]["r"] == pytest.approx(float(r1[i]) + float(r2[i]), rel=1e-5)
        assert set(i2[i]) >= {"reached", "pose_trace", "leg"}
    assert (obs2[:, -1] == 0).all()  # the new episodes' first observations
    obs3, _, d3, _ = venv.step(a)
    assert not d3.any() and venv.legs == 9 and (obs3[:, -1] == 0.5).all()
    assert venv.get_attr("legs") == [9, 9, 9] and venv.env_is_wrapped(object) == [False] * 3


@pytest.mark.parametrize("action", ["box", "discrete"])
def test_exported_policy_acts_as_the_sb3_model(action):
    """The Policy made of the SB3 actor gives, on the environment's own states, the spline actions the
    environment executes for ``model.predict(obs, deterministic=True)``, at every leg."""
    from torchslam.config import build
    from torchslam.config.ppo import PPORunConfig
    from torchslam.rl.training import PPOTraining

    cfg = PPORunConfig(horizon=2)
    cfg.env.action, cfg.world.num_landmarks, cfg.ppo.n_envs, cfg.ppo.net_arch = action, 4, 8, [8, 8]
    cfg.ppo.batch_size = 64
    job = PPOTraining(cfg)
    venv = job.vec_env(seed=1)
    model = job.model(venv)
    with torch.no_grad():  # away from the initial (near-zero) output layer
        for p in model.policy.parameters():
            p.add_(torch.randn_like(p) * 0.5)
    policy = job.policy(model, venv.env)
    obs = venv.reset()
    env = venv.env
    for t in (1, 2):
        ref, _ = model.predict(obs, deterministic=True)
        want = env.spline_actions(ref)
        got = policy.act(t, env.states.belief.pose, env.states.waypoints)
        assert torch.allclose(got.double(), want.double(), rtol=1e-4, atol=1e-4)
        obs, *_ = venv.step(ref)
    with pytest.raises(build.ConfigError, match="^env.observation: train/ppo.py exports a Policy"):
        cfg.env.observation = "belief"
        PPOTraining(cfg)


def _train(compose_config, run_dir, extra=()):
    from train.ppo import train

    return train(compose_config("ppo", [*TINY, *extra]), run_dir)


def test_ppo_run_trains_resumes_after_an_interrupt_exports_and_evaluates(
    compose_config, tmp_path, monkeypatch, capsys
):
    import torchslam.rl.training as training

    calls = {"n": 0}
    real = training.save_checkpoint

    def interrupt(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    run = tmp_path / "run"
    monkeypatch.setattr(training, "save_checkpoint", interrupt)
    with pytest.raises(KeyboardInterrupt):
        _train(compose_config, run)
    monkeypatch.setattr(training, "save_checkpoint", real)
    m = json.loads((run / "policy" / "manifest.json").read_text())
    assert not m["complete"] and m["simulated_legs"] == 256 and m["trainer_state"]["timesteps"] == 256
    _train(compose_config, run, ["resume=true"])
    m = json.loads((run / "policy" / "manifest.json").read_text())
    assert m["complete"] and m["simulated_legs"] == 512 and m["trainer_state"]["timesteps"] == 512
    assert m["policy"] == "ppo_box" and m["num_actions"] == 0 and len(m["resumed"]) == 1
    assert m["steps"]["1"]["classifier"]["kind"] == "rl_mlp"
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    tags = set()
    for f in (run / "tb").iterdir():
        ea = EventAccumulator(str(f))
        ea.Reload()
        tags |= set(ea.Tags()["scalars"])
    assert {"rollout/ep_rew_mean", "train/loss", "slam/reached"} <= tags
    pol = torchslam.load_policy(run)
    a = pol.act(1, torch.zeros(5, 3), torch.rand(5, 1, 2) * 10)
    lo, hi = torch.tensor([0.05, -0.75 * np.pi, 0.05]), torch.tensor([2.5, 0.75 * np.pi, 2.5])
    assert a.shape == (5, 3) and bool(((a >= lo - 1e-6) & (a <= hi + 1e-6)).all())
    from train.evaluate import run as evaluate

    metrics = evaluate(
        compose_config(
            "evaluate", [f"checkpoint={run}", "eval.trials=3", "eval.waypoints=2", "plot.enabled=false"]
        ),
        tmp_path / "ev",
    )
    assert metrics["sides"]["rl"]["policy"] == "ppo_box" and 0 <= metrics["win_rate"]["pose_trace"] <= 1
    # against a baseline (itself here): benchmarks/learner_table.py puts the evaluations in one table
    evaluate(
        compose_config(
            "evaluate",
            [
                f"checkpoint={run}",
                f"baseline={run}",
                "eval.trials=3",
                "eval.waypoints=1",
                "plot.enabled=false",
            ],
        ),
        tmp_path / "ev2",
    )
    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    import importlib
    from unittest import mock

    with mock.patch.object(sys, "argv", ["learner_table.py", str(tmp_path / "ev2")]):
        importlib.import_module("learner_table").main()
    table = capsys.readouterr().out
    assert (
        "| ppo_box (`ev2`) |" in table and "| +0.0000 ± 0.0000 | 0.000 | 1 | " in table and "| 512 |" in table
    )
    # a complete run is not trained again
    _train(compose_config, run, ["resume=true"])
    assert json.loads((run / "policy" / "manifest.json").read_text())["simulated_legs"] == 512


def test_discrete_run_exports_labels_into_psdp_action_set(compose_config, tmp_path):
    run = tmp_path / "d"
    _train(compose_config, run, ["env.action=discrete", "ppo.total_legs=128", "horizon=2"])
    m = json.loads((run / "policy" / "manifest.json").read_text())
    assert m["policy"] == "ppo_discrete" and m["num_actions"] == 160 and m["simulated_legs"] == 128
    pol = torchslam.load_policy(run, dtype=torch.float64)
    labels = pol.labels(2, torch.zeros(4, 3, dtype=torch.float64), torch.rand(4, 2, 2, dtype=torch.float64))
    assert labels.shape == (4,) and bool(((labels >= 0) & (labels < 160)).all())
    acts = pol.act(2, torch.zeros(4, 3, dtype=torch.float64), torch.ones(4, 2, 2, dtype=torch.float64))
    assert torch.equal(
        acts, pol.actions[pol.labels(2, torch.zeros(4, 3).double(), torch.ones(4, 2, 2).double())]
    )


def test_psdp_budget_is_the_default_leg_count(compose_config):
    from omegaconf import OmegaConf

    from torchslam.rl.training import PPOTraining, psdp_legs

    assert psdp_legs(1) == 161_000 and psdp_legs(4) == 1_610_000
    job = PPOTraining(OmegaConf.to_object(compose_config("ppo", ["horizon=4"])))
    assert job.total_legs == 1_610_000


def test_script_end_to_end(tmp_path):
    """The one subprocess run of train/ppo.py."""
    env = dict(os.environ, HYDRA_FULL_ERROR="0")
    r = subprocess.run(
        [
            sys.executable,
            str(ROOT / "train" / "ppo.py"),
            *TINY,
            "ppo.total_legs=128",
            f"hydra.run.dir={tmp_path}",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    assert "torchslam.load_policy" in r.stdout + r.stderr


def test_script_bad_value_is_one_line(tmp_path, run_script, capsys):
    """The script's refusal, in-process: exit status 2, one line naming the key, no run directory."""
    assert run_script("train/ppo.py", ["ppo.n_envs=0", f"hydra.run.dir={tmp_path / 'bad'}"]) == 2
    assert capsys.readouterr().err.strip() == "error: ppo.n_envs: must be an integer >= 1, got 0"
    assert not (tmp_path / "bad").exists()
