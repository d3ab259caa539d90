"""Tests of ``EKFSLAM(error="invariant")``: the covariance of the right-invariant error (torchslam/ekf/invariant.py).

References: the change of error coordinates ``xi = T(mu) e`` written out densely; the defining property
(the information about a global rotation of the whole state never grows, while the additive EKF's does:
Huang et al. 2008's inconsistency); seeded Monte Carlo NEES/NIS (the rules of tests/test_ekf_consistency.py);
per-sample loops; autograd.
"""

from __future__ import annotations

import math

import pytest
import test_ekf_consistency as mc  # the Monte Carlo harness and its rules
import torch
from test_ekf_joint import _belief, _measure

from torchslam import EKFSLAM, Belief, MotionModel, RangeBearingSensor, initial_belief
from torchslam.ekf.invariant import exponential

F64 = torch.float64


def _ekf(error: str, update: str = "sequential", backend: str = "torch", **motion) -> EKFSLAM:
    m = dict(sigma_trans=0.05, sigma_theta=0.1, floor_trans=0.01, floor_theta=0.005) | motion
    sensor = RangeBearingSensor(sigma_range=0.1, sigma_bearing=0.035, max_range=6.0)
    return EKFSLAM(MotionModel(**m), sensor, update=update, backend=backend, error=error)


def _T(mean: torch.Tensor) -> torch.Tensor:
    """``(B, d, d)`` the map ``e -> xi``: ``xi_p = e_p - e_theta J p`` for the pose and every landmark."""
    B, d = mean.shape
    T = torch.eye(d, dtype=mean.dtype).expand(B, d, d).clone()
    for i in [0, *range(3, d, 2)]:  # x index of each position
        T[:, i, 2] = mean[:, i + 1]  # -(J p)_x = p_y
        T[:, i + 1, 2] = -mean[:, i]  # -(J p)_y = -p_x
    return T


@pytest.mark.parametrize("update", ["sequential", "joint"])
def test_update_is_the_additive_one_in_invariant_coordinates(update: str) -> None:
    """One landmark fused: the mean is the additive filter's, the covariance is the additive posterior
    carried from the prior mean's error coordinates to the posterior's, ``M = T(mu+)^-1 T(mu-)``."""
    init = torch.ones(4, 3, dtype=torch.bool)
    bel = _belief(init, seed=1)
    z = _measure(_ekf("additive"), bel, seed=2, noise=3.0)
    visible = torch.zeros(4, 3, dtype=torch.bool)
    visible[:, 1] = True
    add, _ = _ekf("additive", update).update(bel, z, visible)
    inv, info = _ekf("invariant", update).update(bel, z, visible)
    assert bool(info.updated[:, 1].all())
    torch.testing.assert_close(inv.mean, add.mean, rtol=0, atol=1e-14)
    # the transport does not depend on the heading, so the wrapped posterior heading gives the same M
    M = torch.linalg.solve(_T(add.mean), _T(bel.mean))
    torch.testing.assert_close(inv.cov, M @ add.cov @ M.mT, rtol=1e-12, atol=1e-13)
    assert not torch.allclose(inv.cov, add.cov)  # the test has power: the mean moved


def _rotation_information(bel: Belief) -> torch.Tensor:
    """``(B,)`` ``u^T P^-1 u`` with ``u = [J p; 1; J l_1; ...]``, the global rotation at the estimate (the
    invariant error's constant ``e_theta``); every slot initialised."""
    mean = bel.mean
    u = torch.linalg.solve(_T(mean), torch.eye(mean.shape[1], dtype=F64)[2].expand_as(mean)[..., None])
    return (u.mT @ torch.linalg.solve(bel.cov, u))[:, 0, 0]


def test_global_rotation_stays_unobservable() -> None:
    """Updates add no information about a rotation of the whole state and predictions only remove some
    (noise): with the invariant error that holds at every step, whatever the estimate; the additive EKF
    gains it from nothing (its Jacobians at moving estimates), the inconsistency the option removes."""
    g = torch.Generator().manual_seed(0)
    B, L = 8, 4
    ang = torch.arange(L, dtype=F64) * (2 * math.pi / L)
    landmarks = (2.5 * torch.stack((ang.cos(), ang.sin()), -1)).expand(B, L, 2)
    gains = {}
    for error in ("additive", "invariant"):
        ekf = _ekf(error, sigma_theta=0.3, floor_theta=0.02)
        pose = torch.zeros(B, 3, dtype=F64)
        bel = initial_belief(pose, 1e-2 * torch.eye(3, dtype=F64), L)
        z = ekf.sensor(pose, landmarks)
        bel, _ = ekf.update(bel, z, torch.ones(B, L, dtype=torch.bool))  # every landmark joins at once
        g.manual_seed(0)
        info = [_rotation_information(bel)]
        for _ in range(30):
            u = torch.tensor([0.3, 0.25], dtype=F64).expand(B, 2)
            pose, _ = ekf.motion.sample(pose, u, torch.randn(B, 2, generator=g, dtype=F64))
            bel = ekf.predict(bel, u)
            info.append(_rotation_information(bel))
            noise = torch.randn(B, L, 2, generator=g, dtype=F64) * torch.tensor([0.1, 0.035], dtype=F64)
            bel, _ = ekf.update(bel, ekf.sensor(pose, landmarks) + noise, torch.ones(B, L, dtype=torch.bool))
            info.append(_rotation_information(bel))
        info = torch.stack(info, 1)  # (B, steps): never above the step before, up to rounding
        gains[error] = float((info[:, 1:] / info[:, :-1]).max())
    assert gains["invariant"] <= 1 + 1e-8, gains
    assert gains["additive"] > 1.05, gains


HARD_MOTION = dict(sigma_trans=0.05, sigma_theta=0.3, floor_trans=0.005, floor_theta=0.03)


def test_consistent_where_the_additive_filter_is_not(simulate, monkeypatch) -> None:
    """The Monte Carlo of tests/test_ekf_consistency.py with a heading noise six times its (0.3 rad/rad,
    0.03 rad per step) and 120 steps: the heading is uncertain enough for the additive EKF's spurious
    information to show (seeds 2006, 1, 2: mean pose NEES 6.4 / 7.1 / 5.6, inside its 95 % bounds at
    5-9 % of the steps); the invariant error on the same runs: 3.2 / 3.4 / 3.0, inside at 85 / 49 / 93 %
    (NIS 1.98-2.00 for both). The first seed is the test's."""
    monkeypatch.setattr(mc, "STEPS", 120)
    sensor = RangeBearingSensor(sigma_range=0.05, sigma_bearing=0.01, max_range=4.0)
    runs = {
        e: mc._monte_carlo(simulate, sensor, EKFSLAM(MotionModel(**HARD_MOTION), sensor, error=e))
        for e in ("additive", "invariant")
    }
    mc._assert_consistent(runs["invariant"])
    assert 2.6 <= float(runs["invariant"].nees.mean()) <= 3.6
    assert float(runs["additive"].nees.mean()) > 5.0  # the same rule rejects the standard filter here
    with pytest.raises(AssertionError, match="pose NEES inside"):
        mc._assert_consistent(runs["additive"])


@pytest.mark.parametrize("update", ["sequential", "joint"])
def test_consistent_on_the_standard_monte_carlo(simulate, update: str) -> None:
    """tests/test_ekf_consistency.py's own run, which the additive filter passes: so does this one."""
    motion = MotionModel(**mc.MOTION)
    sensor = RangeBearingSensor(sigma_range=0.05, sigma_bearing=0.01, max_range=4.0)
    mc._assert_consistent(
        mc._monte_carlo(simulate, sensor, EKFSLAM(motion, sensor, update=update, error="invariant"))
    )


def test_batched_equals_per_sample_and_compiled_backend_is_not_used() -> None:
    """Filters side by side compute what each computes alone; ``backend="auto"`` (the compiled covariance
    writes of the prediction where they build, the torch update) computes the same to rounding."""
    init = torch.tensor([[True, True, False], [True, False, True], [False, False, False]])
    bel = _belief(init, seed=3)
    visible = torch.tensor([[True, True, True], [True, True, False], [False, True, False]])
    ekf = _ekf("invariant")
    z = _measure(ekf, bel, seed=4, noise=2.0)
    u = torch.tensor([[0.2, 0.1], [0.0, -0.3], [0.4, 0.0]], dtype=F64)
    both, _ = ekf.step(bel, u, z, visible)
    auto, _ = _ekf("invariant", backend="auto").step(bel, u, z, visible)  # compiled prediction, torch update
    torch.testing.assert_close(auto.mean, both.mean, rtol=0, atol=1e-13)
    torch.testing.assert_close(auto.cov, both.cov, rtol=0, atol=1e-13)
    for b in range(3):
        one = Belief(bel.mean[b : b + 1], bel.cov[b : b + 1], bel.initialized[b : b + 1])
        alone, _ = ekf.step(one, u[b : b + 1], z[b : b + 1], visible[b : b + 1])
        torch.testing.assert_close(alone.mean[0], both.mean[b], rtol=0, atol=1e-14)
        torch.testing.assert_close(alone.cov[0], both.cov[b], rtol=0, atol=1e-14)
        assert torch.equal(alone.initialized[0], both.initialized[b])


def test_slots_that_are_not_positions_are_not_transported() -> None:
    """``positions``: a slot holding something else (the replay's heading bias, second entry zero with zero
    variance) keeps that entry exactly zero and its rows as the additive update leaves them."""
    init = torch.ones(2, 3, dtype=torch.bool)
    mean, cov, _ = _belief(init, seed=5)
    cov = cov.clone()
    cov[:, 8, :] = 0.0  # slot 2's second entry: zero variance, uncorrelated
    cov[:, :, 8] = 0.0
    mean = mean.clone()
    mean[:, 8] = 0.0
    bel = Belief(mean, cov, init)
    visible = torch.tensor([[True, True, False], [True, True, False]])
    z = _measure(_ekf("additive"), bel, seed=6, noise=3.0)
    positions = torch.tensor([True, True, False])
    inv, _ = _ekf("invariant").update(bel, z, visible, positions=positions)
    assert torch.equal(inv.cov[:, 8, :], torch.zeros_like(inv.cov[:, 8, :])) and bool(
        (inv.mean[:, 8] == 0).all()
    )
    free, _ = _ekf("invariant").update(bel, z, visible)  # without the mask the entry would be moved
    assert bool((free.cov[:, 8, 8] > 0).all())
    with pytest.raises(ValueError, match=r"positions: must have shape \(3,\), got \(2,\)"):
        _ekf("invariant").update(bel, z, visible, positions=torch.tensor([True, False]))


def test_gradcheck_through_the_invariant_update() -> None:
    """float64 gradients of the posterior pose trace and mean through fusion and transport."""
    init = torch.tensor([[True, True]])
    bel = _belief(init, seed=7)
    z = _measure(_ekf("additive"), bel, seed=8, noise=2.0)
    ekf = _ekf("invariant")

    def f(mean: torch.Tensor, cov: torch.Tensor) -> torch.Tensor:
        cov = 0.5 * (cov + cov.mT)
        out, _ = ekf.update(Belief(mean, cov, init), z, torch.tensor([[True, True]]))
        return torch.cat((out.cov[:, :3, :3].diagonal(dim1=-2, dim2=-1).sum(-1), out.mean[0]))

    args = (bel.mean.clone().requires_grad_(), bel.cov.clone().requires_grad_())
    assert torch.autograd.gradcheck(f, args, eps=1e-6, atol=1e-6, rtol=1e-4)


def test_bad_error_is_refused() -> None:
    with pytest.raises(ValueError, match=r"error: must be one of 'additive', 'invariant', got 'lie'"):
        _ekf("lie")


def _positions(mean: torch.Tensor) -> torch.Tensor:
    """``(B, 1 + L, 2)`` the robot's and each landmark's position."""
    return torch.cat((mean[:, None, :2], mean[:, 3:].reshape(mean.shape[0], -1, 2)), 1)


def test_exponential_retraction_applies_a_rotation_of_the_map_as_one() -> None:
    """``retraction="exponential"``: a correction that is a rotation of the whole map by ``phi`` about the
    origin (``xi = (phi, 0, ..., 0)``, i.e. ``delta_q = phi J q``) rotates every position exactly; the
    additive one is off by ``|q| phi^2 / 2`` (to leading order). A small correction gives the additive
    result to second order; slots not initialised or not positions are corrected additively."""
    g = torch.Generator().manual_seed(3)
    mean = torch.randn(2, 3 + 2 * 4, generator=g, dtype=F64) * 3.0
    q = _positions(mean)
    phi = torch.tensor([0.4, -0.25], dtype=F64)
    Jq = torch.stack((-q[..., 1], q[..., 0]), -1)
    delta = torch.cat(
        (phi[:, None] * Jq[:, 0], phi[:, None], (phi[:, None, None] * Jq[:, 1:]).reshape(2, -1)), 1
    )
    init = torch.ones(2, 4, dtype=torch.bool)
    out = exponential(mean, delta, init, None)
    c, s = torch.cos(phi)[:, None], torch.sin(phi)[:, None]
    rotated = torch.stack((c * q[..., 0] - s * q[..., 1], s * q[..., 0] + c * q[..., 1]), -1)
    torch.testing.assert_close(_positions(out), rotated, rtol=0, atol=1e-12)
    torch.testing.assert_close(out[:, 2], mean[:, 2] + phi, rtol=0, atol=1e-15)
    additive_err = (_positions(mean + delta) - rotated).norm(dim=-1)
    torch.testing.assert_close(additive_err, q.norm(dim=-1) * phi[:, None] ** 2 / 2, rtol=0.1, atol=0.0)
    # second order: halving a generic correction quarters the difference from the additive one
    d = torch.randn(2, 11, generator=g, dtype=F64) * 0.05
    gap = [(exponential(mean, a * d, init, None) - (mean + a * d)).abs().max() for a in (1.0, 0.5)]
    assert 3.5 < float(gap[0] / gap[1]) < 4.5, gap
    # not initialised (slot 1) or not a position (slot 3): additive
    init[:, 1] = False
    positions = torch.tensor([True, True, True, False])
    out = exponential(mean, delta, init, positions)
    for j in (1, 3):
        torch.testing.assert_close(out[:, 3 + 2 * j : 5 + 2 * j], (mean + delta)[:, 3 + 2 * j : 5 + 2 * j])
    torch.testing.assert_close(_positions(out)[:, [0, 1, 3]], rotated[:, [0, 1, 3]], rtol=0, atol=1e-12)


def test_exponential_retraction_is_consistent_on_the_hard_monte_carlo(simulate, monkeypatch) -> None:
    """The hard Monte Carlo above with the exponential correction: consistent too."""
    monkeypatch.setattr(mc, "STEPS", 120)
    sensor = RangeBearingSensor(sigma_range=0.05, sigma_bearing=0.01, max_range=4.0)
    ekf = EKFSLAM(MotionModel(**HARD_MOTION), sensor, error="invariant", retraction="exponential")
    run = mc._monte_carlo(simulate, sensor, ekf)
    mc._assert_consistent(run)
    assert 2.6 <= float(run.nees.mean()) <= 3.6


def test_bad_retraction_is_refused() -> None:
    with pytest.raises(ValueError, match=r"retraction: must be one of 'additive', 'exponential', got 'exp'"):
        EKFSLAM(MotionModel(), RangeBearingSensor(), error="invariant", retraction="exp")
    with pytest.raises(
        ValueError, match=r"retraction: 'exponential' needs error='invariant' and update='sequential'"
    ):
        EKFSLAM(MotionModel(), RangeBearingSensor(), retraction="exponential")
    with pytest.raises(ValueError, match=r"got error='invariant', update='joint'"):
        EKFSLAM(
            MotionModel(), RangeBearingSensor(), error="invariant", update="joint", retraction="exponential"
        )
