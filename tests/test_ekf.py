"""Tests of the batched EKF-SLAM filter against autograd, per-element loops, a dense textbook EKF and the
closed-form linear Kalman prediction. float64 is the reference; the exact comparisons use the Python
floats below, so they also hold the noise buffers to float64 precision.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from scipy.stats import chi2

from torchslam import EKFSLAM, Belief, MotionModel, RangeBearingSensor, csrc, initial_belief, landmark_errors

F64 = torch.float64

SIG_T, SIG_TH, FLOOR_T, FLOOR_TH = 0.05, 0.1, 0.01, 0.005  # [m/m, rad/rad, m, rad]
SIG_R, SIG_B = 0.1, 0.035  # [m, rad]
SIG_R_PROP = 0.03  # [m/m] range std per metre of range of the proportional noise model


def _models(
    gate_prob: float | None = None,
    joseph: str = "expanded",
    update: str = "sequential",
    noise_model: str = "constant",
    backend: str = "auto",
    **motion_kw: float,
) -> tuple[MotionModel, RangeBearingSensor, EKFSLAM]:
    kw = dict(sigma_trans=SIG_T, sigma_theta=SIG_TH, floor_trans=FLOOR_T, floor_theta=FLOOR_TH) | motion_kw
    motion = MotionModel(**kw)
    sig_r = SIG_R if noise_model == "constant" else SIG_R_PROP
    sensor = RangeBearingSensor(
        sigma_range=sig_r, sigma_bearing=SIG_B, max_range=4.0, noise_model=noise_model
    )
    ekf = EKFSLAM(motion, sensor, gate_prob=gate_prob, joseph=joseph, update=update, backend=backend)
    return motion, sensor, ekf


def _random_belief(init: torch.Tensor, dtype: torch.dtype, seed: int) -> Belief:
    """Random SPD belief over the pose and the initialised slots of ``init (B, L)``; zero elsewhere."""
    gen = torch.Generator().manual_seed(seed)
    B, L = init.shape
    d = 3 + 2 * L
    mask = torch.cat((torch.ones(B, 3, dtype=torch.bool), init.repeat_interleave(2, dim=1)), dim=1)
    A = 0.1 * torch.randn(B, d, d, generator=gen, dtype=dtype)
    cov = A @ A.mT + 1e-3 * torch.eye(d, dtype=dtype)
    cov = cov * (mask[:, :, None] & mask[:, None, :])
    cov = 0.5 * (cov + cov.mT)  # A @ A^T is symmetric only to round-off on some CPUs' BLAS kernels
    mean = torch.cat(
        (
            torch.randn(B, 2, generator=gen, dtype=dtype),
            (2 * torch.rand(B, 1, generator=gen, dtype=dtype) - 1) * math.pi,
            4 * torch.randn(B, 2 * L, generator=gen, dtype=dtype),
        ),
        dim=1,
    )
    return Belief(mean * mask, cov, init.clone())


def _uninit_eye(init: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
    """``(B, d, d)`` identity on the rows/cols of uninitialised slots, zero elsewhere."""
    B = init.shape[0]
    diag = torch.cat((torch.zeros(B, 3, dtype=dtype), (~init).repeat_interleave(2, dim=1).to(dtype)), dim=1)
    return torch.diag_embed(diag)


def _assert_uninit_rows_zero(belief: Belief) -> None:
    B, L = belief.initialized.shape
    rows = torch.cat((torch.zeros(B, 3, dtype=torch.bool), (~belief.initialized).repeat_interleave(2, 1)), 1)
    assert (belief.cov[rows] == 0).all()
    assert (belief.cov.mT[rows] == 0).all()


# (a) gradients ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("noise_model", ["constant", "proportional"])
@pytest.mark.parametrize("joseph", ["expanded", "full"])
def test_gradcheck_one_step(joseph: str, noise_model: str) -> None:
    """predict + update (one landmark fused, one initialised) wrt prior mean, cov, control, measurement;
    the proportional R depends on the prior mean (predicted range) and the measurement (initialisation)."""
    _, sensor, ekf = _models(joseph=joseph, noise_model=noise_model)
    init = torch.tensor([[True, False], [True, False]])
    prior = _random_belief(init, F64, seed=0)
    mean0 = prior.mean.clone()
    mean0[:, 3:5] = mean0[:, :2] + torch.tensor([[1.5, 0.5], [-1.0, 1.2]], dtype=F64)  # landmark near
    cov5 = prior.cov[:, :5, :5].clone()
    control = torch.tensor([[0.3, 0.2], [0.25, -0.15]], dtype=F64)
    z = torch.tensor([[[1.4, 0.3], [2.0, -1.0]], [[1.6, 2.0], [2.5, 0.4]]], dtype=F64)
    visible = torch.tensor([[True, True], [True, True]])

    def f(mean, cov5, control, z):
        cov = F.pad(0.5 * (cov5 + cov5.mT), (0, 2, 0, 2))
        post, info = ekf.step(Belief(mean, cov, init), control, z, visible)
        return post.mean, post.cov, info.nis

    post, info = ekf.step(Belief(mean0, F.pad(cov5, (0, 2, 0, 2)), init), control, z, visible)
    assert info.updated[:, 0].all() and info.initialized[:, 1].all()
    inputs = tuple(t.clone().requires_grad_() for t in (mean0, cov5, control, z))
    assert torch.autograd.gradcheck(f, inputs, eps=1e-6, atol=1e-7, rtol=1e-5)


# (b) batching -----------------------------------------------------------------------------------------
def _mixed_batch(simulate, B: int, L: int, steps: int, seed: int):
    """Different maps, starts, controls and visibility patterns; some slots initialised in the prior."""
    motion, sensor, _ = _models()
    gen = torch.Generator().manual_seed(seed)
    landmarks = 5 * (2 * torch.rand(B, L, 2, generator=gen, dtype=F64) - 1)
    start = torch.cat(
        (torch.randn(B, 2, generator=gen, dtype=F64), torch.rand(B, 1, generator=gen, dtype=F64)), 1
    )
    drive = simulate(motion, sensor, landmarks, start, steps, gen)
    init = torch.rand(B, L, generator=gen) < 0.4
    prior = _random_belief(init, F64, seed=seed + 1)
    # the prior pose and initialised landmarks near the truth
    mean = prior.mean.clone()
    mean[:, :3] = start
    lm_flat = landmarks.reshape(B, -1) + 0.1 * torch.randn(B, 2 * L, generator=gen, dtype=F64)
    mean[:, 3:] = torch.where(init.repeat_interleave(2, 1), lm_flat, mean[:, 3:])
    return Belief(mean, prior.cov, init), drive


def _run(ekf: EKFSLAM, belief: Belief, drive, active=None):
    infos = []
    for k in range(drive.controls.shape[0]):
        belief, info = ekf.step(belief, drive.controls[k], drive.z[k], drive.visible[k], active)
        infos.append(info)
    return belief, infos


@pytest.mark.parametrize("gate_prob", [None, 0.99])
def test_batched_equals_per_element_loop(simulate, gate_prob: float | None) -> None:
    B, L, steps = 6, 5, 12
    _, _, ekf = _models(gate_prob=gate_prob)
    prior, drive = _mixed_batch(simulate, B, L, steps, seed=3)
    # one element sees nothing at all, one gets an outlier (gated when gating is on)
    drive.visible[:, 0] = False
    drive.z[4, 1, :, 0] += 3.0
    assert drive.visible.any(2).sum() > steps  # several elements see something
    batched, b_infos = _run(ekf, prior, drive)
    for b in range(B):
        one = Belief(prior.mean[b : b + 1], prior.cov[b : b + 1], prior.initialized[b : b + 1])
        sub = drive._replace(**{k: v[:, b : b + 1] for k, v in drive._asdict().items() if k != "poses"})
        single, s_infos = _run(ekf, one, sub)
        torch.testing.assert_close(batched.mean[b : b + 1], single.mean, rtol=0, atol=1e-10)
        torch.testing.assert_close(batched.cov[b : b + 1], single.cov, rtol=0, atol=1e-10)
        assert torch.equal(batched.initialized[b : b + 1], single.initialized)
        for bi, si in zip(b_infos, s_infos):
            torch.testing.assert_close(bi.nis[b : b + 1], si.nis, rtol=0, atol=1e-10)
            for field in ("updated", "initialized", "gated"):
                assert torch.equal(getattr(bi, field)[b : b + 1], getattr(si, field))
    if gate_prob is not None:
        assert b_infos[4].gated[1].any()


def test_inactive_filters_are_unchanged(simulate) -> None:
    _, _, ekf = _models()
    prior, drive = _mixed_batch(simulate, 4, 3, 5, seed=4)
    active = torch.tensor([True, False, True, False])
    post, infos = _run(ekf, prior, drive, active)
    torch.testing.assert_close(post.mean[~active], prior.mean[~active], rtol=0, atol=1e-15)
    assert torch.equal(post.cov[~active], prior.cov[~active])
    assert not any(i.updated[~active].any() or i.initialized[~active].any() for i in infos)


# (c) Joseph forms -------------------------------------------------------------------------------------
@pytest.mark.parametrize("dtype, tol", [(torch.float64, 1e-10), (torch.float32, 1e-4)])
def test_joseph_expanded_equals_full(simulate, dtype: torch.dtype, tol: float) -> None:
    prior, drive = _mixed_batch(simulate, 5, 4, 15, seed=5)
    prior = Belief(prior.mean.to(dtype), prior.cov.to(dtype), prior.initialized)
    drive = drive._replace(controls=drive.controls.to(dtype), z=drive.z.to(dtype))
    outs = []
    for joseph in ("expanded", "full"):
        _, _, ekf = _models(joseph=joseph)
        outs.append(_run(ekf, prior, drive)[0])
    torch.testing.assert_close(outs[0].mean, outs[1].mean, rtol=0, atol=tol)
    torch.testing.assert_close(outs[0].cov, outs[1].cov, rtol=0, atol=tol)


# (d) dense textbook EKF and the closed-form linear prediction -----------------------------------------
def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


class DenseEKF:
    """Textbook EKF-SLAM (Thrun et al., Table 10.1 with state augmentation), numpy float64.

    The state grows as landmarks are first seen: ``[x, y, theta, m_(order[0]), m_(order[1]), ...]``.
    ``sig_r_prop``: the range-proportional noise model instead, ``R(r) = diag((sig_r_prop r)^2, SIG_B^2)``
    at the predicted range ``r`` in the update and at the measured range in the initialisation.
    """

    def __init__(
        self, mu: np.ndarray, P: np.ndarray, order: list[int], sig_r_prop: float | None = None
    ) -> None:
        self.mu, self.P, self.order = mu.copy(), P.copy(), list(order)
        self.R = np.diag([SIG_R**2, SIG_B**2])
        self.sig_r_prop = sig_r_prop

    def _R(self, r: float) -> np.ndarray:
        return self.R if self.sig_r_prop is None else np.diag([(self.sig_r_prop * r) ** 2, SIG_B**2])

    def predict(self, u: np.ndarray, sig: tuple[float, float, float, float]) -> None:
        s_t, s_th, f_t, f_th = sig
        n = len(self.mu)
        x, y, th = self.mu[:3]
        d, dth = u
        Fm = np.eye(n)
        Fm[0, 2], Fm[1, 2] = -d * math.sin(th), d * math.cos(th)
        W = np.zeros((n, 2))
        W[0, 0], W[1, 0], W[2, 1] = math.cos(th), math.sin(th), 1.0
        M = np.diag([(s_t * abs(d) + f_t) ** 2, (s_th * abs(dth) + f_th) ** 2])
        self.mu[:3] = [x + d * math.cos(th), y + d * math.sin(th), _wrap(th + dth)]
        self.P = Fm @ self.P @ Fm.T + W @ M @ W.T

    def update(self, z: np.ndarray, visible: np.ndarray) -> list[float]:
        nis = []
        for j in range(len(visible)):
            if not visible[j]:
                continue
            n = len(self.mu)
            if j in self.order:
                k = 3 + 2 * self.order.index(j)
                dx, dy = self.mu[k] - self.mu[0], self.mu[k + 1] - self.mu[1]
                q = dx * dx + dy * dy
                r = math.sqrt(q)
                zhat = np.array([r, _wrap(math.atan2(dy, dx) - self.mu[2])])
                H = np.zeros((2, n))
                H[:, :3] = [[-dx / r, -dy / r, 0.0], [dy / q, -dx / q, -1.0]]
                H[:, k : k + 2] = [[dx / r, dy / r], [-dy / q, dx / q]]
                R = self._R(r)  # at the predicted range
                S = H @ self.P @ H.T + R
                K = self.P @ H.T @ np.linalg.inv(S)
                nu = z[j] - zhat
                nu[1] = _wrap(nu[1])
                nis.append(float(nu @ np.linalg.inv(S) @ nu))
                self.mu = self.mu + K @ nu
                A = np.eye(n) - K @ H
                self.P = A @ self.P @ A.T + K @ R @ K.T
            else:
                r, b = z[j]
                a = self.mu[2] + b
                m = self.mu[:2] + r * np.array([math.cos(a), math.sin(a)])
                Gx = np.array([[1.0, 0.0, -r * math.sin(a)], [0.0, 1.0, r * math.cos(a)]])
                Gz = np.array([[math.cos(a), -r * math.sin(a)], [math.sin(a), r * math.cos(a)]])
                Gfull = np.zeros((2, n))
                Gfull[:, :3] = Gx
                Pmm = Gx @ self.P[:3, :3] @ Gx.T + Gz @ self._R(r) @ Gz.T  # at the measured range
                cross = Gfull @ self.P
                self.P = np.block([[self.P, cross.T], [cross, Pmm]])
                self.mu = np.concatenate((self.mu, m))
                self.order.append(j)
        self.mu[2] = _wrap(self.mu[2])
        return nis

    def slots(self, L: int) -> tuple[np.ndarray, np.ndarray]:
        """Mean ``(3 + 2L,)`` and covariance in the library's slot layout (zeros where unseen)."""
        idx = [0, 1, 2] + [3 + 2 * j + c for j in self.order for c in (0, 1)]
        mu, P = np.zeros(3 + 2 * L), np.zeros((3 + 2 * L, 3 + 2 * L))
        mu[idx] = self.mu
        P[np.ix_(idx, idx)] = self.P
        return mu, P


def _assert_close_scaled(actual: torch.Tensor, expected: np.ndarray, tol: float) -> None:
    """``max |actual - expected| <= tol * max(1, max |expected|)``."""
    assert tuple(actual.shape) == expected.shape
    if expected.size == 0:
        return
    err = np.abs(actual.detach().numpy() - expected).max()
    assert err <= tol * max(1.0, np.abs(expected).max()), err


@pytest.mark.parametrize("case", ["fixed_heading", "general"])
def test_equals_dense_textbook_ekf(simulate, ring_landmarks, case: str) -> None:
    """Multi-step run, several landmarks first seen at different times, vs the dense reference, to 1e-9."""
    B, L, steps = 3, 6, 30
    gen = torch.Generator().manual_seed(7)
    if case == "fixed_heading":
        # theta known and constant: variance 0, no turn, no rotational noise -> motion linear in (x, y)
        sig = (SIG_T, 0.0, FLOOR_T, 0.0)
        pose_cov = torch.diag(torch.tensor([0.01, 0.02, 0.0], dtype=F64))
        start = torch.tensor([[-4.0, -0.5, 0.0], [-4.0, 0.5, 0.1], [0.5, -4.0, 1.5]], dtype=F64)
        controls = torch.tensor([0.3, 0.0], dtype=F64).expand(steps, B, 2)
    else:
        sig = (SIG_T, SIG_TH, FLOOR_T, FLOOR_TH)
        pose_cov = torch.diag(torch.tensor([0.01, 0.02, 0.003], dtype=F64))
        start = torch.tensor([[0.0, 0.0, 0.0], [1.0, -1.0, 2.0], [-2.0, 0.5, -2.5]], dtype=F64)
        controls = None
    motion, sensor, ekf = _models(
        sigma_trans=sig[0], sigma_theta=sig[1], floor_trans=sig[2], floor_theta=sig[3]
    )
    landmarks = ring_landmarks(B, L, F64)
    drive = simulate(motion, sensor, landmarks, start, steps, gen, controls=controls)
    belief = initial_belief(start, pose_cov, L)
    refs = [DenseEKF(start[b].numpy(), pose_cov.numpy(), []) for b in range(B)]
    first_seen = set()
    for k in range(steps):
        belief, info = ekf.step(belief, drive.controls[k], drive.z[k], drive.visible[k])
        for b, ref in enumerate(refs):
            ref.predict(drive.controls[k, b].numpy(), sig)
            nis = ref.update(drive.z[k, b].numpy(), drive.visible[k, b].numpy())
            mu, P = ref.slots(L)
            _assert_close_scaled(belief.mean[b], mu, 1e-9)
            _assert_close_scaled(belief.cov[b], P, 1e-9)
            _assert_close_scaled(info.nis[b][info.updated[b]], np.array(nis), 1e-9)
            assert belief.initialized[b].tolist() == [j in ref.order for j in range(L)]
            first_seen |= {(j, k) for j in range(L) if info.initialized[b, j]}
    assert len({k for _, k in first_seen}) >= 3, "landmarks should join at several different steps"
    assert belief.initialized.sum() >= B * L // 2
    if case == "fixed_heading":
        # theta stays deterministic: its row and column of the covariance are exactly zero
        assert (belief.cov[:, 2] == 0).all() and (belief.cov[:, :, 2] == 0).all()
        torch.testing.assert_close(belief.mean[:, 2], start[:, 2], rtol=0, atol=1e-15)


@pytest.mark.parametrize("backend", ["torch", "cpp"])
def test_proportional_noise_equals_dense_textbook_ekf(simulate, ring_landmarks, backend: str) -> None:
    """The range-proportional noise model against the dense reference with ``R`` at the predicted range
    (update) and at the measured range (initialisation), multi-step, to 1e-9, on either backend (``cpp``:
    the fused compiled step; skipped where it cannot be built). The joint update: test_ekf_joint.py."""
    if backend == "cpp" and (csrc.disabled() or csrc.ekf_extension() is None):
        pytest.skip(f"compiled EKF update unavailable: {csrc.ekf_extension_error()}")
    B, L, steps = 3, 6, 30
    gen = torch.Generator().manual_seed(8)
    sig = (SIG_T, SIG_TH, FLOOR_T, FLOOR_TH)
    pose_cov = torch.diag(torch.tensor([0.01, 0.02, 0.003], dtype=F64))
    start = torch.tensor([[0.0, 0.0, 0.0], [1.0, -1.0, 2.0], [-2.0, 0.5, -2.5]], dtype=F64)
    motion, sensor, ekf = _models(noise_model="proportional", backend=backend)
    landmarks = ring_landmarks(B, L, F64)
    drive = simulate(motion, sensor, landmarks, start, steps, gen)
    belief = initial_belief(start, pose_cov, L)
    refs = [DenseEKF(start[b].numpy(), pose_cov.numpy(), [], sig_r_prop=SIG_R_PROP) for b in range(B)]
    fused = 0
    for k in range(steps):
        with torch.no_grad():
            belief, info = ekf.step(belief, drive.controls[k], drive.z[k], drive.visible[k])
        for b, ref in enumerate(refs):
            ref.predict(drive.controls[k, b].numpy(), sig)
            nis = ref.update(drive.z[k, b].numpy(), drive.visible[k, b].numpy())
            mu, P = ref.slots(L)
            _assert_close_scaled(belief.mean[b], mu, 1e-9)
            _assert_close_scaled(belief.cov[b], P, 1e-9)
            _assert_close_scaled(info.nis[b][info.updated[b]], np.array(nis), 1e-9)
            fused += len(nis)
    assert fused > 100 and belief.initialized.sum() >= B * L // 2


@pytest.mark.parametrize("theta_var", [0.0, 0.01])
def test_predict_equals_closed_form_linear_kalman(theta_var: float) -> None:
    """Constant heading and command: P_k = F P_(k-1) F^T + Q with constant F, Q, i.e.
    P_k = F^k P_0 F^kT + sum_(i<k) F^i Q F^iT, and the mean moves by k * d (cos theta, sin theta)."""
    motion, _, ekf = _models(sigma_theta=0.0, floor_theta=0.0)
    B, L, steps = 2, 2, 8
    init = torch.ones(B, L, dtype=torch.bool)
    prior = _random_belief(init, F64, seed=11)
    cov0 = prior.cov.clone()
    cov0[:, 2, :] = 0.0
    cov0[:, :, 2] = 0.0
    cov0[:, 2, 2] = theta_var
    belief = Belief(prior.mean, cov0, init)
    d = 0.4  # [m]
    control = torch.tensor([d, 0.0], dtype=F64).expand(B, 2)
    th = prior.mean[:, 2]
    c, s = torch.cos(th), torch.sin(th)
    Fm = torch.eye(3 + 2 * L, dtype=F64).repeat(B, 1, 1)
    Fm[:, 0, 2], Fm[:, 1, 2] = -d * s, d * c
    Q = torch.zeros(B, 3 + 2 * L, 3 + 2 * L, dtype=F64)
    std = SIG_T * d + FLOOR_T
    Q[:, :2, :2] = std**2 * torch.stack(
        (torch.stack((c * c, c * s), -1), torch.stack((c * s, s * s), -1)), -2
    )
    for k in range(1, steps + 1):
        belief = ekf.predict(belief, control)
        Fk = torch.linalg.matrix_power(Fm, k)
        closed = Fk @ cov0 @ Fk.mT
        for i in range(k):
            Fi = torch.linalg.matrix_power(Fm, i)
            closed = closed + Fi @ Q @ Fi.mT
        torch.testing.assert_close(belief.cov, closed, rtol=1e-9, atol=1e-12)
        expected_pose = prior.mean[:, :3] + k * d * torch.stack((c, s, torch.zeros_like(c)), -1)
        torch.testing.assert_close(belief.mean[:, :3], expected_pose, rtol=0, atol=1e-12)
        torch.testing.assert_close(belief.mean[:, 3:], prior.mean[:, 3:], rtol=0, atol=0)


# (e) landmark initialisation --------------------------------------------------------------------------
def test_initialisation_covariance_and_cross_covariance() -> None:
    """A new landmark gets Gx Sxx Gx^T + Gz R Gz^T and cross-covariance Gx Sx*, using the pose posterior
    after the landmarks fused before it in the same step; unseen slots stay exactly zero."""
    _, sensor, ekf = _models()
    B, L = 2, 4
    init = torch.tensor([[True, False, True, False], [False, False, True, False]])
    prior = _random_belief(init, F64, seed=13)
    mean = prior.mean.clone()
    mean[:, 3:5] = mean[:, :2] + 2.0
    mean[:, 7:9] = mean[:, :2] - 1.5
    prior = Belief(mean, prior.cov, init)
    z = torch.tensor([[[2.0, 0.5], [2.5, 1.0], [2.0, -2.3], [1.0, 0.0]]], dtype=F64).expand(B, L, 2)
    # slot 0 (init in b=0) is fused first, then slot 1 is initialised; slot 2 is not seen; slot 3 not seen
    visible = torch.tensor([[True, True, False, False], [True, True, False, False]])
    post, info = ekf.update(prior, z, visible)
    assert info.initialized.tolist() == [[False, True, False, False], [True, True, False, False]]
    assert info.updated.tolist() == [[True, False, False, False], [False, False, False, False]]
    # the belief slot 1 is initialised from: after slot 0 was fused (b=0) or initialised (b=1)
    vis0 = torch.tensor([[True, False, False, False], [True, False, False, False]])
    before, _ = ekf.update(prior, z, vis0)
    R = torch.diag(torch.tensor([SIG_R**2, SIG_B**2], dtype=F64))
    for b in range(B):
        mu, P = before.mean[b], before.cov[b]
        r, bearing = z[b, 1]
        a = mu[2] + bearing
        Gx = torch.tensor([[1.0, 0.0, -r * math.sin(a)], [0.0, 1.0, r * math.cos(a)]], dtype=F64)
        Gz = torch.tensor([[math.cos(a), -r * math.sin(a)], [math.sin(a), r * math.cos(a)]], dtype=F64)
        m = mu[:2] + r * torch.stack((torch.cos(a), torch.sin(a)))
        torch.testing.assert_close(post.mean[b, 5:7], m, rtol=0, atol=1e-12)
        torch.testing.assert_close(
            post.cov[b, 5:7, 5:7], Gx @ P[:3, :3] @ Gx.T + Gz @ R @ Gz.T, rtol=1e-12, atol=1e-15
        )
        cross = Gx @ P[:3, :]
        others = [i for i in range(3 + 2 * L) if i not in (5, 6)]
        torch.testing.assert_close(post.cov[b, 5:7, others], cross[:, others], rtol=1e-12, atol=1e-15)
        torch.testing.assert_close(post.cov[b, others, 5:7], cross[:, others].T, rtol=1e-12, atol=1e-15)
        # the rest of the covariance is the belief it was initialised from
        torch.testing.assert_close(post.cov[b][others][:, others], P[others][:, others], rtol=0, atol=1e-15)
    assert post.initialized.tolist() == [[True, True, True, False], [True, True, True, False]]
    _assert_uninit_rows_zero(post)
    torch.testing.assert_close(post.mean[:, 9:], prior.mean[:, 9:], rtol=0, atol=0)


def test_uninitialised_rows_stay_zero_through_predict_and_update(simulate, ring_landmarks) -> None:
    motion, sensor, ekf = _models()
    B, L = 3, 6
    gen = torch.Generator().manual_seed(17)
    start = torch.tensor([[-3.0, -3.0, 0.0], [0.0, 0.0, 1.0], [3.0, 3.0, -2.0]], dtype=F64)
    drive = simulate(motion, sensor, ring_landmarks(B, L, F64) * 2.0, start, 25, gen)
    belief = initial_belief(start, 1e-3 * torch.eye(3, dtype=F64), L)
    for k in range(25):
        belief = ekf.predict(belief, drive.controls[k])
        _assert_uninit_rows_zero(belief)
        belief, _ = ekf.update(belief, drive.z[k], drive.visible[k])
        _assert_uninit_rows_zero(belief)
    assert belief.initialized.any() and not belief.initialized.all()


# (f) gating -------------------------------------------------------------------------------------------
def test_gating_rejects_a_huge_outlier_only_when_enabled() -> None:
    init = torch.tensor([[True]])
    prior = _random_belief(init, F64, seed=19)
    mean = prior.mean.clone()
    mean[:, 3:5] = mean[:, :2] + torch.tensor([2.0, 1.0], dtype=F64)
    prior = Belief(mean, prior.cov, init)
    _, sensor, _ = _models()
    z_good = sensor(prior.pose, prior.landmarks) + torch.tensor([0.05, 0.01], dtype=F64)
    z_bad = z_good + torch.tensor([30.0, 0.0], dtype=F64)  # [m]
    visible = torch.ones(1, 1, dtype=torch.bool)
    _, _, gated_ekf = _models(gate_prob=0.999)
    _, _, plain_ekf = _models()
    post, info = gated_ekf.update(prior, z_bad, visible)
    assert info.gated.tolist() == [[True]] and info.updated.tolist() == [[False]]
    torch.testing.assert_close(post.mean, prior.mean, rtol=0, atol=1e-15)
    torch.testing.assert_close(post.cov, prior.cov, rtol=0, atol=0)
    assert info.nis.tolist() == [[0.0]]
    post, info = plain_ekf.update(prior, z_bad, visible)
    assert info.gated.tolist() == [[False]] and info.updated.tolist() == [[True]]
    assert (post.mean - prior.mean).abs().max() > 1.0
    assert info.nis[0, 0] > -2 * math.log(1 - 0.999)
    # an ordinary measurement passes the gate and gives the ungated result
    post_g, info_g = gated_ekf.update(prior, z_good, visible)
    post_p, _ = plain_ekf.update(prior, z_good, visible)
    assert info_g.updated.tolist() == [[True]]
    torch.testing.assert_close(post_g.mean, post_p.mean, rtol=0, atol=0)
    torch.testing.assert_close(post_g.cov, post_p.cov, rtol=0, atol=0)


@pytest.mark.parametrize("gate_prob", [0.9, 0.99, 0.999])
def test_gate_threshold_is_the_chi2_2_quantile(gate_prob: float) -> None:
    """Innovations with NIS 2% below / above chi2.ppf(gate_prob, 2) are accepted / rejected."""
    init = torch.tensor([[True], [True]])
    prior = _random_belief(init, F64, seed=29)
    mean = prior.mean.clone()
    mean[:, 3:5] = mean[:, :2] + torch.tensor([[2.0, 1.0], [-1.0, 2.5]], dtype=F64)
    prior = Belief(mean, prior.cov, init)
    _, sensor, ekf = _models(gate_prob=gate_prob)
    Hx, Hm = (J[:, 0] for J in sensor.jacobians(prior.pose, prior.landmarks))
    H = torch.cat((Hx, Hm), dim=-1)
    S = H @ prior.cov[:, :5, :5] @ H.mT + torch.diag(torch.tensor([SIG_R**2, SIG_B**2], dtype=F64))
    direction = torch.tensor([[0.6, 0.8], [-0.8, 0.6]], dtype=F64)  # unit vectors
    threshold = chi2.ppf(gate_prob, 2)
    visible = torch.ones(2, 1, dtype=torch.bool)
    for scale, accepted in ((0.98, True), (1.02, False)):
        nu = math.sqrt(scale * threshold) * (torch.linalg.cholesky(S) @ direction[..., None])[..., 0]
        z = sensor(prior.pose, prior.landmarks)[:, 0] + nu
        _, info = ekf.update(prior, z[:, None], visible)
        assert info.updated[:, 0].tolist() == [accepted] * 2, scale
        assert info.gated[:, 0].tolist() == [not accepted] * 2, scale
        if accepted:
            torch.testing.assert_close(info.nis[:, 0], torch.full((2,), scale * threshold, dtype=F64))


def test_bearing_innovation_is_wrapped() -> None:
    """Predicted bearing just above -pi, measured just below +pi: a small correction, not ~2 pi."""
    init = torch.tensor([[True]])
    cov = torch.diag(torch.tensor([0.01, 0.01, 0.01, 0.01, 0.01], dtype=F64))[None]
    mean = torch.tensor([[0.0, 0.0, 0.0, -2.0, -0.01]], dtype=F64)  # bearing -pi + 0.005
    prior = Belief(mean, cov, init)
    z = torch.tensor([[[2.0, math.pi - 0.005]]], dtype=F64)
    _, _, ekf = _models()
    post, info = ekf.update(prior, z, torch.ones(1, 1, dtype=torch.bool))
    torch.testing.assert_close(info.innovation[0, 0, 1], torch.tensor(-0.01, dtype=F64), rtol=0, atol=1e-4)
    assert (post.mean - prior.mean).abs().max() < 0.05


# (g) long runs stay symmetric positive definite -------------------------------------------------------
# One float64 drive serves every long run: it depends on neither the filter's dtype nor its update mode
# (the float32 runs filter its float32 rounding). It is simulated once per module and extended when a
# longer run asks, and a run of N steps resumes from the final belief of a shorter run of the same dtype
# and mode in this module: the filter is deterministic, so the first steps are the same computation, and
# their per-step checks already passed. Each test still starts from scratch when it runs alone.
LONG_B, LONG_L = 4, 4


@pytest.fixture(scope="module")
def long_runs() -> dict:
    """Memo of the long runs: ``"drive"``: (float64 drive, its generator), ``(dtype, update)``: (steps,
    final belief)."""
    return {}


def _long_drive(runs: dict, simulate, ring_landmarks, steps: int):
    motion, sensor, _ = _models()
    if "drive" not in runs:
        start = torch.tensor(
            [[0.0, 0.0, 0.0], [1.0, 0.0, 1.0], [0.0, -1.0, 2.0], [-1.0, 1.0, -2.0]], dtype=F64
        )
        gen = torch.Generator().manual_seed(23)
        runs["drive"] = (
            simulate(motion, sensor, ring_landmarks(LONG_B, LONG_L, F64), start, steps, gen),
            gen,
        )
    drive, gen = runs["drive"]
    more = steps - drive.controls.shape[0]
    if more > 0:  # the same random drive, continued from its last pose with the same generator
        ext = simulate(motion, sensor, ring_landmarks(LONG_B, LONG_L, F64), drive.poses[-1], more, gen)
        drive = type(drive)(
            *(torch.cat((a, b[1:] if i == 1 else b)) for i, (a, b) in enumerate(zip(drive, ext)))
        )
        runs["drive"] = (drive, gen)
    return type(drive)(
        drive.controls[:steps], drive.poses[: steps + 1], drive.z[:steps], drive.visible[:steps]
    )


def _long_run_spd(runs: dict, simulate, ring_landmarks, dtype: torch.dtype, steps: int, update: str) -> None:
    _, _, ekf = _models(update=update)
    drive = _long_drive(runs, simulate, ring_landmarks, steps)
    done, belief = runs.get((dtype, update), (0, None))
    if belief is None or done > steps:
        done = 0
        P0 = torch.diag(torch.tensor([1e-3, 1e-3, 1e-4], dtype=dtype))
        belief = initial_belief(drive.poses[0].to(dtype), P0, LONG_L)
    controls, z = drive.controls.to(dtype), drive.z.to(dtype)
    covs, inits = [], []
    with torch.inference_mode():  # no autograd bookkeeping; the same kernels and values as without it
        for k in range(done, steps):
            belief, _ = ekf.step(belief, controls[k], z[k], drive.visible[k])
            covs.append(belief.cov)
            inits.append(belief.initialized)
    # every step, checked in one batch: symmetric, and PD on the initialised block <=> PD once the (exactly
    # zero) unseen rows get an identity
    cov, init = torch.stack(covs), torch.stack(inits)
    asym = (cov != cov.mT).flatten(1).any(1).nonzero()
    assert asym.numel() == 0, f"step {done + int(asym[0])}: not symmetric"
    eye = _uninit_eye(init.flatten(0, 1), dtype).unflatten(0, init.shape[:2])
    _, fail = torch.linalg.cholesky_ex(cov + eye)
    bad = (fail != 0).any(1).nonzero()
    assert bad.numel() == 0, f"step {done + int(bad[0])}: not positive definite"
    assert belief.initialized.all()
    _assert_uninit_rows_zero(belief)
    assert torch.linalg.eigvalsh(belief.cov).min() > 0
    # the estimate is still sensible: pose within a few sigma of the truth
    err = belief.pose[:, :2] - drive.poses[-1, :, :2].to(dtype)
    assert (err.norm(dim=-1) < 1.0).all()
    runs[(dtype, update)] = (steps, belief)


@pytest.mark.parametrize("update", ["sequential", "joint"])
@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_long_run_stays_spd(long_runs, simulate, ring_landmarks, dtype: torch.dtype, update: str) -> None:
    _long_run_spd(long_runs, simulate, ring_landmarks, dtype, steps=2000, update=update)


@pytest.mark.slow
@pytest.mark.parametrize("update", ["sequential", "joint"])
@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_very_long_run_stays_spd(
    long_runs, simulate, ring_landmarks, dtype: torch.dtype, update: str
) -> None:
    _long_run_spd(long_runs, simulate, ring_landmarks, dtype, steps=10_000, update=update)


# (h) no landmarks -------------------------------------------------------------------------------------
def test_no_landmarks() -> None:
    motion, _, ekf = _models()
    pose = torch.tensor([[0.0, 0.0, 0.1], [1.0, 2.0, -0.3]], dtype=F64)
    pose_cov = 1e-2 * torch.eye(3, dtype=F64)
    belief = initial_belief(pose, pose_cov, 0)
    assert (
        belief.mean.shape == (2, 3) and belief.cov.shape == (2, 3, 3) and belief.initialized.shape == (2, 0)
    )
    control = torch.tensor([[0.5, 0.2], [0.3, -0.1]], dtype=F64)
    post, info = ekf.step(
        belief, control, torch.zeros(2, 0, 2, dtype=F64), torch.zeros(2, 0, dtype=torch.bool)
    )
    torch.testing.assert_close(post.mean, motion(pose, control), rtol=0, atol=1e-15)
    G, _ = motion.jacobians(pose, control)
    torch.testing.assert_close(post.cov, G @ pose_cov @ G.mT + motion.process_cov(pose, control))
    assert info.nis.shape == (2, 0) and info.innovation.shape == (2, 0, 2)
    assert landmark_errors(post, torch.zeros(2, 0, 2, dtype=F64)).shape == (2, 0)


def test_initial_belief_and_landmark_errors() -> None:
    pose = torch.tensor([[1.0, 2.0, 0.5]], dtype=F64)
    belief = initial_belief(pose, torch.eye(3, dtype=F64), 2)
    assert belief.mean.tolist() == [[1.0, 2.0, 0.5, 0.0, 0.0, 0.0, 0.0]]
    assert (belief.cov[:, 3:] == 0).all() and (belief.cov[:, :, 3:] == 0).all()
    assert not belief.initialized.any()
    est = Belief(
        torch.tensor([[1.0, 2.0, 0.5, 3.0, 4.0, 9.0, 9.0]], dtype=F64),
        belief.cov,
        torch.tensor([[True, False]]),
    )
    truth = torch.tensor([[[2.0, 2.0], [0.0, 0.0]]], dtype=F64)
    assert landmark_errors(est, truth).tolist() == [[5.0, 0.0]]


def test_invalid_options_raise() -> None:
    motion, sensor, _ = _models()
    with pytest.raises(ValueError, match="update"):
        EKFSLAM(motion, sensor, update="parallel")
    with pytest.raises(ValueError, match="joseph"):
        EKFSLAM(motion, sensor, joseph="dense")
    with pytest.raises(ValueError, match="gate_prob"):
        EKFSLAM(motion, sensor, gate_prob=1.0)
