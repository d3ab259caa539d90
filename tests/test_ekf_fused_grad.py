"""The sequential update's hand-written backward (torchslam.ekf.fused_grad): the same forward as the
reference update bit for bit, the same gradient to rounding (float64), gradcheck, and a whole
differentiable leg's action gradient equal on both paths."""

import pytest
import torch

from torchslam import MotionModel, RangeBearingSensor, initial_belief
from torchslam.ekf import EKFSLAM, fused_grad
from torchslam.ekf.belief import symmetrize
from torchslam.noise import GroupedNoise
from torchslam.rollout import Simulator
from torchslam.types import Belief

F64 = torch.float64


def _case(noise_model: str, gate_prob=None, B: int = 6, L: int = 4, seed: int = 0):
    """A batch of SPD beliefs (uninitialised slots zero), readings and a visibility mask with both fusions
    and first sightings of every slot."""
    g = torch.Generator().manual_seed(seed)
    ekf = EKFSLAM(
        MotionModel(), RangeBearingSensor(noise_model=noise_model), gate_prob=gate_prob, backend="torch"
    )
    d = 3 + 2 * L
    mean = torch.randn(B, d, generator=g, dtype=F64) * 3
    A = torch.randn(B, d, d, generator=g, dtype=F64) * 0.1
    cov = A @ A.mT + 0.05 * torch.eye(d, dtype=F64)
    init = torch.rand(B, L, generator=g) < 0.5
    init[0], init[1] = True, False
    for b, j in (~init).nonzero().tolist():
        i = 3 + 2 * j
        mean[b, i : i + 2] = 0.0
        cov[b, i : i + 2, :] = 0.0
        cov[b, :, i : i + 2] = 0.0
    z = torch.stack(
        (torch.rand(B, L, generator=g, dtype=F64) * 5 + 1, torch.rand(B, L, generator=g, dtype=F64) * 2 - 1),
        -1,
    )
    visible = torch.rand(B, L, generator=g) < 0.7
    visible[:2] = True
    return ekf, mean, cov, init, z, visible


def _update(ekf, init, visible, fused):
    def f(mean, cov, z):
        ekf.fused_grad = fused
        bel, _ = ekf.update(Belief(mean, symmetrize(cov), init), z, visible)
        return bel.mean, bel.cov

    return f


@pytest.mark.parametrize(
    "noise_model, gate_prob", [("constant", None), ("proportional", None), ("constant", 0.9)]
)
def test_forward_is_the_reference_and_gradients_agree(noise_model, gate_prob):
    ekf, mean, cov, init, z, visible = _case(noise_model, gate_prob)
    args = [t.clone().requires_grad_() for t in (mean, cov, z)]
    ref = _update(ekf, init, visible, False)(*args)
    out = _update(ekf, init, visible, True)(*args)
    assert torch.equal(ref[0], out[0]) and torch.equal(ref[1], out[1])
    assert type(out[1].grad_fn).__name__ == "SequentialUpdateBackward"  # one node, not the reference's
    g = torch.Generator().manual_seed(1)
    wm, wc = torch.randn(mean.shape, generator=g, dtype=F64), torch.randn(cov.shape, generator=g, dtype=F64)
    ga = torch.autograd.grad((ref[0] * wm).sum() + (ref[1] * wc).sum(), args)
    gb = torch.autograd.grad((out[0] * wm).sum() + (out[1] * wc).sum(), args)
    for a, b in zip(ga, gb):
        assert (a - b).abs().max() <= 1e-12 * a.abs().max()
    if gate_prob is not None:  # the case must exercise the gate
        _, info = ekf.update(Belief(mean, cov, init), z, visible)
        assert bool(info.gated.any())


@pytest.mark.parametrize("noise_model", ["constant", "proportional"])
def test_gradcheck(noise_model):
    ekf, mean, cov, init, z, visible = _case(noise_model, B=4, L=3, seed=2)
    args = [t.clone().requires_grad_() for t in (mean, cov, z)]
    assert torch.autograd.gradcheck(_update(ekf, init, visible, True), args)


def test_applies_only_where_it_computes_the_reference():
    ekf, mean, cov, init, z, visible = _case("constant")
    R = ekf.sensor.unit_cov(mean)
    m = mean.clone().requires_grad_()
    assert fused_grad.applies(ekf, m, cov, z, R)
    assert not fused_grad.applies(ekf, mean, cov, z, R)  # nothing requires grad
    with torch.no_grad():
        assert not fused_grad.applies(ekf, m, cov, z, R)
    assert not fused_grad.applies(ekf, m, cov, z, R.clone().requires_grad_())  # gradients into R
    inv = EKFSLAM(MotionModel(), RangeBearingSensor(), error="invariant", backend="torch")
    assert not fused_grad.applies(inv, m, cov, z, R)
    ekf.fused_grad = False
    assert not fused_grad.applies(ekf, m, cov, z, R)


@pytest.mark.parametrize("noise_model", ["constant", "proportional"])
def test_a_differentiable_leg_has_the_reference_gradient(noise_model):
    """Eight legs of a batch (several landmarks seen, first sightings and fusions, compaction as legs end):
    the gradient of the final pose trace with respect to the actions on both backward paths."""
    B, L = 8, 5
    g = torch.Generator().manual_seed(3)
    pose = torch.cat(
        (torch.rand(B, 2, generator=g, dtype=F64) * 4, torch.rand(B, 1, generator=g, dtype=F64)), 1
    )
    goal = pose[:, :2] + torch.tensor([6.0, 2.0], dtype=F64)
    lms = torch.rand(B, L, 2, generator=g, dtype=F64) * 10
    bel = initial_belief(pose, torch.diag(torch.tensor([1e-3, 1e-3, 1e-4], dtype=F64)), L)
    sensor = RangeBearingSensor(max_range=5.0, noise_model=noise_model)
    sim = Simulator(MotionModel(), sensor, max_steps=60, backend="torch")
    grads = []
    for fused in (False, True):
        sim.ekf.fused_grad = fused
        action = torch.tensor([[0.6, 0.3, 0.8]], dtype=F64).repeat(B, 1).requires_grad_()
        res = sim.leg(
            true_pose=pose, belief=bel, landmarks=lms, goal=goal, action=action,
            noise=GroupedNoise.independent(B, 11),
        )  # fmt: skip
        assert bool(res.reached.all())
        (grad,) = torch.autograd.grad(res.pose_trace.sum(), action)
        grads.append((res.pose_trace.detach(), grad))
    (t0, g0), (t1, g1) = grads
    assert torch.equal(t0, t1)
    assert (g0 - g1).abs().max() <= 1e-9 * g0.abs().max()
    assert g0.abs().max() > 0
