"""Tests of ``EKFSLAM(update="joint")``: one stacked update of every visible, initialised landmark.

References: a dense textbook stacked-measurement EKF (full ``H``, full Joseph form, numpy float64), the
sequential update (equal when the linearisation point does not move), per-element loops, and autograd.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from torchslam import EKFSLAM, Belief, MotionModel, RangeBearingSensor

F64 = torch.float64
SIG_R, SIG_B = 0.1, 0.035  # [m, rad]
SIG_R_PROP = 0.03  # [m/m] the proportional noise model's range std per metre of range


def _ekf(
    update: str = "joint",
    gate_prob: float | None = None,
    joseph: str = "expanded",
    noise_model: str = "constant",
) -> EKFSLAM:
    motion = MotionModel(sigma_trans=0.05, sigma_theta=0.1, floor_trans=0.01, floor_theta=0.005)
    sig_r = SIG_R if noise_model == "constant" else SIG_R_PROP
    sensor = RangeBearingSensor(
        sigma_range=sig_r, sigma_bearing=SIG_B, max_range=6.0, noise_model=noise_model
    )
    return EKFSLAM(motion, sensor, gate_prob=gate_prob, joseph=joseph, update=update)


def _belief(init: torch.Tensor, seed: int, scale: float = 1.0) -> Belief:
    """Random SPD belief on the pose and the initialised slots of ``init (B, L)`` (zero elsewhere); the
    landmarks lie 1-4 m from the pose so that range and bearing are well conditioned."""
    gen = torch.Generator().manual_seed(seed)
    B, L = init.shape
    d = 3 + 2 * L
    mask = torch.cat((torch.ones(B, 3, dtype=torch.bool), init.repeat_interleave(2, dim=1)), dim=1)
    A = 0.1 * torch.randn(B, d, d, generator=gen, dtype=F64)
    cov = scale * (A @ A.mT + 1e-3 * torch.eye(d, dtype=F64)) * (mask[:, :, None] & mask[:, None, :])
    # A @ A^T is symmetric only to round-off: a CPU's BLAS kernel may sum (i, j) and (j, i) in different
    # orders (it does on AMD EPYC's MKL path); the filter's promise is for an exactly symmetric prior
    cov = 0.5 * (cov + cov.mT)
    pose = torch.cat(
        (
            torch.randn(B, 2, generator=gen, dtype=F64),
            (2 * torch.rand(B, 1, generator=gen, dtype=F64) - 1) * 3,
        ),
        dim=1,
    )
    rng = 1.0 + 3.0 * torch.rand(B, L, generator=gen, dtype=F64)
    ang = 2 * math.pi * torch.rand(B, L, generator=gen, dtype=F64)
    lm = pose[:, None, :2] + rng[..., None] * torch.stack((ang.cos(), ang.sin()), -1)
    mean = torch.cat((pose, lm.reshape(B, -1)), 1) * mask
    return Belief(mean, cov, init.clone())


def _measure(ekf: EKFSLAM, belief: Belief, seed: int, noise: float = 1.0) -> torch.Tensor:
    """``(B, L, 2)`` measurements of every slot near the predicted ones (``noise`` sigmas)."""
    gen = torch.Generator().manual_seed(seed)
    z = ekf.sensor(belief.pose, belief.landmarks)
    eps = torch.randn(z.shape, generator=gen, dtype=F64) * torch.tensor([SIG_R, SIG_B], dtype=F64)
    return z + noise * eps


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


def _dense_stacked(
    mu: np.ndarray, P: np.ndarray, z: np.ndarray, slots: list[int], sig_r_prop: float | None = None
):
    """Textbook stacked EKF update (Thrun et al., Table 10.1 with all measurements at once): full ``H``
    ``(2m, d)``, ``K = P H^T S^-1``, ``P' = (I - K H) P (I - K H)^T + K R K^T``; heading wrapped.
    ``sig_r_prop``: the proportional noise model, ``R`` block ``diag((sig_r_prop r)^2, SIG_B^2)`` at each
    landmark's predicted range ``r``."""
    d, m = len(mu), len(slots)
    H, nu, R = np.zeros((2 * m, d)), np.zeros(2 * m), np.zeros((2 * m, 2 * m))
    for n, j in enumerate(slots):
        k = 3 + 2 * j
        dx, dy = mu[k] - mu[0], mu[k + 1] - mu[1]
        q = dx * dx + dy * dy
        r = math.sqrt(q)
        H[2 * n : 2 * n + 2, :3] = [[-dx / r, -dy / r, 0.0], [dy / q, -dx / q, -1.0]]
        H[2 * n : 2 * n + 2, k : k + 2] = [[dx / r, dy / r], [-dy / q, dx / q]]
        nu[2 * n] = z[j, 0] - r
        nu[2 * n + 1] = _wrap(z[j, 1] - _wrap(math.atan2(dy, dx) - mu[2]))
        s_r = SIG_R if sig_r_prop is None else sig_r_prop * r
        R[2 * n : 2 * n + 2, 2 * n : 2 * n + 2] = np.diag([s_r**2, SIG_B**2])
    S = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(S)
    A = np.eye(d) - K @ H
    mu2 = mu + K @ nu
    mu2[2] = _wrap(mu2[2])
    return mu2, A @ P @ A.T + K @ R @ K.T


# (a) the dense textbook stacked EKF -------------------------------------------------------------------
@pytest.mark.parametrize("joseph", ["expanded", "full"])
def test_joint_equals_dense_stacked_ekf(joseph: str) -> None:
    B, L = 6, 6
    gen = torch.Generator().manual_seed(1)
    init = torch.rand(B, L, generator=gen) < 0.8
    init[0] = True  # one filter fuses all six
    belief = _belief(init, seed=2)
    ekf = _ekf(joseph=joseph)
    z = _measure(ekf, belief, seed=3, noise=3.0)
    visible = init & (torch.rand(B, L, generator=gen) < 0.8)
    visible[0] = True
    visible[1] = False  # one filter fuses nothing
    post, info = ekf.update(belief, z, visible)
    assert info.updated.sum(1).max() == 6 and not info.initialized.any()
    for b in range(B):
        slots = [j for j in range(L) if visible[b, j]]
        mu, P = belief.mean[b].numpy(), belief.cov[b].numpy()
        if slots:
            mu, P = _dense_stacked(mu, P, z[b].numpy(), slots)
        np.testing.assert_allclose(post.mean[b].numpy(), mu, rtol=0, atol=1e-9)
        np.testing.assert_allclose(post.cov[b].numpy(), P, rtol=0, atol=1e-9)
    assert torch.equal(post.cov, post.cov.mT)


@pytest.mark.parametrize("joseph", ["expanded", "full"])
def test_proportional_joint_equals_dense_stacked_ekf(joseph: str) -> None:
    """The range-proportional noise model: each landmark's ``R`` block at its predicted range."""
    B, L = 4, 5
    gen = torch.Generator().manual_seed(41)
    init = torch.rand(B, L, generator=gen) < 0.8
    init[0] = True
    belief = _belief(init, seed=42)
    ekf = _ekf(joseph=joseph, noise_model="proportional")
    z = _measure(ekf, belief, seed=43, noise=3.0)
    visible = init.clone()
    post, info = ekf.update(belief, z, visible)
    assert info.updated.sum(1).max() == L
    for b in range(B):
        slots = [j for j in range(L) if visible[b, j]]
        mu, P = belief.mean[b].numpy(), belief.cov[b].numpy()
        if slots:
            mu, P = _dense_stacked(mu, P, z[b].numpy(), slots, sig_r_prop=SIG_R_PROP)
        np.testing.assert_allclose(post.mean[b].numpy(), mu, rtol=0, atol=1e-9)
        np.testing.assert_allclose(post.cov[b].numpy(), P, rtol=0, atol=1e-9)


def test_proportional_joint_equals_sequential_where_nothing_relinearises() -> None:
    """Proportional noise model: at zero innovation (the predicted ranges, and so ``R``, are the same
    in both) and for landmarks initialised at one step (``R`` at the measured range in both), joint ==
    sequential."""
    init = torch.ones(4, 5, dtype=torch.bool)
    belief = _belief(init, seed=45)
    seq, joint = _ekf("sequential", noise_model="proportional"), _ekf("joint", noise_model="proportional")
    z = _measure(seq, belief, seed=46, noise=0.0)
    visible = torch.rand(4, 5, generator=torch.Generator().manual_seed(47)) < 0.7
    visible[0] = True
    a, _ = seq.update(belief, z, visible)
    b, _ = joint.update(belief, z, visible)
    torch.testing.assert_close(b.mean, a.mean, rtol=0, atol=1e-12)
    torch.testing.assert_close(b.cov, a.cov, rtol=0, atol=1e-12)
    init = torch.tensor([[True, False, False, True], [False, False, False, False]])
    belief = _belief(init, seed=48)
    z = torch.tensor([[[2.0, 0.5], [2.5, 1.0], [5.0, -2.3], [1.0, 0.0]]], dtype=F64).expand(2, 4, 2)
    visible = torch.tensor([[False, True, True, False], [True, True, True, False]])
    a, ia = seq.update(belief, z, visible)
    b, ib = joint.update(belief, z, visible)
    assert ib.initialized.sum() == 5
    torch.testing.assert_close(b.mean, a.mean, rtol=0, atol=1e-14)
    torch.testing.assert_close(b.cov, a.cov, rtol=0, atol=1e-14)


# (b) joint == sequential when the linearisation point does not move -----------------------------------
def test_joint_equals_sequential_at_zero_innovation() -> None:
    """With ``z = h(mu)`` the mean never moves, so the sequential updates are linearised at the same point
    as the joint one, and sequential updates with a fixed ``H`` are exactly the stacked update: equal up
    to rounding (1e-12)."""
    init = torch.ones(4, 5, dtype=torch.bool)
    belief = _belief(init, seed=5)
    seq, joint = _ekf("sequential"), _ekf("joint")
    z = _measure(seq, belief, seed=6, noise=0.0)
    visible = torch.rand(4, 5, generator=torch.Generator().manual_seed(7)) < 0.7
    visible[0] = True
    a, ia = seq.update(belief, z, visible)
    b, ib = joint.update(belief, z, visible)
    torch.testing.assert_close(b.mean, a.mean, rtol=0, atol=1e-12)
    torch.testing.assert_close(b.cov, a.cov, rtol=0, atol=1e-12)
    assert torch.equal(ia.updated, ib.updated)


def test_joint_approaches_sequential_for_small_covariances() -> None:
    """The two differ only through the sequential relinearisation after each landmark, a second-order
    effect: with the covariance scaled by ``s`` (innovations of one sigma) the relative covariance
    difference shrinks about like ``sqrt(s)`` (the size of the mean correction relative to the range). We
    check it is below 1e-3 at ``s = 1e-6`` and that it shrinks by >= 10x from ``s = 1e-2`` to ``1e-6``."""
    init = torch.ones(3, 4, dtype=torch.bool)
    diffs = []
    for s in (1e-2, 1e-6):
        belief = _belief(init, seed=8, scale=s)
        seq, joint = _ekf("sequential"), _ekf("joint")
        z = _measure(seq, belief, seed=9, noise=1.0)
        visible = torch.ones(3, 4, dtype=torch.bool)
        a, _ = seq.update(belief, z, visible)
        b, _ = joint.update(belief, z, visible)
        diffs.append(float((a.cov - b.cov).abs().max() / a.cov.abs().max()))
    assert diffs[1] < 1e-3 and diffs[1] < diffs[0] / 10, diffs


# (c) batching and padding -----------------------------------------------------------------------------
@pytest.mark.parametrize("gate_prob", [None, 0.99])
def test_batched_equals_per_element_loop(gate_prob: float | None) -> None:
    B, L = 7, 5
    gen = torch.Generator().manual_seed(11)
    init = torch.rand(B, L, generator=gen) < 0.6
    belief = _belief(init, seed=12)
    ekf = _ekf(gate_prob=gate_prob)
    z = _measure(ekf, belief, seed=13, noise=2.0)
    z[2, :, 0] += 2.0  # outliers (gated when gating is on)
    z = torch.where(init[..., None], z, 2.0 + z.abs())  # new slots: any sensible range-bearing
    visible = torch.rand(B, L, generator=gen) < 0.7
    visible[3] = False
    post, info = ekf.update(belief, z, visible)
    assert info.initialized.any() and info.updated.any()
    for b in range(B):
        one = Belief(belief.mean[b : b + 1], belief.cov[b : b + 1], belief.initialized[b : b + 1])
        p1, i1 = ekf.update(one, z[b : b + 1], visible[b : b + 1])
        torch.testing.assert_close(post.mean[b : b + 1], p1.mean, rtol=0, atol=1e-12)
        torch.testing.assert_close(post.cov[b : b + 1], p1.cov, rtol=0, atol=1e-12)
        for field in ("innovation", "nis"):
            torch.testing.assert_close(
                getattr(info, field)[b : b + 1], getattr(i1, field), rtol=0, atol=1e-12
            )
        for field in ("updated", "initialized", "gated"):
            assert torch.equal(getattr(info, field)[b : b + 1], getattr(i1, field))
    if gate_prob is not None:
        assert info.gated[2].any()


def test_padded_slots_have_no_effect() -> None:
    """A filter fusing one landmark in a batch where another fuses five gives its result alone."""
    init = torch.ones(2, 5, dtype=torch.bool)
    belief = _belief(init, seed=15)
    ekf = _ekf()
    z = _measure(ekf, belief, seed=16, noise=2.0)
    visible = torch.tensor([[True, True, True, True, True], [False, False, True, False, False]])
    post, info = ekf.update(belief, z, visible)
    alone = Belief(belief.mean[1:], belief.cov[1:], belief.initialized[1:])
    p1, i1 = ekf.update(alone, z[1:], visible[1:])
    torch.testing.assert_close(post.mean[1:], p1.mean, rtol=0, atol=1e-14)
    torch.testing.assert_close(post.cov[1:], p1.cov, rtol=0, atol=1e-14)
    torch.testing.assert_close(info.nis[1:], i1.nis, rtol=0, atol=1e-14)
    # one landmark alone: the joint update is the sequential one
    p2, _ = _ekf("sequential").update(alone, z[1:], visible[1:])
    torch.testing.assert_close(p1.mean, p2.mean, rtol=0, atol=1e-14)
    torch.testing.assert_close(p1.cov, p2.cov, rtol=0, atol=1e-14)


# (d) gating -------------------------------------------------------------------------------------------
def test_gating_drops_exactly_the_outliers() -> None:
    """Gating is on the marginal NIS at the predicted mean; a gated landmark leaves the stack, so the
    result is the joint update of the other landmarks alone."""
    init = torch.ones(2, 4, dtype=torch.bool)
    belief = _belief(init, seed=17, scale=0.01)
    ekf = _ekf(gate_prob=0.999)
    z = _measure(ekf, belief, seed=18, noise=1.0)
    z[0, 1, 0] += 5.0  # [m]
    z[1, 3, 1] += 1.0  # [rad]
    visible = torch.ones(2, 4, dtype=torch.bool)
    post, info = ekf.update(belief, z, visible)
    outliers = torch.zeros(2, 4, dtype=torch.bool)
    outliers[0, 1] = outliers[1, 3] = True
    assert torch.equal(info.gated, outliers) and torch.equal(info.updated, ~outliers)
    assert (info.nis[outliers] == 0).all() and (info.innovation[outliers] == 0).all()
    ref, ref_info = _ekf().update(belief, z, ~outliers)
    torch.testing.assert_close(post.mean, ref.mean, rtol=0, atol=1e-14)
    torch.testing.assert_close(post.cov, ref.cov, rtol=0, atol=1e-14)
    torch.testing.assert_close(info.nis, ref_info.nis, rtol=0, atol=1e-14)
    # the reported NIS is the marginal one, nu^T S_jj^-1 nu with S_jj = H_j P H_j^T + R
    Hx, Hm = ekf.sensor.jacobians(belief.pose, belief.landmarks)
    b, j = 0, 2
    H = torch.zeros(2, 11, dtype=F64)
    H[:, :3], H[:, 3 + 2 * j : 5 + 2 * j] = Hx[b, j], Hm[b, j]
    S = H @ belief.cov[b] @ H.T + torch.diag(torch.tensor([SIG_R**2, SIG_B**2], dtype=F64))
    nu = info.innovation[b, j]
    torch.testing.assert_close(info.nis[b, j], nu @ torch.linalg.solve(S, nu), rtol=1e-12, atol=0)


# (e) initialisation -----------------------------------------------------------------------------------
def test_two_new_landmarks_at_one_step_equal_sequential() -> None:
    """Initialised one after another (slot order), so the second gets the right cross-covariance with
    the first; nothing else fused at that step, so joint and sequential agree exactly."""
    init = torch.tensor([[True, False, False, True], [False, False, False, False]])
    belief = _belief(init, seed=21)
    z = torch.tensor([[[2.0, 0.5], [2.5, 1.0], [3.0, -2.3], [1.0, 0.0]]], dtype=F64).expand(2, 4, 2)
    visible = torch.tensor([[False, True, True, False], [True, True, True, False]])
    a, ia = _ekf("sequential").update(belief, z, visible)
    b, ib = _ekf("joint").update(belief, z, visible)
    torch.testing.assert_close(b.mean, a.mean, rtol=0, atol=1e-14)
    torch.testing.assert_close(b.cov, a.cov, rtol=0, atol=1e-14)
    assert torch.equal(ia.initialized, ib.initialized) and torch.equal(a.initialized, b.initialized)
    assert (b.cov[:, 5:7, 7:9].abs() > 0).all()  # cross-covariance between the two new landmarks
    assert torch.equal(b.cov, b.cov.mT)


def test_new_landmarks_are_initialised_from_the_joint_posterior() -> None:
    """A landmark fused and one new at the same step: the new one is initialised after the fusion."""
    init = torch.tensor([[True, False]])
    belief = _belief(init, seed=23)
    ekf = _ekf()
    z = _measure(ekf, belief, seed=24, noise=2.0)
    z[0, 1] = torch.tensor([2.0, 0.7], dtype=F64)
    post, info = ekf.update(belief, z, torch.ones(1, 2, dtype=torch.bool))
    fused, _ = ekf.update(belief, z, torch.tensor([[True, False]]))
    again, _ = ekf.update(fused, z, torch.tensor([[False, True]]))
    assert info.updated.tolist() == [[True, False]] and info.initialized.tolist() == [[False, True]]
    torch.testing.assert_close(post.mean, again.mean, rtol=0, atol=1e-14)
    torch.testing.assert_close(post.cov, again.cov, rtol=0, atol=1e-14)


# (f) gradients and options ----------------------------------------------------------------------------
@pytest.mark.parametrize("noise_model", ["constant", "proportional"])
def test_gradcheck_one_joint_step(noise_model: str) -> None:
    """predict + joint update (two landmarks fused in one filter, one in the other, one initialised)
    with respect to the prior mean, covariance, control and measurements."""
    ekf = _ekf(noise_model=noise_model)
    init = torch.tensor([[True, True, False], [True, False, False]])
    prior = _belief(init, seed=27)
    z0 = _measure(ekf, prior, seed=28, noise=1.0)
    z0[:, 2] = torch.tensor([2.0, 0.4], dtype=F64)
    control = torch.tensor([[0.3, 0.2], [0.25, -0.15]], dtype=F64)
    visible = torch.tensor([[True, True, True], [True, False, True]])
    mask = torch.cat((torch.ones(2, 3, dtype=torch.bool), init.repeat_interleave(2, 1)), 1)
    mm = (mask[:, :, None] & mask[:, None, :]).to(F64)

    def f(mean, cov, control, z):
        c = 0.5 * (cov + cov.mT) * mm
        post, info = ekf.step(Belief(mean, c, init), control, z, visible)
        return post.mean, post.cov, info.nis

    _, info = ekf.step(prior, control, z0, visible)
    assert info.updated.sum() == 3 and info.initialized.sum() == 2
    inputs = tuple(t.clone().requires_grad_() for t in (prior.mean, prior.cov, control, z0))
    assert torch.autograd.gradcheck(f, inputs, eps=1e-6, atol=1e-7, rtol=1e-5)


def test_invalid_update_mode_raises() -> None:
    with pytest.raises(ValueError, match="update"):
        _ekf(update="batch")


def test_no_landmarks_and_nothing_visible() -> None:
    ekf = _ekf()
    for L in (0, 3):
        belief = _belief(torch.zeros(2, L, dtype=torch.bool), seed=31)
        post, info = ekf.update(belief, torch.zeros(2, L, 2, dtype=F64), torch.zeros(2, L, dtype=torch.bool))
        torch.testing.assert_close(post.mean, belief.mean, rtol=0, atol=0)
        assert torch.equal(post.cov, belief.cov)
        assert info.nis.shape == (2, L) and info.innovation.shape == (2, L, 2) and not info.updated.any()


def test_config_filter_update() -> None:
    """``filter.update`` reaches the simulator's filter; a bad value is one line naming key and value."""
    from torchslam.config import build
    from torchslam.config.sim import ControllerConfig, FilterConfig, NoiseConfig, SensorConfig

    groups = dict(noise=NoiseConfig(), sensor=SensorConfig(), controller=ControllerConfig())
    assert build.simulator(**groups, filter=FilterConfig()).ekf.update_mode == FilterConfig.update
    assert build.simulator(**groups, filter=FilterConfig(update="joint")).ekf.update_mode == "joint"
    with pytest.raises(build.ConfigError, match=r"filter\.update.*'stacked'") as exc:
        build.simulator(**groups, filter=FilterConfig(update="stacked"))
    assert "\n" not in str(exc.value)
