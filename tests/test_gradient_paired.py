"""The gradient actor's paired term against a reference policy (``gradient.paired_weight``): the term on
common random numbers, its ties, its gradient, its cost, and the refusals."""

from __future__ import annotations

import dataclasses
import json

import pytest
import torch
from test_gradient_distill import FIT, GRAD, P0, _learner, _policy, psdp_run  # noqa: F401 (a fixture)

from torchslam import MotionModel, RangeBearingSensor
from torchslam.gradient import (
    GradientLearner,
    GradientSettings,
    PolicyStep,
    episode_return,
    paired_gain,
)
from torchslam.noise import derive_seed
from torchslam.policy import ConstantClassifier, Policy
from torchslam.rollout import Simulator
from torchslam.runs import run_legs

F64 = torch.float64


def _sim() -> Simulator:
    return Simulator(MotionModel(0.05, 0.3), RangeBearingSensor(max_range=6.0))


SETTINGS = GradientSettings(horizon=2, hidden=(16,), seed=7, batch=24, validation_states=16)


def _plain() -> GradientLearner:
    return GradientLearner(_sim(), SETTINGS, pose_cov=P0, dtype=F64)


def _paired(reference: Policy, weight: float = 1.5, tau: float = 0.05) -> GradientLearner:
    s = dataclasses.replace(SETTINGS, paired_weight=weight, paired_temperature=tau)
    return GradientLearner(_sim(), s, pose_cov=P0, dtype=F64, reference=reference)


def test_paired_term_is_the_sigmoid_of_the_reference_on_the_same_states_and_noise():
    """The paired objective minus the plain one is ``w sigmoid((log u_ref - log u) / tau)`` of the two
    final uncertainties, the reference driven on the iteration's own states and noise (a separate
    :func:`episode_return` of the reference's steps reproduces its finals)."""
    plain = _plain()
    reference = _policy(_learner())
    learner = _paired(reference)
    actors = plain.make_actors()
    s = learner.settings
    ret, info = learner.objective(actors, 3)
    base, binfo = plain.objective(actors, 3)
    states = learner.states(s.batch, (s.seed, "grad", 3))
    _, rinfo = episode_return(
        learner.train_sim,
        [PolicyStep(reference, t) for t in (1, 2)],
        states,
        noise_seed=derive_seed(s.seed, "grad-noise", 3),
        world=s.world,
    )
    ref = rinfo["final"]
    expect = 1.5 * torch.sigmoid((ref.log() - binfo["final"].log()) / 0.05)
    torch.testing.assert_close(ret - base, expect, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(expect, paired_gain(binfo["final"], ref, 1.5, 0.05))
    assert info["paired_win"] == pytest.approx(float((binfo["final"] < ref).double().mean()))
    assert 0 < info["paired_win"] < 1  # the random actors win some states and lose others
    # the reference's own actions, recorded as the legs were driven, are the policy's decisions
    torch.testing.assert_close(rinfo["actions"][0], reference.act(1, states.belief.pose, states.waypoints))


def test_a_reference_equal_to_the_actors_ties_every_state_and_adds_half_the_weight():
    """Against itself (the actors as a Policy) every state ties: the term adds ``w / 2`` (to rounding: the
    reference runs without a graph), and its gradient is the sigmoid's steepest, ``w / (4 tau)`` times the
    gradient of ``-mean(log u_{T+1})``."""
    plain = _plain()
    actors = plain.make_actors()
    w, tau = 2.0, 0.05
    learner = _paired(Policy(actors, torch.zeros(0, 3, dtype=F64)), weight=w, tau=tau)
    ret, _ = learner.objective(actors, 0)
    base, info = plain.objective(actors, 0)
    torch.testing.assert_close(ret - base, torch.full_like(ret, w / 2), rtol=0, atol=1e-9)

    def grad(x):
        for a in actors:
            a.zero_grad(set_to_none=True)
        x.backward()
        return torch.cat([p.grad.flatten() for a in actors for p in a.parameters()])

    g_paired = grad(ret.mean())
    base, info = plain.objective(actors, 0)
    g_plain = grad(base.mean())
    _, info = plain.objective(actors, 0)
    g_log = grad(-info["final"].log().mean())
    torch.testing.assert_close(g_paired, g_plain + w / (4 * tau) * g_log, rtol=1e-6, atol=1e-9)
    assert learner.validate(actors) == pytest.approx(plain.validate(actors) + w / 2, abs=1e-9)


def test_the_paired_term_moves_the_gradient_toward_the_states_it_can_still_win():
    """With a constant reference, the paired objective's gradient differs from the plain one's."""
    plain = _plain()
    actions = _policy(_learner()).actions
    reference = Policy([ConstantClassifier(2), ConstantClassifier(5)], actions)
    learner = _paired(reference, weight=5.0, tau=0.02)
    actors = plain.make_actors()
    ret, info = learner.objective(actors, 1)
    (-ret.mean()).backward()
    g_paired = [p.grad.clone() for a in actors for p in a.parameters()]
    for a in actors:
        a.zero_grad(set_to_none=True)
    plain.objective(actors, 1)[0].mean().neg().backward()
    g_plain = [p.grad.clone() for a in actors for p in a.parameters()]
    assert any(not torch.allclose(a, b) for a, b in zip(g_paired, g_plain))


def test_paired_settings_refusals_and_legs():
    base = dict(horizon=2, batch=10, iterations=6, validation_states=4, validate_every=2)
    with pytest.raises(ValueError, match=r"^paired_weight: must be finite and >= 0, got -1"):
        GradientSettings(**base, paired_weight=-1.0)
    with pytest.raises(ValueError, match=r"^paired_temperature: must be finite and > 0, got 0"):
        GradientSettings(**base, paired_weight=1.0, paired_temperature=0.0)
    with pytest.raises(ValueError, match=r"^paired_temperature: applies to paired_weight > 0 only"):
        GradientSettings(**base, paired_temperature=0.1)
    with pytest.raises(ValueError, match=r"^paired_weight: applies to the pathwise estimator only"):
        GradientSettings(**base, paired_weight=1.0, estimator="zeroth_order", objective="return")
    with pytest.raises(ValueError, match=r"^paired_weight: the paired term needs a reference policy"):
        GradientLearner(_sim(), GradientSettings(**base, paired_weight=1.0), pose_cov=P0)
    plain, paired = GradientSettings(**base), GradientSettings(**base, paired_weight=1.0)
    # 6 iterations x 10 states x 2 legs, 4 validations (the start, 2, 4, 6) x 4 states x 2 legs;
    # the reference: the 6 batches again, and the validation states once
    assert plain.simulated_legs() == 120 + 32
    assert paired.simulated_legs() == 120 + 32 + 120 + 8
    assert paired.simulated_legs(2) == 40 + 16 + 40 + 8


def test_paired_run_refuses_without_init_policy_and_counts_the_reference(compose_config, psdp_run, tmp_path):  # noqa: F811
    """``train/gradient.py gradient.paired_weight=...``: one line naming the key without a reference; with
    ``gradient.init_policy`` a tiny run trains, logs its paired win rate and counts the reference's legs."""
    from torchslam.config import build
    from train.gradient import train

    with pytest.raises(
        build.ConfigError,
        match=r"^gradient.paired_weight: the paired term compares against gradient.init_policy",
    ):
        train(compose_config("gradient", [*GRAD, "gradient.paired_weight=1"]), tmp_path / "no")
    run = tmp_path / "paired"
    train(
        compose_config(
            "gradient",
            [
                *GRAD,
                *FIT,
                f"gradient.init_policy={psdp_run}",
                "gradient.paired_weight=1",
                "gradient.paired_temperature=0.05",
            ],
        ),
        run,
    )
    m = json.loads((run / "policy" / "manifest.json").read_text())
    s = GradientSettings(horizon=2, iterations=4, batch=6, validation_states=6, validate_every=2)
    assert m["complete"] and m["simulated_legs"] == s.simulated_legs() + 4 * 6 * 2 + 6 * 2
    assert run_legs(m) == m["simulated_legs"] + m["init_policy"]["simulated_legs"]
