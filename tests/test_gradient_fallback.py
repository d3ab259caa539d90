"""The gradient actor's fallback to a reference policy behind the robot (``gradient.fallback_bearing``,
:class:`torchslam.policy.GatedStep`): which rows each side decides, where the gradient flows, the step
file, the learner's exact ties with the reference, the legs, and the refusals."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
import torch
from test_gradient_distill import FIT, GRAD, P0, _learner, _policy, psdp_run  # noqa: F401 (a fixture)

from torchslam import MotionModel, RangeBearingSensor
from torchslam.gradient import GradientLearner, GradientSettings, PolicyStep, episode_return
from torchslam.mdp import waypoint_features
from torchslam.noise import derive_seed
from torchslam.policy import GatedStep, Policy, SplineActor, SVMClassifier
from torchslam.policy.io import PolicyFileError, load_classifier, save_step
from torchslam.rollout import Simulator
from torchslam.runs import load_policy

F64 = torch.float64
LOW = torch.tensor([0.2, -1.0, 0.2], dtype=F64)
HIGH = torch.tensor([2.0, 1.0, 2.0], dtype=F64)


def _actor(in_dim: int = 4, seed: int = 1) -> SplineActor:
    """An actor whose output varies with its features (the last layer is not left at zero)."""
    a = SplineActor(in_dim, LOW, HIGH, hidden=(8,), seed=seed)
    with torch.no_grad():
        g = torch.Generator().manual_seed(seed)
        a.net[-1].weight.copy_(torch.randn(a.net[-1].weight.shape, generator=g, dtype=F64))
    return a


def _features(n: int = 200, seed: int = 0) -> torch.Tensor:
    """``(n, 4)`` features of two waypoints, bearings uniform over the circle."""
    g = torch.Generator().manual_seed(seed)
    r = 1 + 9 * torch.rand(n, 2, generator=g, dtype=F64)
    b = math.pi * (2 * torch.rand(n, 2, generator=g, dtype=F64) - 1)
    return torch.stack((r, b), -1).flatten(1)


def _reference(X: torch.Tensor) -> tuple[SVMClassifier, torch.Tensor]:
    """An SVM over 4 actions that reads only the first waypoint (``input_width = 2``)."""
    actions = torch.tensor([[0.3, -0.5, 0.3], [1.0, 0.0, 1.0], [1.8, 0.7, 0.5], [0.5, 0.9, 1.9]], dtype=F64)
    x = X[:, :2].numpy()
    y = (x[:, 1] > 0).astype(np.int64) + 2 * (x[:, 0] > 5)
    clf = SVMClassifier(C=10, gamma=1.0).fit(x, y)
    clf.input_width = 2
    return clf, actions


def test_gated_step_plays_the_reference_behind_and_the_actor_ahead_with_gradient_only_ahead():
    X = _features()
    actor = _actor()
    ref, actions = _reference(X)
    beta = 2.0
    step = GatedStep(actor, ref, actions, beta)
    out = step(X)
    behind = X[:, 1].abs() > beta
    assert 20 < int(behind.sum()) < 180  # both sides are exercised
    want_ref = actions[ref.predict_torch(X[:, :2])]  # the reference reads its own two columns
    torch.testing.assert_close(out[behind], want_ref[behind], rtol=0, atol=0)
    torch.testing.assert_close(out[~behind], actor(X)[~behind], rtol=0, atol=0)
    torch.testing.assert_close(step.act_torch(X), out.detach())
    # the reference's rows carry no gradient into the actor; the actor's rows do
    out[behind].sum().backward()
    assert all(p.grad is None or not p.grad.any() for p in actor.parameters())
    actor.zero_grad(set_to_none=True)
    step(X)[~behind].sum().backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in actor.parameters())
    # a larger beta hands fewer rows to the reference; pi hands none
    assert torch.equal(GatedStep(actor, ref, actions, math.pi)(X), actor(X))


@pytest.mark.parametrize("beta", [0.0, -1.0, 4.0, True, "2"])
def test_gated_step_refuses_a_bearing_outside_zero_to_pi(beta):
    ref, actions = _reference(_features())
    with pytest.raises(ValueError, match=r"^max_bearing: must be in \(0, pi\] rad, got"):
        GatedStep(_actor(), ref, actions, beta)


def test_gated_step_round_trips_through_a_step_file_and_refuses_a_tampered_one(tmp_path):
    X = _features()
    ref, actions = _reference(X)
    step = GatedStep(_actor(), ref, actions, 2.5)
    entry = save_step(tmp_path, 1, step)
    back = load_classifier(tmp_path, entry)
    assert isinstance(back, GatedStep) and back.max_bearing == 2.5
    assert back.reference.input_width == 2
    torch.testing.assert_close(back.act_torch(X), step.act_torch(X), rtol=0, atol=1e-12)
    bad = json.loads(json.dumps(entry))
    bad["classifier"]["reference"]["kind"] = "nonsense"
    with pytest.raises(
        PolicyFileError, match=r"not a valid gated policy file \(reference: unknown classifier kind"
    ):
        load_classifier(tmp_path, bad)


def _fallback(beta: float, horizon: int = 1) -> tuple[GradientLearner, Policy]:
    full = _policy(_learner(horizon))  # its first step reads the first `horizon` waypoints
    reference = Policy(full.classifiers[:horizon], full.actions)
    s = GradientSettings(
        horizon=horizon, hidden=(16,), seed=7, batch=48, validation_states=16, fallback_bearing=beta
    )
    sim = Simulator(MotionModel(0.05, 0.3), RangeBearingSensor(max_range=6.0))
    return GradientLearner(sim, s, pose_cov=P0, dtype=F64, reference=reference), reference


def test_the_learner_ties_the_reference_exactly_beyond_the_gate_and_only_there():
    """One leg on the same states and noise: every state whose next waypoint is behind ``beta`` ends with
    the reference's uncertainty (to the rounding of a differently composed batch, ~1e-12); the others with the actor's."""
    beta = 1.5
    learner, reference = _fallback(beta)
    s = learner.settings
    actors = [_actor(2, seed=3)]
    states = learner.states(s.batch, (s.seed, "grad", 0))
    kw = dict(noise_seed=derive_seed(s.seed, "grad-noise", 0), world=s.world)
    _, gated = episode_return(learner.sim, learner.steps(actors), states, **kw)
    _, ref = episode_return(learner.sim, [PolicyStep(reference, 1)], states, **kw)
    _, own = episode_return(learner.sim, actors, states, **kw)
    behind = waypoint_features(states.belief.pose, states.waypoints)[:, 1].abs() > beta
    assert 0 < int(behind.sum()) < s.batch
    torch.testing.assert_close(gated["final"][behind], ref["final"][behind], rtol=1e-9, atol=0)
    torch.testing.assert_close(gated["final"][~behind], own["final"][~behind], rtol=1e-9, atol=0)
    assert not torch.allclose(ref["final"][~behind], own["final"][~behind])
    # the objective and validation drive the gated steps; the trained policy's steps are gated
    ret, _ = learner.objective(actors, 0)
    assert ret.shape == (s.batch,)
    short = GradientLearner(
        learner.sim,
        dataclasses.replace(s, iterations=2, validate_every=1),
        pose_cov=P0,
        dtype=F64,
        reference=reference,
    )
    trained, _ = short.train()
    assert all(isinstance(c, GatedStep) and c.max_bearing == beta for c in trained.classifiers)


def _gated_zeroth_order(beta: float, **zo):
    """Iteration 0's zeroth-order estimate of a one-leg learner gated at ``beta`` (settings ``zo``, 3
    pairs), the rows the reference decides, and ``plain(shaping)``: the ungated estimate of the same
    actor on the same states, perturbations and noise."""
    from torchslam.gradient import zeroth_order_gradient

    learner, _ = _fallback(beta)
    s = dataclasses.replace(learner.settings, estimator="zeroth_order", objective="return", zo_pairs=3, **zo)
    zo_learner = GradientLearner(learner.sim, s, pose_cov=P0, dtype=F64, reference=learner.reference)
    actors = [_actor(2, seed=3)]
    k, est = zo_learner.zeroth_order(actors, 0)
    behind = est.features[:, 1].abs() > beta
    assert k == 1 and 0 < int(behind.sum()) < s.batch

    def plain(shaping: str):
        return zeroth_order_gradient(
            learner.sim,
            actors,
            zo_learner.states(s.batch, (s.seed, "grad", 0)),
            1,
            sigma=s.zo_sigma,
            pairs=3,
            noise_seed=derive_seed(s.seed, "grad-noise", 0),
            world=s.world,
            low=LOW,
            high=HIGH,
            shaping=shaping,
        )

    return est, behind, plain


def test_the_zeroth_order_estimate_does_not_perturb_the_states_the_reference_decides():
    """With the zeroth-order estimator the copies of a state beyond the gate are one action (the
    reference's), so their returns are equal and their estimate is exactly 0; the others get the
    estimate of the actor's own action, as without the fallback."""
    zo, behind, plain = _gated_zeroth_order(1.5, zo_shaping="sign")
    assert torch.equal(zo.gradient[behind], torch.zeros_like(zo.gradient[behind]))
    # the copies are one action on the same noise; their returns agree to the rounding of batch rows
    # (they sit at different rows of one batch), and the estimate is 0 by construction
    R = zo.returns[behind]
    torch.testing.assert_close(R, R[:, :1, :1].expand_as(R), rtol=1e-12, atol=0)
    torch.testing.assert_close(zo.gradient[~behind], plain("sign").gradient[~behind], rtol=0, atol=1e-12)
    assert zo.gradient[~behind].abs().sum() > 0


def test_fallback_settings_and_learner_refusals():
    base = dict(horizon=1, batch=10, iterations=2, validation_states=4)
    for bad in (0.0, 3.5, True):
        with pytest.raises(ValueError, match=r"^fallback_bearing: must be in \(0, pi\] rad or null"):
            GradientSettings(**base, fallback_bearing=bad)
    sim = Simulator(MotionModel(0.05, 0.3), RangeBearingSensor(max_range=6.0))
    with pytest.raises(
        ValueError, match=r"^fallback_bearing: the fallback plays a reference policy's actions"
    ):
        GradientLearner(sim, GradientSettings(**base, fallback_bearing=2.0), pose_cov=P0)
    continuous = Policy([_actor(2)], torch.zeros(0, 3, dtype=F64))
    with pytest.raises(
        ValueError, match=r"^reference: the fallback and the residual need a policy over an action set"
    ):
        GradientLearner(
            sim, GradientSettings(**base, fallback_bearing=2.0), pose_cov=P0, reference=continuous
        )
    # the reference's decisions are predictions: no legs are added
    assert (
        GradientSettings(**base, fallback_bearing=2.0).simulated_legs()
        == GradientSettings(**base).simulated_legs()
    )


def test_fallback_run_refuses_without_init_policy_and_saves_a_gated_policy(
    compose_config,
    psdp_run,  # noqa: F811
    tmp_path,
):
    """``train/gradient.py gradient.fallback_bearing=...``: one line naming the key without a reference;
    with ``gradient.init_policy`` a tiny run saves gated steps that ``load_policy`` reads back, and its
    legs are those of the run without the fallback."""
    from torchslam.config import build
    from train.gradient import train

    with pytest.raises(
        build.ConfigError,
        match=r"^gradient.fallback_bearing: the fallback plays gradient.init_policy's actions",
    ):
        train(compose_config("gradient", [*GRAD, "gradient.fallback_bearing=2.5"]), tmp_path / "no")
    run = tmp_path / "gated"
    train(
        compose_config(
            "gradient", [*GRAD, *FIT, f"gradient.init_policy={psdp_run}", "gradient.fallback_bearing=2.5"]
        ),
        run,
    )
    m = json.loads((run / "policy" / "manifest.json").read_text())
    s = GradientSettings(horizon=2, iterations=4, batch=6, validation_states=6, validate_every=2)
    assert m["complete"] and m["simulated_legs"] == s.simulated_legs()
    policy = load_policy(run, dtype=F64)
    source = load_policy(psdp_run, dtype=F64)
    assert all(isinstance(c, GatedStep) and c.max_bearing == 2.5 for c in policy.classifiers)
    # behind the robot the saved policy plays the PSDP run's actions, step by step
    X = _features(300, seed=5)
    pose = torch.zeros(300, 3, dtype=F64)
    wps = torch.stack((X[:, 0::2] * X[:, 1::2].cos(), X[:, 0::2] * X[:, 1::2].sin()), -1)
    behind = X[:, 1].abs() > 2.5
    for t in (1, 2):
        torch.testing.assert_close(policy.act(t, pose, wps)[behind], source.act(t, pose, wps)[behind])


def test_psdp_sign_preset_is_the_registered_choice_and_needs_a_psdp_run(compose_config):
    """``gradient_experiment=psdp_sign`` holds candidate M2 of docs/research/2026-12-25-gradient-mixed.md;
    without ``gradient.init_policy`` it is refused in one line naming the residual's key."""
    from omegaconf import OmegaConf

    from torchslam.config import build

    with pytest.raises(build.ConfigError, match=r"^gradient.residual: the actors add offsets"):
        build.GradientTraining(
            OmegaConf.to_object(compose_config("gradient", ["gradient_experiment=psdp_sign"]))
        )
    cfg = compose_config("gradient", ["gradient_experiment=psdp_sign", "gradient.init_policy=some/run"])
    s = build.GradientTraining(OmegaConf.to_object(cfg)).settings
    assert (s.estimator, s.objective, s.zo_shaping, s.zo_mix, s.fallback_bearing) == (
        "zeroth_order",
        "return",
        "mixed",
        1.0,
        None,
    )
    assert (s.batch, s.iterations, s.lr, s.validate_every, s.validation_states) == (
        1024,
        240,
        0.003,
        10,
        4096,
    )
    assert (s.zo_pairs, s.zo_sigma, s.horizon, s.residual) == (4, 0.1, 1, True)


def test_a_residual_step_plays_the_reference_exactly_until_trained_and_adds_the_offset():
    """``residual=True``: a fresh actor (zero output layer) adds nothing to the reference's action, to the
    bit; a trained one adds its offset from the box centre, clipped to the box; the gate still hands the
    U-turns to the reference; the file keeps the mode."""
    X = _features()
    ref, actions = _reference(X)
    fresh = SplineActor(4, LOW, HIGH, hidden=(8,), seed=2)
    want = actions[ref.predict_torch(X[:, :2])]
    # the offset low + w sigmoid(0) - (low + w / 2) is 0 where torch's sigmoid(0) is 1/2 (it is here, to
    # the bit); a vectorised sigmoid elsewhere may round it, so the promise tested is a double's rounding
    got = GatedStep(fresh, ref, actions, math.pi, residual=True)(X)
    torch.testing.assert_close(got, want, rtol=0, atol=1e-15)
    actor = _actor()
    step = GatedStep(actor, ref, actions, 2.0, residual=True)
    out = step(X)
    behind = X[:, 1].abs() > 2.0
    centre = LOW + (HIGH - LOW) * 0.5
    expect = torch.minimum(torch.maximum(want + (actor(X) - centre), LOW), HIGH)
    torch.testing.assert_close(out[~behind], expect[~behind], rtol=0, atol=1e-12)
    torch.testing.assert_close(out[behind], want[behind], rtol=0, atol=0)
    assert not torch.allclose(out[~behind], want[~behind])
    out[~behind].sum().backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in actor.parameters())
    with pytest.raises(ValueError, match=r"^residual: must be true or false, got 1"):
        GatedStep(actor, ref, actions, 2.0, residual=1)


def test_a_residual_learner_starts_at_the_reference_and_its_run_skips_the_distillation(
    compose_config,
    psdp_run,  # noqa: F811
    tmp_path,
):
    """Fresh residual actors tie the reference on every state (two legs, the same states and noise); the
    script's run fits nothing, records no distillation, and saves residual steps; refusals name the key."""
    from torchslam.config import build
    from train.gradient import train

    reference = _policy(_learner())
    s = GradientSettings(horizon=2, hidden=(16,), seed=7, batch=32, validation_states=8, residual=True)
    sim = Simulator(MotionModel(0.05, 0.3), RangeBearingSensor(max_range=6.0))
    learner = GradientLearner(sim, s, pose_cov=P0, dtype=F64, reference=reference)
    states = learner.states(s.batch, (s.seed, "grad", 0))
    kw = dict(noise_seed=derive_seed(s.seed, "grad-noise", 0), world=s.world)
    _, own = episode_return(sim, learner.steps(learner.make_actors()), states, **kw)
    _, ref = episode_return(sim, [PolicyStep(reference, t) for t in (1, 2)], states, **kw)
    torch.testing.assert_close(own["final"], ref["final"], rtol=1e-9, atol=0)
    with pytest.raises(ValueError, match=r"^residual: the actors add offsets to a reference policy"):
        GradientLearner(sim, s, pose_cov=P0, dtype=F64)
    with pytest.raises(ValueError, match=r"^residual: must be true or false"):
        GradientSettings(horizon=1, residual="yes")
    with pytest.raises(
        build.ConfigError, match=r"^gradient.residual: the actors add offsets to gradient.init_policy"
    ):
        train(compose_config("gradient", [*GRAD, "gradient.residual=true"]), tmp_path / "no")
    with pytest.raises(
        build.ConfigError, match=r"^gradient.distill_states: applies to .* \(with gradient.residual"
    ):
        train(
            compose_config(
                "gradient", [*GRAD, f"gradient.init_policy={psdp_run}", "gradient.residual=true", *FIT]
            ),
            tmp_path / "no2",
        )
    run = tmp_path / "residual"
    train(
        compose_config("gradient", [*GRAD, f"gradient.init_policy={psdp_run}", "gradient.residual=true"]), run
    )
    m = json.loads((run / "policy" / "manifest.json").read_text())
    assert m["complete"] and m["init_policy"]["distill"] is None
    policy = load_policy(run, dtype=F64)
    assert all(
        isinstance(c, GatedStep) and c.residual and c.max_bearing == math.pi for c in policy.classifiers
    )


def test_the_mixed_shaping_scales_by_the_pairs_the_gate_leaves_free():
    """zo_shaping=mixed under the gate: the reference's rows stay exactly 0, and mean|d| of the shaping is
    taken over the free rows only, so theirs is the ungated sign estimate plus kappa / (their mean|d|)
    times the ungated difference estimate."""
    kappa = 2.0
    zo, behind, plain = _gated_zeroth_order(1.5, zo_shaping="mixed", zo_mix=kappa)
    assert torch.equal(zo.gradient[behind], torch.zeros_like(zo.gradient[behind]))
    sign, difference = plain("sign"), plain("difference")
    R = difference.returns[~behind]
    scale = (R[..., 0] - R[..., 1]).abs().mean()
    expected = sign.gradient + kappa / scale * difference.gradient
    torch.testing.assert_close(zo.gradient[~behind], expected[~behind], rtol=1e-9, atol=1e-12)


def test_keep_best_win_saves_the_best_mean_among_the_iterates_that_beat_the_reference_often_enough(
    monkeypatch,
):
    """``keep_best_win=f``: a validated iterate replaces the saved one only if its mean is the best so far
    *and* it ends below the reference on more than ``f`` of the validation states; without it the mean
    alone decides. Validations scripted (value, win) per call; the saved actors are matched to the
    iterate they were taken at."""
    reference = _policy(_learner())
    sim = Simulator(MotionModel(0.05, 0.3), RangeBearingSensor(max_range=6.0))
    script = [(0.0, 0.0), (1.0, 0.4), (2.0, 0.6), (3.0, 0.3)]  # the start, then iterations 1-3

    def saved_iterate(keep_best_win):
        s = GradientSettings(
            horizon=2, hidden=(8,), seed=7, batch=4, iterations=3, validate_every=1, validation_states=4,
            residual=True, lr=0.05, keep_best_win=keep_best_win,
        )  # fmt: skip
        learner = GradientLearner(sim, s, pose_cov=P0, dtype=F64, reference=reference)
        seen = []

        def validate(actors):
            v, win = script[len(seen)]
            seen.append([p.detach().clone() for a in actors for p in a.parameters()])
            learner.validation_win = win
            return v

        monkeypatch.setattr(learner, "validate", validate)
        policy, state = learner.train()
        got = [p for c in policy.classifiers for p in c.actor.parameters()]
        (i,) = [k for k, ps in enumerate(seen) if all(torch.equal(a, b) for a, b in zip(ps, got))]
        return i, state.best_value

    assert saved_iterate(None) == (3, 3.0)  # the mean alone: the last iterate
    assert saved_iterate(0.5) == (2, 2.0)  # iterate 3 wins 0.3 of the states, iterate 2 0.6
    assert saved_iterate(0.7) == (0, 0.0)  # none wins often enough: the start (the reference) is kept


def test_keep_best_win_measures_against_the_reference_counts_its_legs_and_refuses_bad_values(
    compose_config,
    tmp_path,
):
    """The validation win is the fraction of validation states below the reference's finals (fresh
    residual actors tie it everywhere: 0); the reference's validation pass is counted once; refusals name
    the key."""
    from torchslam.config import build
    from train.gradient import train

    reference = _policy(_learner())
    sim = Simulator(MotionModel(0.05, 0.3), RangeBearingSensor(max_range=6.0))
    s = GradientSettings(
        horizon=2, hidden=(8,), seed=7, batch=4, iterations=3, validation_states=6, residual=True,
        keep_best_win=0.5,
    )  # fmt: skip
    learner = GradientLearner(sim, s, pose_cov=P0, dtype=F64, reference=reference)
    actors = learner.make_actors()
    learner.validate(actors)
    states = learner.states(s.validation_states, (s.seed, "grad-validation"))
    kw = dict(noise_seed=derive_seed(s.seed, "grad-validation-noise"), world=s.world)
    _, own = episode_return(sim, learner.steps(actors), states, **kw)
    _, ref = episode_return(sim, [PolicyStep(reference, t) for t in (1, 2)], states, **kw)
    # fresh residual actors tie the reference to rounding (sigmoid(0) may round off 1/2 on some CPUs), and
    # the win counts the states strictly below it, as computed from the same passes here
    torch.testing.assert_close(own["final"], ref["final"], rtol=1e-9, atol=0)
    assert learner.validation_win == float((own["final"] < ref["final"]).double().mean())
    plain = dataclasses.replace(s, keep_best_win=None)
    assert s.simulated_legs() == plain.simulated_legs() + 6 * 2
    assert s.needs_reference and dataclasses.replace(plain, residual=False).needs_reference is False
    for kw, needle in (
        (dict(keep_best_win=1.0), r"^keep_best_win: must be in \[0, 1\) or null"),
        (dict(keep_best_win=True), r"^keep_best_win: must be in \[0, 1\) or null"),
        (dict(keep_best_win=0.5, keep_best=False), r"^keep_best_win: selects among validated iterates"),
        (dict(keep_best_win=0.5, validate_every=0), r"^keep_best_win: selects among validated iterates"),
    ):
        with pytest.raises(ValueError, match=needle):
            GradientSettings(horizon=1, **kw)
    with pytest.raises(ValueError, match=r"^keep_best_win: compares the validated iterates with a reference"):
        GradientLearner(sim, dataclasses.replace(s, residual=False), pose_cov=P0, dtype=F64)
    with pytest.raises(build.ConfigError, match=r"^gradient.keep_best_win: compares the validated iterates"):
        train(compose_config("gradient", [*GRAD, "gradient.keep_best_win=0.5"]), tmp_path / "no")
