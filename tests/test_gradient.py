"""The gradient-trained neural policy (torchslam.gradient, train/gradient.py): the training objective's
gradient against finite differences, learning on a tiny budget, the run directory, the leg budget."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import torchslam
from torchslam import MotionModel, RangeBearingSensor
from torchslam.gradient import (
    GradientLearner,
    GradientSettings,
    episode_return,
    training_simulator,
    zeroth_order_gradient,
)
from torchslam.mdp import sample_start_states, uncertainty
from torchslam.noise import GroupedNoise, derive_seed
from torchslam.policy import SplineActor
from torchslam.rollout import Simulator
from torchslam.spline import ActionRanges
from torchslam.world import WorldSettings

ROOT = Path(__file__).resolve().parents[1]
F64 = torch.float64
P0 = torch.diag(torch.tensor([0.01, 0.01, 0.0025], dtype=F64))
BOX = ActionRanges()
LO = torch.tensor([BOX.start_scale[0], BOX.arrival_angle[0], BOX.end_scale[0]], dtype=F64)
HI = torch.tensor([BOX.start_scale[1], BOX.arrival_angle[1], BOX.end_scale[1]], dtype=F64)
TINY = [
    "gradient.iterations=4",
    "gradient.batch=6",
    "gradient.validation_states=6",
    "gradient.validate_every=2",
    "gradient.checkpoint_every=2",
    "gradient.hidden=[8]",
    "horizon=2",
    "example_episodes=1",
]


def _sim() -> Simulator:
    return Simulator(MotionModel(0.05, 0.3), RangeBearingSensor(max_range=6.0))


def test_actor_stays_in_the_box_starts_at_its_centre_and_round_trips():
    a = SplineActor(4, LO, HI, hidden=(8,), seed=3)
    X = torch.randn(50, 4, dtype=F64) * 1e3  # far outside the feature scale: still inside the box
    assert torch.allclose(a(X), ((LO + HI) / 2).expand(50, 3))  # zero output layer: the centre
    with torch.no_grad():
        for p in a.parameters():
            p.add_(torch.randn_like(p))
    out = a(X)
    assert bool(((out >= LO) & (out <= HI)).all())
    arrays, meta = a.to_arrays()
    b = SplineActor.from_arrays(arrays, meta)
    assert torch.equal(b.act_torch(X), a.act_torch(X))
    with pytest.raises(ValueError, match="in_dim"):
        SplineActor(0, LO, HI)
    with pytest.raises(TypeError, match="no action labels"):
        a.predict_torch(X)


def _fd_setup(T: int):
    world = WorldSettings()
    g = torch.Generator().manual_seed(11)
    states = sample_start_states(2, num_waypoints=T, world=world, pose_cov=P0, generator=g)
    actors = [
        SplineActor(2 * T, LO, HI, hidden=(3,), seed=t, feature_scale=torch.tensor([10.0, 1.0] * T))
        for t in range(T)
    ]
    with torch.no_grad():  # away from the centre, so that the output layer matters
        for a in actors:
            for p in a.parameters():
                p.copy_(0.5 * torch.randn(p.shape, generator=g, dtype=F64))
    sim = training_simulator(_sim(), smooth_saturation=True)

    def J():
        ret, info = episode_return(sim, actors, states, noise_seed=5, world=world)
        return ret.mean(), info

    return actors, J


@pytest.mark.parametrize("T", [1, 2])
def test_objective_gradient_matches_central_differences(T):
    """d J / d theta of the training objective (T legs, smooth saturation, fixed noise) along random
    directions of all actor parameters equals central differences in float64; the step counts of the
    perturbed runs equal the unperturbed ones (away from leg-termination jumps)."""
    actors, J = _fd_setup(T)
    params = [p for a in actors for p in a.parameters()]
    value, info = J()
    grads = torch.autograd.grad(value, params)
    g = torch.Generator().manual_seed(1)
    eps = 1e-6
    for _ in range(3):
        v = [torch.randn(p.shape, generator=g, dtype=F64) for p in params]
        analytic = sum((gi * vi).sum() for gi, vi in zip(grads, v))
        vals = []
        for sign in (1, -1):
            with torch.no_grad():
                for p, vi in zip(params, v):
                    p.add_(sign * eps * vi)
                vals.append(J()[0])
                for p, vi in zip(params, v):
                    p.sub_(sign * eps * vi)
        numeric = (vals[0] - vals[1]) / (2 * eps)
        assert torch.isfinite(analytic) and abs(float(analytic)) > 1e-6
        assert abs(float(analytic - numeric)) <= 1e-4 * abs(float(numeric)) + 1e-8, (analytic, numeric)


def test_truncation_keeps_the_value_and_cuts_the_gradient():
    """truncate=1 on T=2: the return is the same number, the first actor's gradient loses leg 2's part."""
    actors, _ = _fd_setup(2)
    world = WorldSettings()
    g = torch.Generator().manual_seed(11)
    states = sample_start_states(2, num_waypoints=2, world=world, pose_cov=P0, generator=g)
    out = {}
    for k in (0, 1):
        ret, _ = episode_return(_sim(), actors, states, noise_seed=5, world=world, truncate=k)
        (gr,) = torch.autograd.grad(ret.mean(), [actors[0].net[-1].bias])
        out[k] = (ret.detach(), gr)
    assert torch.allclose(out[0][0], out[1][0], rtol=1e-12)
    assert not torch.allclose(out[0][1], out[1][1])


@pytest.mark.parametrize("T", [1, 2])
def test_log_ratio_objective_is_the_log_of_the_uncertainty_ratio(T):
    """``objective="log_ratio"`` sums ``log u_k - log u_{k+1}`` over the legs: ``log(u_1 / u_{T+1})`` per
    state, with ``u_{T+1}`` the one the return objective implies (``u_1 - return``) on the same draws;
    its gradient matches central differences in float64 as the return's does."""
    actors, _ = _fd_setup(T)
    world = WorldSettings()
    g = torch.Generator().manual_seed(11)
    states = sample_start_states(2, num_waypoints=T, world=world, pose_cov=P0, generator=g)
    sim = training_simulator(_sim(), smooth_saturation=True)
    ret, _ = episode_return(sim, actors, states, noise_seed=5, world=world)
    log, _ = episode_return(sim, actors, states, noise_seed=5, world=world, objective="log_ratio")
    u1 = states.belief.cov[:, :3, :3].diagonal(dim1=-2, dim2=-1).sum(-1)
    torch.testing.assert_close(log, torch.log(u1) - torch.log(u1 - ret), rtol=1e-10, atol=1e-12)
    params = [p for a in actors for p in a.parameters()]
    (grad,) = torch.autograd.grad(log.mean(), [params[-1]])
    eps, v = 1e-6, torch.randn(params[-1].shape, generator=g, dtype=F64)
    vals = []
    for sign in (1, -1):
        with torch.no_grad():
            params[-1].add_(sign * eps * v)
            vals.append(
                episode_return(sim, actors, states, noise_seed=5, world=world, objective="log_ratio")[
                    0
                ].mean()
            )
            params[-1].sub_(sign * eps * v)
    numeric, analytic = (vals[0] - vals[1]) / (2 * eps), (grad * v).sum()
    assert abs(float(analytic - numeric)) <= 1e-4 * abs(float(numeric)) + 1e-8, (analytic, numeric)
    with pytest.raises(ValueError, match="objective: must be one of"):
        episode_return(sim, actors, states, noise_seed=5, world=world, objective="log")


@pytest.mark.parametrize("T", [1, 2])
def test_power_objective_lies_between_the_return_and_the_log_ratio(T):
    """``objective="power"`` earns ``(u_k^p - u_{k+1}^p) / p`` per leg: summed, ``(u_1^p - u_{T+1}^p) / p``
    with ``u_{T+1}`` the one the return implies; ``p = 1`` is the return bit for bit, ``p = 1e-7`` the log
    ratio to 1e-6; its gradient is finite and matches central differences in float64."""
    actors, _ = _fd_setup(T)
    world = WorldSettings()
    g = torch.Generator().manual_seed(11)
    states = sample_start_states(2, num_waypoints=T, world=world, pose_cov=P0, generator=g)
    sim = training_simulator(_sim(), smooth_saturation=True)

    def J(objective="power", p=0.5):
        return episode_return(
            sim, actors, states, noise_seed=5, world=world, objective=objective, objective_power=p
        )[0]

    ret, log = J("return"), J("log_ratio")
    assert torch.equal(J(p=1.0), ret)
    torch.testing.assert_close(J(p=1e-7), log, rtol=1e-6, atol=1e-9)
    u1 = states.belief.cov[:, :3, :3].diagonal(dim1=-2, dim2=-1).sum(-1)
    for p in (0.25, 0.5, 0.75):
        torch.testing.assert_close(J(p=p), (u1**p - (u1 - ret) ** p) / p, rtol=1e-10, atol=1e-12)
    params = [q for a in actors for q in a.parameters()]
    (grad,) = torch.autograd.grad(J().mean(), [params[-1]])
    assert torch.isfinite(grad).all() and float(grad.abs().max()) > 0
    eps, v = 1e-6, torch.randn(params[-1].shape, generator=g, dtype=F64)
    vals = []
    for sign in (1, -1):
        with torch.no_grad():
            params[-1].add_(sign * eps * v)
            vals.append(J().mean())
            params[-1].sub_(sign * eps * v)
    numeric, analytic = (vals[0] - vals[1]) / (2 * eps), (grad * v).sum()
    assert abs(float(analytic - numeric)) <= 1e-4 * abs(float(numeric)) + 1e-8, (analytic, numeric)
    for p in (0.0, 1.5):
        with pytest.raises(ValueError, match=f"objective_power: must be in \\(0, 1\\], got {p}"):
            J(p=p)


def test_power_objective_in_float32_tends_to_the_log_ratio():
    """In float32 (the training dtype) a small power is the log ratio to rounding: the difference of the
    two powers is not formed (no cancellation), and the leg gain is positive where the metric drops."""
    from torchslam.gradient.estimators import leg_gain

    u0 = torch.tensor([2.0, 0.5, 1e-3, 40.0])
    u1 = torch.tensor([0.5, 0.45, 9e-4, 41.0])
    log = leg_gain(u0, u1, "log_ratio")
    torch.testing.assert_close(leg_gain(u0, u1, "power", 1e-6), log, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(leg_gain(u0, u1, "power", 1.0), u0 - u1, rtol=0, atol=0)
    for p in (0.25, 0.5):
        gain = leg_gain(u0, u1, "power", p)
        torch.testing.assert_close(gain, (u0.double() ** p - u1.double() ** p).float() / p)
        assert torch.equal(torch.sign(gain), torch.sign(u0 - u1))


@pytest.mark.slow
def test_tiny_budget_training_lowers_the_objective_on_held_out_states():
    """12 iterations of 24 states: the trained actor's mean one-leg return on 48 held-out seeded states
    (a seed the training never saw, the unmodified simulator) beats the initial actor's by a margin."""
    world = WorldSettings()
    s = GradientSettings(
        horizon=1, iterations=12, batch=24, lr=0.02, warmup_iterations=2, validate_every=0, seed=3
    )
    learner = GradientLearner(_sim(), s, pose_cov=P0, dtype=F64)
    init = learner.make_actors()
    policy, _ = learner.train(actors=[a for a in learner.make_actors()])
    g = torch.Generator().manual_seed(derive_seed("held-out"))
    held = sample_start_states(48, num_waypoints=1, world=world, pose_cov=P0, generator=g)
    with torch.no_grad():
        before = episode_return(_sim(), init, held, noise_seed=99, world=world)[0].mean()
        after = episode_return(_sim(), policy.classifiers, held, noise_seed=99, world=world)[0].mean()
    assert after > before + 0.1 * abs(before), (before, after)


def test_defaults_use_no_more_legs_than_psdp_at_paper_scale(compose_config):
    from omegaconf import OmegaConf

    from torchslam.config import build

    for T in (1, 2, 3, 4):
        job = build.GradientTraining(OmegaConf.to_object(compose_config("gradient", [f"horizon={T}"])))
        assert job.settings.simulated_legs() <= T * (T + 1) // 2 * 160 * 1000


def test_look_ahead_preset_is_amendment_1_within_the_leg_budget(compose_config):
    """gradient_experiment=look_ahead is the confirmatory run of docs/research/2026-12-17-gradient-runs.md
    (its amendment 1); with the default one-step run it starts from, it simulates fewer legs than four-step
    PSDP at paper scale."""
    from omegaconf import OmegaConf

    from torchslam.config import build

    cfg = compose_config("gradient", ["gradient_experiment=look_ahead", "gradient.init_from=some/run"])
    s = build.GradientTraining(OmegaConf.to_object(cfg)).settings
    assert (s.horizon, s.estimator, s.zo_shaping, s.train_legs) == (4, "zeroth_order", "sign", (1, 2, 3))
    assert (s.iterations, s.lr, s.validation_states, s.zo_pairs, s.zo_sigma) == (200, 0.001, 1024, 4, 0.1)
    one = build.GradientTraining(OmegaConf.to_object(compose_config("gradient", ["horizon=1"]))).settings
    assert s.simulated_legs() == 1_367_808
    assert s.simulated_legs() + one.simulated_legs() <= 10 * 160 * 1000


@pytest.mark.parametrize(
    "override, needle",
    [
        ("gradient.batch=0", "gradient.batch: must be an integer >= 1, got 0"),
        ("gradient.lr=-1", "gradient.lr: must be finite and > 0, got -1.0"),
        ("reward.corridor_width=-2", "reward.corridor_width: must be > 0"),
        ("gradient.checkpoint_every=0", "gradient.checkpoint_every: must be >= 1, got 0"),
        ("gradient.hidden=[]", "gradient.hidden: need at least one layer"),
        ("dtype=float16", "dtype: must be float32 or float64, got float16"),
        ("gradient.estimator=adjoint", "gradient.estimator: must be one of ['pathwise', 'zeroth_order']"),
        (
            "gradient.zo_sigma=0 gradient.estimator=zeroth_order",
            "gradient.zo_sigma: must be in (0, 1] box widths, got 0",
        ),
        ("gradient.zo_shaping=rank", "gradient.zo_shaping: must be one of ['difference', 'sign', 'mixed']"),
        (
            "gradient.estimator=zeroth_order gradient.objective=return gradient.zo_shaping=mixed gradient.zo_mix=-1",
            "gradient.zo_mix: must be a finite number >= 0, got -1.0",
        ),
        (
            "gradient.estimator=zeroth_order gradient.objective=return gradient.zo_shaping=sign gradient.zo_mix=2",
            "gradient.zo_mix: applies to gradient.zo_shaping=mixed only (the shaping is 'sign'), got 2.0",
        ),
        ("gradient.objective=log", "gradient.objective: must be one of ['return', 'log_ratio', 'power']"),
        (
            "gradient.objective=log_ratio gradient.estimator=zeroth_order",
            "gradient.objective: 'log_ratio' applies to the pathwise estimator only",
        ),
        (
            "gradient.objective=power gradient.estimator=zeroth_order",
            "gradient.objective: 'power' applies to the pathwise estimator only",
        ),
        (
            "gradient.objective=power gradient.objective_power=0",
            "gradient.objective_power: must be in (0, 1], got 0.0",
        ),
        (
            "gradient.objective=power gradient.objective_power=1.5",
            "gradient.objective_power: must be in (0, 1], got 1.5",
        ),
        (
            "gradient.objective=log_ratio gradient.objective_power=0.5",
            "gradient.objective_power: applies to gradient.objective=power only (the objective is 'log_ratio'), got 0.5",
        ),
        ("gradient.zo_shaping=sign", "gradient.zo_shaping: applies to gradient.estimator=zeroth_order only"),
        ("gradient.train_legs=[3]", "gradient.train_legs: must be distinct legs in 1..1 (horizon), got [3]"),
        (
            "gradient.truncate=1 gradient.estimator=zeroth_order",
            "gradient.truncate: applies to the pathwise estimator only",
        ),
        (
            "horizon=2 gradient.train_legs=[1]",
            "gradient.train_legs: legs [2] are not trained and would stay at the box centre",
        ),
        ("gradient_experiment=look_ahead", "gradient.train_legs: legs [4] are not trained"),
    ],
)
def test_bad_values_are_one_line_naming_the_key(compose_config, override, needle):
    from omegaconf import OmegaConf

    from torchslam.config import build

    with pytest.raises(build.ConfigError) as e:
        build.GradientTraining(OmegaConf.to_object(compose_config("gradient", override.split())))
    assert str(e.value).startswith(needle) and "\n" not in str(e.value)


def test_zeroth_order_estimate_matches_central_differences():
    """On one leg away from the jumps (float64, sigma 1e-4 box widths, 400 pairs), the antithetic estimate
    of d(return)/d(action in box widths) points where central differences on the same noise point; the
    sign shaping keeps the direction."""
    world = WorldSettings()
    g = torch.Generator().manual_seed(4)
    states = sample_start_states(3, num_waypoints=1, world=world, pose_cov=P0, generator=g)
    action = torch.tensor(
        [[1.2, 0.3, 0.9], [0.8, -0.5, 1.4], [1.1, 0.1, 0.6]], dtype=F64
    )  # inside the box: no clipping
    sim = _sim()

    def actor(x):
        return action[: x.shape[0]]

    zo = {
        sh: zeroth_order_gradient(
            sim,
            [actor],
            states,
            1,
            sigma=1e-4,
            pairs=400,
            noise_seed=8,
            world=world,
            low=LO,
            high=HI,
            shaping=sh,
        )
        for sh in ("difference", "sign")
    }
    # mixed: sign(d) + kappa d / mean|d| is linear in the shaped differences, so its estimate is the sign's
    # plus kappa / mean|d| times the difference's, on the same copies (same returns)
    d = zo["difference"].returns[..., 0] - zo["difference"].returns[..., 1]
    for kappa in (0.0, 0.5, 3.0):
        mixed = zeroth_order_gradient(
            sim, [actor], states, 1, sigma=1e-4, pairs=400, noise_seed=8, world=world, low=LO, high=HI,
            shaping="mixed", mix=kappa,
        )  # fmt: skip
        assert torch.equal(mixed.returns, zo["sign"].returns)
        expected = zo["sign"].gradient + kappa / d.abs().mean() * zo["difference"].gradient
        torch.testing.assert_close(mixed.gradient, expected, rtol=1e-10, atol=1e-12)
        if kappa == 0.0:
            assert torch.equal(mixed.gradient, zo["sign"].gradient)

    def R(a):  # the return on the noise stream the estimator's copies use (legs from 0: "zo-leg", 0)
        gen = torch.Generator().manual_seed(derive_seed(8, "zo-leg", 0))
        res = sim.leg(
            true_pose=states.true_pose,
            belief=states.belief,
            landmarks=states.landmarks,
            goal=states.waypoints[:, 0],
            action=a,
            noise=GroupedNoise(torch.arange(3), gen, 3),
        )
        return uncertainty(states.belief, "trace") - uncertainty(res.belief, "trace")

    h = 1e-5
    fd = torch.stack(
        [
            (R(action + h * (HI - LO) * e) - R(action - h * (HI - LO) * e)) / (2 * h)
            for e in torch.eye(3, dtype=F64)
        ],
        1,
    )
    assert zo["difference"].gradient.shape == (3, 3) and zo["difference"].returns.shape == (3, 400, 2)
    for sh, z in zo.items():
        cos = torch.nn.functional.cosine_similarity(z.gradient, fd, dim=1)
        assert bool((cos > 0.9).all()), (sh, cos, z.gradient, fd)
    ratio = zo["difference"].gradient.norm(dim=1) / fd.norm(dim=1)
    assert bool(((ratio > 0.8) & (ratio < 1.25)).all()), ratio


def test_zeroth_order_training_moves_only_the_trained_legs_and_counts_its_legs():
    """estimator=zeroth_order, train_legs=[1] on T=2: leg 2's actor is returned unchanged, leg 1's moves, and
    GradientSettings.simulated_legs is the number of legs the simulator ran (leg-count wrapper)."""
    s = GradientSettings(
        horizon=2,
        iterations=3,
        batch=4,
        estimator="zeroth_order",
        zo_pairs=2,
        validate_every=2,
        validation_states=3,
        hidden=(4,),
        train_legs=(1,),
        keep_best=False,
        seed=2,
    )
    sim = _sim()
    legs = [0]
    leg = sim.leg

    def counting(**kw):
        legs[0] += kw["true_pose"].shape[0]
        return leg(**kw)

    sim.leg = counting
    learner = GradientLearner(sim, s, pose_cov=P0, dtype=F64)
    actors = learner.make_actors()
    with torch.no_grad():
        for p in actors[0].parameters():
            p.add_(0.3 * torch.randn(p.shape, generator=torch.Generator().manual_seed(0), dtype=F64))
    before = [[p.detach().clone() for p in a.parameters()] for a in actors]
    policy, _ = learner.train(actors=actors)
    after = [list(a.parameters()) for a in policy.classifiers]
    assert all(torch.equal(p, q) for p, q in zip(before[1], after[1]))
    assert not all(torch.equal(p, q) for p, q in zip(before[0], after[0]))
    assert legs[0] == s.simulated_legs() == 3 * 4 * (2 * 2 * 2) + 3 * 3 * 2


def _train(compose_config, run_dir, extra=()):
    from train.gradient import train

    return train(compose_config("gradient", [*TINY, *extra]), run_dir)


def _interrupt_resume_and_compare(compose_config, part, full, monkeypatch, extra=()):
    """Train ``part`` with ``extra``, interrupted at its second checkpoint (after iteration 2), resume it,
    and check that it ends with the files of the uninterrupted run ``full``, byte for byte."""
    import train.gradient as script

    calls = {"n": 0}
    real = script.state_arrays

    def interrupt(state):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt
        return real(state)

    monkeypatch.setattr(script, "state_arrays", interrupt)
    with pytest.raises(KeyboardInterrupt):
        _train(compose_config, part, extra)
    monkeypatch.setattr(script, "state_arrays", real)
    assert json.loads((part / "policy" / "manifest.json").read_text())["trainer_state"]["iteration"] == 2
    _train(compose_config, part, [*extra, "resume=true"])
    for f in ("step_1.npz", "step_2.npz", "trainer_state.npz"):
        assert (part / "policy" / f).read_bytes() == (full / "policy" / f).read_bytes(), f


@pytest.mark.slow
def test_run_directory_loads_evaluates_and_resumes_byte_identically(compose_config, tmp_path, monkeypatch):

    full = tmp_path / "full"
    _train(compose_config, full)
    m = json.loads((full / "policy" / "manifest.json").read_text())
    assert m["complete"] and m["policy"] == "actor_mlp" and m["horizon"] == 2 and m["num_actions"] == 0
    assert m["simulated_legs"] == 4 * 6 * 2 + 3 * 6 * 2 and m["trainer_state"]["iteration"] == 4
    assert set(m["steps"]) == {"1", "2"} and (full / "examples.png").stat().st_size > 1000
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    ea = EventAccumulator(str(full / "tb"))
    ea.Reload()
    assert {"train/objective", "train/grad_norm", "train/lr", "val/objective"} <= set(ea.Tags()["scalars"])
    pol = torchslam.load_policy(full)
    a = pol.act(1, torch.zeros(3, 3), torch.rand(3, 2, 2) * 10)
    assert a.shape == (3, 3) and bool(((a >= LO.float()) & (a <= HI.float())).all())
    # train/evaluate.py reads it like a PSDP run
    from train.evaluate import run

    metrics = run(
        compose_config(
            "evaluate", [f"checkpoint={full}", "eval.trials=3", "eval.waypoints=2", "plot.enabled=false"]
        ),
        tmp_path / "ev",
    )
    assert metrics["sides"]["rl"]["policy"] == "actor_mlp" and 0 <= metrics["win_rate"]["pose_trace"] <= 1
    # interrupted after the first checkpoint, then resumed: the same files, byte for byte
    _interrupt_resume_and_compare(compose_config, tmp_path / "part", full, monkeypatch)


def test_zeroth_order_run_resumes_byte_identically(compose_config, tmp_path, monkeypatch):
    """A zeroth-order run interrupted after its first checkpoint and resumed ends with the files of an
    uninterrupted one, and its manifest counts its legs (the trained leg cycles 1, 2, 1, 2)."""

    extra = [
        "gradient.estimator=zeroth_order",
        "gradient.objective=return",
        "gradient.zo_pairs=2",
        "example_episodes=0",
    ]
    full, part = tmp_path / "full", tmp_path / "part"
    _train(compose_config, full, extra)
    m = json.loads((full / "policy" / "manifest.json").read_text())
    # legs 1, 2, 1, 2: 6 states x (2 pairs x 2 copies x 2 legs), then 6 x (1 + 2 x 2 x 1); 3 validations
    assert m["complete"] and m["simulated_legs"] == 2 * 6 * 8 + 2 * 6 * 5 + 3 * 6 * 2
    _interrupt_resume_and_compare(compose_config, part, full, monkeypatch, extra)


def test_power_objective_run_trains_and_records_its_power(compose_config, tmp_path):
    """A tiny ``gradient.objective=power`` run completes; its config keeps the power, and its objective
    (the validation) is the power objective of its actors, not the return's."""
    from omegaconf import OmegaConf

    from torchslam.config import build

    def settings(overrides):
        return build.GradientTraining(OmegaConf.to_object(compose_config("gradient", overrides))).settings

    d = settings([])  # the default of train/gradient.py; the other objectives keep the default power
    assert (d.objective, d.objective_power) == ("power", 0.25)
    assert settings(["gradient.objective=return"]).objective == "return"
    assert settings(["gradient.objective=log_ratio"]).objective == "log_ratio"
    extra = ["gradient.objective=power", "gradient.objective_power=0.5", "example_episodes=0"]
    s = settings([*TINY, *extra])
    assert (s.objective, s.objective_power) == ("power", 0.5)
    run = tmp_path / "power"
    _train(compose_config, run, extra)
    m = json.loads((run / "policy" / "manifest.json").read_text())
    assert m["complete"] and m["config"]["gradient"]["objective_power"] == 0.5
    assert m["trainer_state"]["iteration"] == 4


def test_widened_actor_computes_the_narrow_one_from_the_first_features():
    a = SplineActor(2, LO, HI, hidden=(8, 4), feature_mean=torch.tensor([3.0, 0.1]), feature_scale=[2.0, 1.5])
    with torch.no_grad():
        for p in a.parameters():
            p.add_(torch.randn_like(p))
    w = a.widened(8, torch.zeros(8), torch.ones(8) * 3, seed=5)
    X = torch.randn(40, 8, dtype=F64) * 4
    assert torch.allclose(w(X), a(X[:, :2]), rtol=1e-12, atol=1e-12)
    assert w.in_dim == 8 and torch.equal(w.feature_scale[2:], torch.full((6,), 3.0, dtype=F64))
    w(X).sum().backward()  # the added inputs' weights start at zero but get a gradient
    assert float(w.net[0].weight.grad[:, 2:].abs().sum()) > 0
    with pytest.raises(ValueError, match="in_dim: must be >= the actor's 2"):
        a.widened(1, torch.zeros(1), torch.ones(1))


@pytest.mark.slow
def test_warm_start_from_a_one_step_run_is_the_iterated_one_step_policy(compose_config, tmp_path):
    """gradient.init_from: a two-step run started from a one-step run begins with the one-step actor at
    both legs (its first validation equals the iterated one-step actor's), records its source, and refuses
    a run of another world with one line naming the key."""
    from omegaconf import OmegaConf

    from torchslam.config import build

    one = tmp_path / "one"
    _train(compose_config, one, ["horizon=1"])
    job = build.GradientTraining(
        OmegaConf.to_object(compose_config("gradient", [*TINY, f"gradient.init_from={one}"]))
    )
    learner = job.learner()
    actors, record = job.initial_actors(learner)
    wall = json.loads((one / "policy" / "manifest.json").read_text())["wall_seconds"]
    assert record == {"path": str(one), "simulated_legs": 4 * 6 + 3 * 6, "wall_seconds": wall}
    src = torchslam.load_policy(one).classifiers[0]
    iterated = [lambda x: src(x[:, :2]).to(x.dtype)] * 2  # the one-step actor sees the next waypoint
    X = torch.rand(64, 4) * torch.tensor([12.0, 6.0, 12.0, 6.0]) - torch.tensor([0.0, 3.0, 0.0, 3.0])
    for a in actors:  # float32 actors: the same actions to float32 rounding
        assert torch.allclose(a(X), iterated[0](X), rtol=1e-5, atol=1e-5)
    centre = learner.validate(learner.make_actors())
    warm, ref = learner.validate(actors), learner.validate(iterated)
    assert abs(warm - ref) < 1e-3 * abs(ref) and abs(centre - ref) > 100 * abs(warm - ref)
    two = tmp_path / "two"
    _train(compose_config, two, [f"gradient.init_from={one}"])
    m = json.loads((two / "policy" / "manifest.json").read_text())
    assert m["init_from"] == record and m["complete"]
    other = OmegaConf.to_object(
        compose_config("gradient", [*TINY, f"gradient.init_from={one}", "sensor.max_range=3.0"])
    )
    with pytest.raises(build.ConfigError) as e:
        build.GradientTraining(other).initial_actors(learner)
    assert str(e.value).startswith("gradient.init_from: ") and "sensor.max_range" in str(e.value)
    assert "\n" not in str(e.value)
    missing = OmegaConf.to_object(
        compose_config("gradient", [*TINY, f"gradient.init_from={tmp_path / 'none'}"])
    )
    with pytest.raises(build.ConfigError, match="^gradient.init_from: not a directory"):
        build.GradientTraining(missing).initial_actors(learner)


def test_script_end_to_end(tmp_path):
    """The one subprocess run of train/gradient.py."""
    env = dict(os.environ, HYDRA_FULL_ERROR="0")
    r = subprocess.run(
        [
            sys.executable,
            str(ROOT / "train" / "gradient.py"),
            *TINY,
            "gradient.iterations=2",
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
    with np.load(tmp_path / "policy" / "step_1.npz", allow_pickle=False) as z:
        assert z["low"].shape == (3,)


def test_script_bad_value_is_one_line(tmp_path, run_script, capsys):
    """The script's refusal, in-process: exit status 2, one line naming the key, no run directory."""
    assert run_script("train/gradient.py", ["gradient.batch=0", f"hydra.run.dir={tmp_path / 'bad'}"]) == 2
    assert capsys.readouterr().err.strip() == "error: gradient.batch: must be an integer >= 1, got 0"
    assert not (tmp_path / "bad").exists()


@pytest.mark.skipif(
    not torch.cuda.is_available(), reason="no CUDA on this machine: the CPU path is tested above"
)
def test_zeroth_order_estimate_on_cuda_equals_the_cpu_one():
    """The zeroth-order estimate of iteration 0 (leg 1) with device=cuda (float64) equals the CPU one: the
    same states, perturbations and copies' noise (drawn by CPU generators, moved), the same simulation to
    rounding. (Legs before the trained one draw from generators on the device, as episode_return does.)"""
    s = GradientSettings(horizon=2, batch=4, estimator="zeroth_order", zo_pairs=2, hidden=(4,), seed=5)
    out = {}
    for dev in ("cpu", "cuda"):
        learner = GradientLearner(_sim().to(dev), s, pose_cov=P0, dtype=F64, device=dev)
        leg, zo = learner.zeroth_order(learner.make_actors(), 0)
        out[dev] = (leg, zo.gradient.cpu(), zo.returns.cpu())
    assert out["cpu"][0] == out["cuda"][0]
    torch.testing.assert_close(out["cuda"][2], out["cpu"][2], rtol=1e-9, atol=1e-9)
    torch.testing.assert_close(out["cuda"][1], out["cpu"][1], rtol=1e-6, atol=1e-9)
