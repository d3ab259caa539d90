"""The gradient actor's warm start distilled from a PSDP policy (torchslam.gradient.distill,
``gradient.init_policy`` of train/gradient.py): the fit, the refusals, a tiny run that resumes."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from test_gradient import TINY

from torchslam import MotionModel, RangeBearingSensor
from torchslam.gradient import (
    DistillSettings,
    GradientLearner,
    GradientSettings,
    action_error,
    distill_policy,
)
from torchslam.mdp import waypoint_features
from torchslam.policy import ConstantClassifier, Policy, SplineActor, SVMClassifier
from torchslam.rollout import Simulator
from torchslam.runs import run_legs
from torchslam.spline import ActionRanges, sample_action_set

F64 = torch.float64
P0 = torch.diag(torch.tensor([0.01, 0.01, 0.0025], dtype=F64))
GRAD = [*(o for o in TINY if not o.startswith("example_episodes=")), "example_episodes=0"]  # test_gradient's
FIT = ["gradient.distill_states=64", "gradient.distill_steps=30"]
PSDP = ["horizon=2", "psdp.m1=12", "psdp.num_actions=4", "psdp.cv_folds=0", "example_episodes=0"]


def _learner(T: int = 2, seed: int = 7) -> GradientLearner:
    sim = Simulator(MotionModel(0.05, 0.3), RangeBearingSensor(max_range=6.0))
    s = GradientSettings(horizon=T, hidden=(16,), seed=seed)
    return GradientLearner(sim, s, pose_cov=P0, dtype=F64)


def _policy(learner: GradientLearner) -> Policy:
    """Step 1: an SVM over 8 actions whose label is the quadrant of the first waypoint's (range, bearing):
    a policy that varies with the state; step 2: one constant action."""
    actions = sample_action_set(8, ActionRanges(), seed=3).to(F64)
    st = learner.states(400, ("psdp-like", 1))
    X = waypoint_features(st.belief.pose, st.waypoints).numpy()
    y = (X[:, 1] > 0).astype(np.int64) + 2 * (X[:, 0] > np.median(X[:, 0]))
    return Policy([SVMClassifier(C=10, gamma=1.0).fit(X, y), ConstantClassifier(5)], actions)


def test_distillation_lowers_the_action_error_on_held_out_states():
    """Fitted on 512 training-seed states, each actor is much closer to its PSDP step on states it never
    saw (another stream than both the fit's and the recorded hold-out's) than the fresh actor (the box
    centre), and the record says so with zero simulated legs."""
    learner = _learner()
    policy = _policy(learner)
    actors, rec = distill_policy(learner, policy, DistillSettings(states=512, steps=300, lr=0.02))
    assert rec["simulated_legs"] == 0 and rec["states"] == 512 and rec["steps"] == 300
    fresh = learner.make_actors()
    st = learner.states(1024, ("unseen", 0))
    X = waypoint_features(st.belief.pose, st.waypoints)
    for t, (a, f) in enumerate(zip(actors, fresh), start=1):
        assert isinstance(a, SplineActor) and all(p.requires_grad for p in a.parameters())
        target = (policy.act(t, st.belief.pose, st.waypoints) - a.low) / (a.high - a.low)
        before, after = action_error(f, X, target), action_error(a, X, target)
        e = rec["action_rms_box_widths"][str(t)]
        assert e["holdout_before"] == pytest.approx(before, rel=0.2)
        assert after < 0.6 * before and e["holdout_after"] < 0.6 * e["holdout_before"]
    assert rec["action_rms_box_widths"]["2"]["holdout_after"] < 0.05  # a constant step: nearly exact
    # the same states and steps: the same actors (no other randomness)
    again, _ = distill_policy(learner, policy, DistillSettings(states=512, steps=300, lr=0.02))
    assert all(
        torch.equal(p, q) for a, b in zip(actors, again) for p, q in zip(a.parameters(), b.parameters())
    )


def test_distillation_refuses_another_horizon_and_continuous_steps():
    learner = _learner(T=2)
    policy = _policy(learner)
    with pytest.raises(ValueError, match="^policy: has 1 steps, the run's horizon is 2"):
        distill_policy(learner, Policy(policy.classifiers[:1], policy.actions))
    with pytest.raises(ValueError, match="^policy: has continuous steps"):
        distill_policy(learner, Policy(learner.make_actors(), torch.zeros(0, 3)))
    with pytest.raises(ValueError, match="^distill_steps: must be an integer >= 1, got 0"):
        DistillSettings(steps=0)


@pytest.fixture(scope="module")
def psdp_run(tmp_path_factory):
    """A tiny two-step PSDP-SVM run of the default world (12 states, 4 actions)."""
    from tests.conftest import _compose
    from train.psdp import train

    run = tmp_path_factory.mktemp("psdp") / "run"
    train(_compose("psdp", ["policy=svm", *PSDP]), run)
    return run


def _train(compose_config, run_dir, extra=()):
    from train.gradient import train

    return train(compose_config("gradient", [*GRAD, *extra]), run_dir)


def _job(compose_config, extra):
    from omegaconf import OmegaConf

    from torchslam.config import build

    return build.GradientTraining(OmegaConf.to_object(compose_config("gradient", [*GRAD, *extra])))


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (
            ["sensor.max_range=3.0"],
            "gradient.init_policy: {run} was trained in another world (sensor.max_range",
        ),
        (["horizon=1"], "gradient.init_policy: {run} has horizon 2, this run 1"),
        (["gradient.init_from={run}"], "gradient.init_policy: cannot be combined with gradient.init_from"),
    ],
)
def test_init_policy_refuses_another_world_horizon_or_init_from(compose_config, psdp_run, extra, needle):
    from torchslam.config import build

    extra = [e.format(run=psdp_run) for e in extra]
    with pytest.raises(build.ConfigError) as e:
        job = _job(compose_config, [f"gradient.init_policy={psdp_run}", *extra])
        job.initial_actors(job.learner(), fit=False)
    assert str(e.value).startswith(needle.format(run=psdp_run)) and "\n" not in str(e.value)


def test_init_policy_refuses_a_missing_run_a_gradient_run_and_fit_keys_without_it(compose_config, tmp_path):
    from torchslam.config import build

    missing = tmp_path / "none"
    job = _job(compose_config, [f"gradient.init_policy={missing}"])
    with pytest.raises(build.ConfigError, match=f"^gradient.init_policy: not a directory .*, got {missing}$"):
        job.initial_actors(job.learner(), fit=False)
    grad = tmp_path / "grad"
    _train(compose_config, grad, ["gradient.iterations=2"])
    job = _job(compose_config, [f"gradient.init_policy={grad}"])
    with pytest.raises(build.ConfigError, match="^gradient.init_policy: .* is a gradient run"):
        job.initial_actors(job.learner(), fit=False)
    with pytest.raises(
        build.ConfigError,
        match=r"^gradient.distill_steps: applies to gradient.init_policy.s distillation only \(none is set\)",
    ):
        _job(compose_config, ["gradient.distill_steps=5"])
    with pytest.raises(build.ConfigError, match="^gradient.distill_lr: must be finite and > 0, got 0"):
        _job(compose_config, ["gradient.init_policy=x", "gradient.distill_lr=0"])


def test_warm_started_run_records_its_fit_counts_its_source_and_resumes(
    compose_config, psdp_run, tmp_path, monkeypatch
):
    """A tiny run with ``gradient.init_policy``: its first validation is the distilled actors' (what the
    iterations must beat), its manifest holds the fit and the PSDP run's legs, which its legs count, and,
    interrupted after its first checkpoint and resumed, it ends with the uninterrupted run's files."""
    import train.gradient as script

    extra = [f"gradient.init_policy={psdp_run}", *FIT]
    full = tmp_path / "full"
    _train(compose_config, full, extra)
    m = json.loads((full / "policy" / "manifest.json").read_text())
    src = json.loads((psdp_run / "policy" / "manifest.json").read_text())
    rec = m["init_policy"]
    assert m["complete"] and rec["path"] == str(psdp_run) and rec["simulated_legs"] == run_legs(src) > 0
    assert rec["distill"]["simulated_legs"] == 0 and rec["distill"]["states"] == 64
    for t in ("1", "2"):
        e = rec["distill"]["action_rms_box_widths"][t]
        assert e["holdout_after"] < e["holdout_before"]
    assert run_legs(m) == m["simulated_legs"] + rec["simulated_legs"]
    job = _job(compose_config, extra)
    learner = job.learner()
    actors, _ = job.initial_actors(learner)
    first = m["steps"]["1"]["best_validation"]
    assert first >= learner.validate(actors) - 1e-6  # keep_best: never below the distilled start
    # interrupted at its second checkpoint, resumed: the same files (the fit is not redone on resume)
    calls, real = {"n": 0}, script.state_arrays

    def interrupt(state):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return real(state)

    part = tmp_path / "part"
    monkeypatch.setattr(script, "state_arrays", interrupt)
    with pytest.raises(KeyboardInterrupt):
        _train(compose_config, part, extra)
    monkeypatch.setattr(script, "state_arrays", real)
    fit = json.loads((part / "policy" / "manifest.json").read_text())["init_policy"]
    monkeypatch.setattr(script.build, "distill_policy", None)  # calling it on resume would fail
    _train(compose_config, part, [*extra, "resume=true"])
    for f in ("step_1.npz", "step_2.npz", "trainer_state.npz"):
        assert (part / "policy" / f).read_bytes() == (full / "policy" / f).read_bytes(), f
    assert json.loads((part / "policy" / "manifest.json").read_text())["init_policy"] == fit
