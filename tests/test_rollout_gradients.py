"""Differentiability of the simulator (torchslam.rollout.Simulator): with the realised noise held fixed,
the final pose-covariance trace is a differentiable function of the spline action and of the noise
parameters."""

import pytest
import torch

from torchslam import MotionModel, RangeBearingSensor, initial_belief
from torchslam.noise import FixedNoise
from torchslam.rollout import Simulator

F64 = torch.float64


def _scenario():
    pose = torch.tensor([[2.0, 3.0, 0.3]], dtype=F64)
    goal = torch.tensor([[9.0, 6.0]], dtype=F64)
    lms = torch.tensor([[[4.0, 6.0], [7.0, 1.0], [10.0, 8.0]]], dtype=F64)
    bel = initial_belief(pose, torch.diag(torch.tensor([1e-3, 1e-3, 1e-4], dtype=F64)), 3)
    noise = FixedNoise.sample(100, 1, 3, seed=7)
    return pose, goal, lms, bel, noise


def _final_trace(action, sigma_trans, sigma_theta, hand=False):
    pose, goal, lms, bel, noise = _scenario()
    sim = Simulator(MotionModel(sigma_trans, sigma_theta), RangeBearingSensor(max_range=5.0), max_steps=100)
    res = sim.leg(
        true_pose=pose, belief=bel, landmarks=lms, goal=goal, action=None if hand else action, noise=noise
    )
    assert bool(res.reached.all())
    return res.pose_trace


def test_gradcheck_final_pose_trace_wrt_spline_params_and_noise():
    action = torch.tensor([[0.7, 0.4, 0.9]], dtype=F64, requires_grad=True)
    s_t = torch.tensor(0.05, dtype=F64, requires_grad=True)
    s_th = torch.tensor(0.3, dtype=F64, requires_grad=True)
    assert torch.autograd.gradcheck(_final_trace, (action, s_t, s_th), eps=1e-6, atol=1e-6, rtol=1e-4)


def test_gradients_are_nonzero_and_finite():
    action = torch.tensor([[0.7, 0.4, 0.9]], dtype=F64, requires_grad=True)
    s_t = torch.tensor(0.05, dtype=F64, requires_grad=True)
    s_th = torch.tensor(0.3, dtype=F64, requires_grad=True)
    _final_trace(action, s_t, s_th).sum().backward()
    for g in (action.grad, s_t.grad, s_th.grad):
        assert g is not None and torch.isfinite(g).all()
    assert (action.grad.abs() > 0).all(), "every spline parameter must influence the final pose trace"
    assert s_t.grad > 0 and s_th.grad > 0, "more motion noise must mean more pose uncertainty"
    # the hand controller is differentiable in the noise parameters too
    s_th2 = torch.tensor(0.3, dtype=F64, requires_grad=True)
    _final_trace(None, s_t.detach(), s_th2, hand=True).sum().backward()
    assert s_th2.grad > 0


@pytest.mark.parametrize("noise_model, sigma_range", [("constant", 0.1), ("proportional", 0.03)])
def test_gradcheck_final_pose_trace_wrt_sensor_noise(noise_model, sigma_range):
    """The same leg, differentiated in the sensor's ``sigma_range`` and ``sigma_bearing`` (truth and filter
    share the sensor, so the realised measurements move with them); for the proportional model the
    filter's R follows the predicted ranges (update) and the measured ones (initialisation)."""
    action = torch.tensor([[0.7, 0.4, 0.9]], dtype=F64)

    def final_trace(s_r, s_b):
        pose, goal, lms, bel, noise = _scenario()
        sensor = RangeBearingSensor(s_r, s_b, max_range=5.0, noise_model=noise_model)
        sim = Simulator(MotionModel(0.05, 0.3), sensor, max_steps=100)
        res = sim.leg(true_pose=pose, belief=bel, landmarks=lms, goal=goal, action=action, noise=noise)
        assert bool(res.reached.all())
        return res.pose_trace

    s_r = torch.tensor(sigma_range, dtype=F64, requires_grad=True)
    s_b = torch.tensor(0.035, dtype=F64, requires_grad=True)
    assert torch.autograd.gradcheck(final_trace, (s_r, s_b), eps=1e-7, atol=1e-7, rtol=1e-4)
    g_r, g_b = torch.autograd.grad(final_trace(s_r, s_b).sum(), (s_r, s_b))
    assert g_r > 0 and g_b > 0, "more sensor noise must mean more pose uncertainty"
