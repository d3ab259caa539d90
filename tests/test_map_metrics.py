"""torchslam.map_metrics (issue 16): map trace and map SSE over all n landmarks, an unseen one at the
world's prior, against the mapped-only variants; hand-built beliefs with hand-computed values."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from torchslam import MotionModel, RangeBearingSensor, initial_belief
from torchslam.evaluation import side_metrics
from torchslam.map_metrics import map_sse, map_sse_mapped, map_trace, map_trace_mapped
from torchslam.mdp import StartStates
from torchslam.noise import GroupedNoise
from torchslam.rollout import Simulator
from torchslam.types import Belief
from torchslam.world import landmark_prior

F64 = torch.float64
SIZE = 10.0  # [m] prior: centre (5, 5), variance 100 / 12 per axis
V = SIZE**2 / 12.0  # [m^2]
TRUTH = [[1.0, 2.0], [8.0, 9.0], [4.0, 4.0]]  # [m] three landmarks, the same in every batch element


def _belief() -> tuple[Belief, torch.Tensor]:
    """Three filters over the landmarks ``TRUTH``:

    0. landmarks 0 and 2 mapped (estimates (1.5, 2) and (4, 3), variances (0.5, 0.25) and (1, 2)), 1 not;
    1. nothing mapped (the slots hold the zeros of :func:`initial_belief`);
    2. every landmark mapped (estimates off by (0.1, 0), (0, -0.2), (0.3, 0.4); variances 0.1 per axis).
    """
    B, L = 3, 3
    mean = torch.zeros(B, 3 + 2 * L, dtype=F64)
    cov = torch.zeros(B, 3 + 2 * L, 3 + 2 * L, dtype=F64)
    cov[:, :3, :3] = 0.01 * torch.eye(3, dtype=F64)
    init = torch.zeros(B, L, dtype=torch.bool)
    # 0: landmarks 0 and 2 (state indices 3, 4 and 7, 8), with pose and map cross-covariances
    mean[0, [3, 4, 7, 8]] = torch.tensor([1.5, 2.0, 4.0, 3.0], dtype=F64)
    cov[0, [3, 4, 7, 8], [3, 4, 7, 8]] = torch.tensor([0.5, 0.25, 1.0, 2.0], dtype=F64)
    cov[0, 3, 4] = cov[0, 4, 3] = 0.1
    cov[0, 0, 7] = cov[0, 7, 0] = 0.005
    init[0, [0, 2]] = True
    # 2: all three
    truth = torch.tensor(TRUTH, dtype=F64)
    mean[2, 3:] = (truth + torch.tensor([[0.1, 0.0], [0.0, -0.2], [0.3, 0.4]], dtype=F64)).reshape(-1)
    cov[2, 3:, 3:] = 0.1 * torch.eye(2 * L, dtype=F64)
    init[2] = True
    return Belief(mean, cov, init), truth.expand(B, L, 2).clone()


def test_landmark_prior_is_the_uniform_worlds_moments():
    c, v = landmark_prior(35.0)
    assert c == 17.5 and v == pytest.approx(35.0**2 / 12.0) and v == pytest.approx(102.0833, abs=1e-4)
    g = torch.Generator().manual_seed(0)
    x = 35.0 * torch.rand(400_000, generator=g, dtype=F64)  # the draw of sample_landmarks
    assert float(x.mean()) == pytest.approx(c, abs=0.05) and float(x.var()) == pytest.approx(v, rel=0.01)
    with pytest.raises(ValueError, match="size: must be finite and > 0"):
        landmark_prior(0.0)


def test_hand_built_belief_all_n_and_mapped():
    bel, truth = _belief()
    # 0: mapped 0.5 + 0.25 + 1 + 2 = 3.75; landmark 1 adds 2 v. SSE mapped 0.25 + 1 = 1.25; landmark 1
    #    at the centre (5, 5) against (8, 9) adds 9 + 16 = 25
    # 1: nothing mapped: 3 * 2 v; SSE from the centre 16 + 9, 9 + 16, 1 + 1
    # 2: all mapped: 6 * 0.1; SSE 0.01 + 0.04 + 0.25
    torch.testing.assert_close(map_trace_mapped(bel), torch.tensor([3.75, 0.0, 0.6], dtype=F64))
    torch.testing.assert_close(map_trace(bel, size=SIZE), torch.tensor([3.75 + 2 * V, 6 * V, 0.6], dtype=F64))
    torch.testing.assert_close(map_sse_mapped(bel, truth), torch.tensor([1.25, 0.0, 0.3], dtype=F64))
    torch.testing.assert_close(map_sse(bel, truth, size=SIZE), torch.tensor([26.25, 52.0, 0.3], dtype=F64))


def test_every_landmark_mapped_the_variants_agree():
    bel, truth = _belief()
    for size in (SIZE, 35.0, 1000.0):
        assert torch.equal(map_trace(bel, size=size)[2], map_trace_mapped(bel)[2])
        assert torch.equal(map_sse(bel, truth, size=size)[2], map_sse_mapped(bel, truth)[2])


@pytest.mark.parametrize("size", [10.0, 35.0, 80.0])
def test_each_unseen_landmark_adds_the_prior_trace(size):
    bel, _ = _belief()
    unseen = (~bel.initialized).sum(-1).to(F64)  # 1, 3, 0
    torch.testing.assert_close(map_trace(bel, size=size) - map_trace_mapped(bel), unseen * 2 * size**2 / 12)


def test_all_n_metrics_are_differentiable_and_check_shapes():
    bel, truth = _belief()
    mean, cov = bel.mean.clone().requires_grad_(True), bel.cov.clone().requires_grad_(True)
    b = Belief(mean, cov, bel.initialized)
    (map_trace(b, size=SIZE).sum() + map_sse(b, truth, size=SIZE).sum()).backward()
    assert cov.grad[0, 3, 3] == 1.0 and cov.grad[0, 5, 5] == 0.0  # an unseen slot's prior has no gradient
    torch.testing.assert_close(mean.grad[0, 3:5], 2 * (mean[0, 3:5] - truth[0, 0]).detach())
    assert (mean.grad[0, 5:7] == 0).all()
    with pytest.raises(ValueError, match=r"landmarks: expected shape \(B, L, 2\) = \(3, 3, 2\)"):
        map_sse(bel, truth[:, :2], size=SIZE)


def test_side_metrics_of_a_real_leg_hold_both_variants():
    """A simulated leg in which the 6 m sensor sees only the near landmarks: per leg and per trial, the
    all-n values exceed the mapped ones by exactly the prior terms of the unseen landmarks."""
    pose = torch.tensor([[2.0, 2.0, 0.0], [2.0, 2.0, 0.0]], dtype=F64)
    lms = torch.tensor([[[4.0, 3.0], [6.0, 1.0], [30.0, 30.0]]] * 2, dtype=F64)
    bel = initial_belief(pose, 1e-4 * torch.eye(3, dtype=F64), 3)
    sim = Simulator(MotionModel(), RangeBearingSensor(max_range=6.0))
    leg = sim.leg(
        true_pose=pose,
        belief=bel,
        landmarks=lms,
        goal=torch.tensor([[8.0, 2.0]] * 2, dtype=F64),
        action=torch.tensor([[0.5, 0.0, 0.5]] * 2, dtype=F64),
        noise=GroupedNoise.independent(2, 0),
    )
    init = leg.belief.initialized
    assert init[:, :2].all() and not init[:, 2].any()
    trials = StartStates(pose, bel, lms, torch.tensor([[[8.0, 2.0]]] * 2, dtype=F64))
    res = side_metrics([leg], trials, world_size=35.0)
    c, v = landmark_prior(35.0)
    np.testing.assert_allclose(res.per_trial["map_trace_mapped"], leg.map_trace_mapped.numpy())
    np.testing.assert_allclose(res.per_trial["map_trace"], leg.map_trace_mapped.numpy() + 2 * v)
    far = (30.0 - c) ** 2 * 2
    np.testing.assert_allclose(res.per_trial["map_sse"], leg.map_sse_mapped.numpy() + far)
    np.testing.assert_array_equal(res.per_leg["map_sse_mapped"][0], res.per_trial["map_sse_mapped"])
    assert math.isclose(far, 312.5)


def test_figures_reads_a_mapped_only_metrics_file(tmp_path):
    """A metrics.json from before issue 16 holds the mapped values under the plain names."""
    from train.figures import read_metrics

    old = {
        "win_rate": {"pose_trace": 0.8, "map_trace": 0.7, "map_sse": 0.6},
        "rl": {"map_trace": 1.5, "map_sse": 2.0, "per_leg": {"map_trace": [1.0, 1.5]}},
        "config": {"effective": {"map_trace": "left alone"}},
    }
    (tmp_path / "metrics.json").write_text(json.dumps(old))
    m = read_metrics(tmp_path / "metrics.json")
    assert m["win_rate"]["map_trace_mapped"] == 0.7 and math.isnan(m["win_rate"]["map_trace"])
    assert m["rl"]["map_sse_mapped"] == 2.0 and math.isnan(m["rl"]["map_sse"])
    assert m["rl"]["per_leg"]["map_trace_mapped"] == [1.0, 1.5] and all(
        map(math.isnan, m["rl"]["per_leg"]["map_trace"])
    )
    assert m["win_rate"]["pose_trace"] == 0.8 and m["config"] == old["config"]
    new = {"win_rate": {"map_trace": 0.5, "map_trace_mapped": 0.4}}
    (tmp_path / "metrics.json").write_text(json.dumps(new))
    assert read_metrics(tmp_path / "metrics.json") == new
