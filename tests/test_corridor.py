"""The corridor of Kollar & Roy Sec. IV-D: the distance of a leg from its start-goal line, the penalty in
PSDP's values and its smooth form for gradients."""

import math

import pytest
import torch

from torchslam import MotionModel, RangeBearingSensor
from torchslam.geometry import segment_distance
from torchslam.mdp import corridor_penalty, sample_start_states
from torchslam.noise import GroupedNoise
from torchslam.policy import ConstantClassifier
from torchslam.psdp import PSDP, PSDPSettings
from torchslam.rollout import Simulator
from torchslam.spline import sample_action_set
from torchslam.world import WorldSettings

F64 = torch.float64
P0 = torch.diag(torch.tensor([0.01, 0.01, 0.0025], dtype=F64))


def test_segment_distance():
    a, b = torch.tensor([0.0, 0.0], dtype=F64), torch.tensor([4.0, 0.0], dtype=F64)
    p = torch.tensor([[2.0, 1.5], [-3.0, 4.0], [6.0, 0.0], [1.0, 0.0]], dtype=F64)
    assert torch.allclose(
        segment_distance(p, a, b), torch.tensor([1.5, 5.0, 2.0, 1e-9], dtype=F64), atol=1e-8
    )


def _legs(action, B=32, seed=0, max_range=6.0):
    g = torch.Generator().manual_seed(seed)
    world = WorldSettings()
    st = sample_start_states(B, num_waypoints=1, world=world, pose_cov=P0, generator=g)
    sim = Simulator(MotionModel(0.05, 0.3), RangeBearingSensor(max_range=max_range))
    return sim.leg(
        true_pose=st.true_pose,
        belief=st.belief,
        landmarks=st.landmarks,
        goal=st.waypoints[:, 0],
        action=action if action is None else action.expand(B, 3),
        noise=GroupedNoise.independent(B, seed + 1),
    )


def test_max_line_distance_is_the_largest_distance_of_the_recorded_true_path():
    g = torch.Generator().manual_seed(3)
    st = sample_start_states(8, num_waypoints=1, world=WorldSettings(), pose_cov=P0, generator=g)
    sim = Simulator(MotionModel(0.05, 0.3), RangeBearingSensor())
    kw = dict(true_pose=st.true_pose, belief=st.belief, landmarks=st.landmarks, goal=st.waypoints[:, 0])
    act = sample_action_set(8, seed=4)
    res = sim.leg(**kw, action=act, noise=GroupedNoise.independent(8, 5), record=True)
    d = segment_distance(res.trajectory.true_pose[..., :2], st.true_pose[:, :2], st.waypoints[:, 0])
    assert torch.allclose(res.max_line_distance, d.max(0).values)
    # compaction (the default, without record) gives the same distances
    res2 = sim.leg(**kw, action=act, noise=GroupedNoise.independent(8, 5))
    assert torch.allclose(res2.max_line_distance, res.max_line_distance, rtol=1e-10)


def test_infinite_width_gives_the_unconstrained_reward_exactly():
    d = torch.rand(50, dtype=F64) * 10
    for w in (None, math.inf):
        assert (corridor_penalty(d, w, 100.0) == 0).all()
        assert (corridor_penalty(d, w, 100.0, softness=0.02) == 0).all()
    # and PSDP's values are bitwise those of a run without a corridor
    values = {}
    for w in (None, math.inf):
        s = PSDPSettings(horizon=2, m1=6, m2=1, corridor_width=w, seed=3)
        sim = Simulator(MotionModel(0.05, 0.3), RangeBearingSensor())
        learner = PSDP(sim, sample_action_set(5), s, pose_cov=P0, make_classifier=lambda t: None, dtype=F64)
        d = learner.value_draws(1, learner.start_states(1), [ConstantClassifier(2)], 1, key=(0,))
        values[w] = (d.values, d.hand)
    assert torch.equal(values[None][0], values[math.inf][0]) and torch.equal(
        values[None][1], values[math.inf][1]
    )


def test_tiny_width_penalises_every_curved_action():
    acts = sample_action_set(160)
    curved = acts[(acts[:, 1].abs() > 0.3)][:20]  # arrival heading far from the start-goal bearing
    for a in curved:
        res = _legs(a[None], B=4)
        pen = corridor_penalty(res.max_line_distance, 0.05, 100.0)
        assert (pen == 100.0).all(), (a, res.max_line_distance)
        smooth = corridor_penalty(res.max_line_distance, 0.05, 100.0, softness=0.02)
        assert (smooth > 99.0).all()
    # a wide corridor lets the straightest action pass
    straight = torch.tensor([[0.3, 0.0, 0.3]], dtype=F64)
    res = _legs(straight, B=16)
    assert (corridor_penalty(res.max_line_distance, 20.0, 100.0) == 0).all()


def test_psdp_values_pay_the_penalty_per_leg_that_leaves():
    s0 = PSDPSettings(horizon=1, m1=8, m2=1, seed=2)
    s1 = PSDPSettings(horizon=1, m1=8, m2=1, seed=2, corridor_width=1.0, corridor_penalty=50.0)
    out = []
    for s in (s0, s1):
        sim = Simulator(MotionModel(0.05, 0.3), RangeBearingSensor())
        learner = PSDP(sim, sample_action_set(6), s, pose_cov=P0, make_classifier=lambda t: None, dtype=F64)
        out.append(learner.value_draws(1, learner.start_states(1), [], 1, key=(0,)).values)
    diff = out[0] - out[1]
    assert torch.all((diff.abs() < 1e-12) | ((diff - 50.0).abs() < 1e-9)), diff
    assert (diff > 1).any() and (diff < 1).any()


@pytest.mark.parametrize("softness", [0.02, 0.1])
def test_smooth_penalty_is_smooth_and_close_to_the_step(softness):
    d = torch.linspace(0.0, 2.0, 201, dtype=F64, requires_grad=True)
    c = corridor_penalty(d, 1.0, 10.0, softness=softness)
    (g,) = torch.autograd.grad(c.sum(), d)
    assert torch.isfinite(g).all() and (g >= 0).all() and (g[d.detach() > 0.5] > 0).all()
    far = (d.detach() - 0.5).abs() > 10 * softness
    exact = corridor_penalty(d.detach(), 1.0, 10.0)
    assert torch.allclose(
        c.detach()[far], exact[far] + 10.0 * (d.detach()[far] - 0.5).clamp_min(0), atol=1e-3
    )
