import math

import torch

from torchslam.spline import (
    ActionRanges,
    sample_action_set,
    spline_coefficients,
    spline_derivative,
    spline_eval,
)


def _batch(B=16, seed=0):
    g = torch.Generator().manual_seed(seed)
    start = 35 * torch.rand(B, 2, generator=g, dtype=torch.float64)
    goal = 35 * torch.rand(B, 2, generator=g, dtype=torch.float64)
    heading = (2 * torch.rand(B, generator=g, dtype=torch.float64) - 1) * math.pi
    action = sample_action_set(B, seed=seed)
    return start, heading, goal, action


def test_endpoints_and_tangents():
    start, heading, goal, action = _batch()
    c = spline_coefficients(start=start, heading=heading, goal=goal, action=action)
    t = torch.tensor([0.0, 1.0], dtype=torch.float64)
    p = spline_eval(c, t)
    torch.testing.assert_close(p[:, 0], start)
    torch.testing.assert_close(p[:, 1], goal)
    dp = spline_derivative(c, t)
    D = (goal - start).norm(dim=-1)
    # eq. (4): start tangent along the heading, pointing forward, magnitude s0 * D
    u0 = torch.stack((heading.cos(), heading.sin()), -1)
    torch.testing.assert_close(dp[:, 0], (action[:, 0] * D)[:, None] * u0)
    beta = torch.atan2(goal[:, 1] - start[:, 1], goal[:, 0] - start[:, 0])
    phi = beta + action[:, 1]
    u1 = torch.stack((phi.cos(), phi.sin()), -1)
    torch.testing.assert_close(dp[:, 1], (action[:, 2] * D)[:, None] * u1)


def test_relative_parametrisation_is_frame_invariant():
    start, heading, goal, action = _batch(seed=1)
    c = spline_coefficients(start=start, heading=heading, goal=goal, action=action)
    a = 0.7
    Rm = torch.tensor([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]], dtype=torch.float64)
    shift = torch.tensor([3.0, -2.0], dtype=torch.float64)
    c2 = spline_coefficients(
        start=start @ Rm.T + shift, heading=heading + a, goal=goal @ Rm.T + shift, action=action
    )
    t = torch.linspace(0, 1, 11, dtype=torch.float64)
    torch.testing.assert_close(spline_eval(c2, t), spline_eval(c, t) @ Rm.T + shift)


def test_action_set_reproducible_and_in_range():
    r = ActionRanges()
    a = sample_action_set(160, r, seed=5)
    assert a.shape == (160, 3)
    assert torch.equal(a, sample_action_set(160, r, seed=5))
    assert not torch.equal(a, sample_action_set(160, r, seed=6))
    for k, (lo, hi) in enumerate((r.start_scale, r.arrival_angle, r.end_scale)):
        assert (a[:, k] >= lo).all() and (a[:, k] <= hi).all()
        # spread over the range, not collapsed
        assert a[:, k].max() - a[:, k].min() > 0.8 * (hi - lo)


def test_gradcheck_spline_evaluation():
    start, heading, goal, action = _batch(B=3, seed=2)
    t = torch.linspace(0, 1, 7, dtype=torch.float64)

    def f(s, h, g, a):
        return spline_eval(spline_coefficients(start=s, heading=h, goal=g, action=a), t)

    inputs = tuple(x.clone().requires_grad_() for x in (start, heading, goal, action))
    assert torch.autograd.gradcheck(f, inputs)


def test_bad_ranges_refused():
    import pytest

    with pytest.raises(ValueError, match="start_scale"):
        ActionRanges(start_scale=(0.0, 1.0))
    with pytest.raises(ValueError, match="arrival_angle"):
        ActionRanges(arrival_angle=(1.0, -1.0))
    with pytest.raises(ValueError, match="num_actions"):
        sample_action_set(0)
