"""Tests of ``EKFSLAM(update_iterations=n)``: the iterated EKF update, Gauss-Newton on one reading's MAP cost
(torchslam/ekf/filter.py, module docstring "Iterated update").

References: today's one-step update (``n = 1``, bit for bit, every backend and error); the EKF itself where
nothing relinearises (a tiny covariance); an independent minimiser of the MAP cost (``scipy.optimize``,
dense numpy) where the measurement is strongly nonlinear; the invariant error's transport written densely.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.optimize import least_squares
from test_ekf_invariant import _T
from test_ekf_joint import _belief, _measure

from torchslam import EKFSLAM, Belief, MotionModel, RangeBearingSensor, csrc
from torchslam.config import build
from torchslam.config.replay import MrclamDatasetConfig, ReplayConfig
from torchslam.ekf import compiled
from torchslam.replay import replay
from torchslam.types import POSE_DIM

F64 = torch.float64
SIG_R, SIG_B = 0.1, 0.035  # [m, rad]


def _ekf(n: int = 1, error: str = "additive", backend: str = "torch", **kw) -> EKFSLAM:
    motion = MotionModel(sigma_trans=0.05, sigma_theta=0.1, floor_trans=0.01, floor_theta=0.005)
    sensor = RangeBearingSensor(sigma_range=SIG_R, sigma_bearing=SIG_B, max_range=6.0)
    return EKFSLAM(motion, sensor, backend=backend, error=error, update_iterations=n, **kw)


def _one_slot(B: int = 4) -> tuple[torch.Tensor, torch.Tensor]:
    """``init (B, 3)`` all initialised, ``visible (B, 3)`` slot 1 only."""
    visible = torch.zeros(B, 3, dtype=torch.bool)
    visible[:, 1] = True
    return torch.ones(B, 3, dtype=torch.bool), visible


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _residual(x: np.ndarray, z: np.ndarray, i: int) -> np.ndarray:
    """``z - h(x)`` of the landmark at state index ``i`` (bearing wrapped), dense numpy."""
    dx, dy = x[i] - x[0], x[i + 1] - x[1]
    return np.array([z[0] - math.hypot(dx, dy), _wrap(z[1] - (math.atan2(dy, dx) - x[2]))])


def _map_cost(x: np.ndarray, mu: np.ndarray, P: np.ndarray, z: np.ndarray, i: int) -> float:
    """The MAP cost ``|x - mu|^2_{P^-1} + |z - h(x)|^2_{R^-1}`` of one reading (the heading difference
    wrapped)."""
    e = x - mu
    e[2] = _wrap(e[2])
    r = _residual(x, z, i)
    return float(e @ np.linalg.solve(P, e) + r @ np.diag([SIG_R**-2, SIG_B**-2]) @ r)


def _map_solution(mu: np.ndarray, P: np.ndarray, z: np.ndarray, i: int, x0: np.ndarray) -> np.ndarray:
    """The minimiser of :func:`_map_cost` by scipy's trust-region least squares on the whitened residuals
    (independent of the filter's algebra), from ``x0``."""
    W = np.linalg.cholesky(np.linalg.inv(P)).T  # W^T W = P^-1

    def f(x: np.ndarray) -> np.ndarray:
        e = x - mu
        e[2] = _wrap(e[2])
        return np.concatenate((W @ e, _residual(x, z, i) / np.array([SIG_R, SIG_B])))

    return least_squares(f, x0, xtol=1e-15, ftol=1e-15, gtol=1e-15, method="lm").x


def _nonlinear_case() -> tuple[Belief, torch.Tensor, torch.Tensor]:
    """One filter, one landmark 0.6 m ahead, pose std 0.5 m / 0.6 rad, landmark std 0.4 m (correlated):
    a reading far from the prediction, where one linearisation is poor."""
    mean = torch.tensor([[0.0, 0.0, 0.3, 0.6, 0.1]], dtype=F64)
    A = torch.tensor(
        [
            [0.5, 0.0, 0.0, 0.0, 0.0],
            [0.1, 0.45, 0.0, 0.0, 0.0],
            [0.05, -0.1, 0.6, 0.0, 0.0],
            [0.2, 0.0, 0.1, 0.35, 0.0],
            [0.0, 0.15, -0.05, 0.05, 0.4],
        ],
        dtype=F64,
    )
    cov = (A @ A.mT)[None]
    z = torch.tensor([[[1.1, -0.5]]], dtype=F64)  # [m, rad]
    return Belief(mean, cov, torch.ones(1, 1, dtype=torch.bool)), z, torch.ones(1, 1, dtype=torch.bool)


@pytest.mark.parametrize(
    ("error", "backend"), [("additive", "torch"), ("additive", "auto"), ("invariant", "torch")]
)
def test_one_iteration_is_todays_update_bit_for_bit(error: str, backend: str) -> None:
    """``update_iterations=1`` is the filter as it was: the same numbers to the last bit, the compiled
    update still used where it applies, and a whole step (predict + update) alike."""
    init, visible = _one_slot()
    bel = _belief(init, seed=3)
    z = _measure(_ekf(), bel, seed=4, noise=3.0)
    motion = MotionModel(sigma_trans=0.05, sigma_theta=0.1, floor_trans=0.01, floor_theta=0.005)
    sensor = RangeBearingSensor(sigma_range=SIG_R, sigma_bearing=SIG_B, max_range=6.0)
    today = EKFSLAM(motion, sensor, backend=backend, error=error)  # the constructor as it was called
    one = _ekf(1, error=error, backend=backend)
    assert one.update_iterations == 1
    for a, b in zip(today.update(bel, z, visible), one.update(bel, z, visible), strict=True):
        for x, y in zip(a, b, strict=True):
            assert torch.equal(x, y)
    u = torch.tensor([[0.2, 0.05]], dtype=F64).expand(4, 2)
    a, _ = today.step(bel, u, z, visible)
    b, _ = one.step(bel, u, z, visible)
    assert torch.equal(a.mean, b.mean) and torch.equal(a.cov, b.cov)
    if backend == "auto" and csrc.ekf_extension() is not None:
        assert compiled.extension(one, bel.mean, bel.cov, z) is not None
        assert compiled.extension(_ekf(2, backend="auto"), bel.mean, bel.cov, z) is None  # torch for n > 1


def test_iterations_equal_the_ekf_where_nothing_relinearises() -> None:
    """A tiny covariance (std ~1e-4): the correction is tiny, so relinearising at it changes nothing to
    first order and three steps give the EKF's posterior to tight tolerance."""
    init, visible = _one_slot()
    bel = _belief(init, seed=5, scale=1e-6)
    z = _measure(_ekf(), bel, seed=6, noise=1.0)
    ekf, _ = _ekf(1).update(bel, z, visible)
    it, info = _ekf(3).update(bel, z, visible)
    assert bool(info.updated[:, 1].all())
    assert (ekf.mean - bel.mean).abs().max() > 1e-6  # the test has power: the mean moved
    torch.testing.assert_close(it.mean, ekf.mean, rtol=0, atol=1e-10)
    torch.testing.assert_close(it.cov, ekf.cov, rtol=1e-7, atol=1e-14)


def test_iterations_minimise_the_map_cost_where_the_reading_is_nonlinear() -> None:
    """Large prior, close landmark: one step leaves the MAP cost well above its minimum; more steps lower
    it, and enough of them reach the minimiser found independently (scipy, dense numpy)."""
    bel, z, visible = _nonlinear_case()
    mu, P, zz = bel.mean[0].numpy(), bel.cov[0].numpy(), z[0, 0].numpy()
    cost = {}
    for n in (1, 2, 3, 30):
        post, info = _ekf(n).update(bel, z, visible)
        assert bool(info.updated.all()) and not bool(info.gated.any())
        x = post.mean[0].numpy()
        cost[n] = _map_cost(x, mu, P, zz, POSE_DIM)
    x_map = _map_solution(mu, P, zz, POSE_DIM, x0=mu.copy())
    best = _map_cost(x_map, mu, P, zz, POSE_DIM)
    assert cost[1] > best + 0.5, (cost, best)  # the case is nonlinear: the EKF is far from the MAP
    assert cost[2] < cost[1] and cost[3] < cost[1], cost
    assert cost[30] == pytest.approx(best, rel=1e-9, abs=1e-9), (cost, best)
    post, _ = _ekf(30).update(bel, z, visible)
    x = post.mean[0].numpy()
    np.testing.assert_allclose(x[[0, 1, 3, 4]], x_map[[0, 1, 3, 4]], rtol=0, atol=1e-7)
    assert abs(_wrap(x[2] - x_map[2])) < 1e-7
    # the NIS and the innovation are the prior linearisation's, as the EKF's
    _, first = _ekf(1).update(bel, z, visible)
    _, info = _ekf(30).update(bel, z, visible)
    assert torch.equal(info.nis, first.nis) and torch.equal(info.innovation, first.innovation)


def test_invariant_iterations_take_the_additive_steps_and_transport_the_whole_correction() -> None:
    """``error="invariant"``: the mean is the additive iterated one; the covariance is the additive
    posterior carried from the prior mean's error coordinates to the posterior's, ``M = T(mu+)^-1 T(mu-)``."""
    init, visible = _one_slot()
    bel = _belief(init, seed=1)
    z = _measure(_ekf(), bel, seed=2, noise=3.0)
    add, _ = _ekf(3).update(bel, z, visible)
    inv, _ = _ekf(3, error="invariant").update(bel, z, visible)
    torch.testing.assert_close(inv.mean, add.mean, rtol=0, atol=1e-14)
    M = torch.linalg.solve(_T(add.mean), _T(bel.mean))
    torch.testing.assert_close(inv.cov, M @ add.cov @ M.mT, rtol=1e-12, atol=1e-13)
    one, _ = _ekf(1).update(bel, z, visible)
    assert not torch.allclose(add.mean, one.mean)  # the test has power: the iterations moved the mean


def test_the_gate_is_decided_on_the_prior_linearisation() -> None:
    """A reading the EKF gates is gated at every step count and moves nothing; one it accepts is
    accepted, whatever the relinearised NIS would say."""
    bel, z, visible = _nonlinear_case()
    _, first = _ekf(1).update(bel, z, visible)
    nis = float(first.nis[0, 0])
    for gate_prob, gated in ((1 - math.exp(-0.4 * nis), True), (1 - math.exp(-0.6 * nis), False)):
        for n in (1, 3):
            ekf = _ekf(n, gate_prob=gate_prob)  # threshold 0.8 nis (gated) or 1.2 nis (accepted)
            post, info = ekf.update(bel, z, visible)
            assert bool(info.gated[0, 0]) is gated
            if gated:
                assert torch.equal(post.mean, bel.mean) and torch.equal(post.cov, bel.cov)


def test_the_replay_with_iterations_runs_the_torch_update() -> None:
    """A replay of a simulated log with ``n = 3``: the auto backend (compiled where it applies) gives the
    torch backend's numbers, the iterated update is what changed them, and nothing is gated here."""
    from test_replay_options import SENSOR, biased_log

    log = biased_log(2, bias=0.0, T=150)
    motion = MotionModel(sigma_trans=0.05, sigma_theta=0.05, floor_trans=0.002, floor_theta=0.002)
    sensor = RangeBearingSensor(**SENSOR)
    with torch.inference_mode():
        auto = replay(log, EKFSLAM(motion, sensor, update_iterations=3))
        torch_ = replay(log, EKFSLAM(motion, sensor, backend="torch", update_iterations=3))
        one = replay(log, EKFSLAM(motion, sensor))
    torch.testing.assert_close(auto.poses, torch_.poses, rtol=0, atol=1e-12)
    assert not torch.equal(auto.poses, one.poses)
    assert auto.status.tolist() == one.status.tolist()


@pytest.mark.parametrize("bad", [0, -2, 2.5, True, "3", None])
def test_bad_iterations_are_refused_naming_the_key(bad) -> None:
    with pytest.raises(ValueError, match=r"^update_iterations: must be an integer >= 1, got "):
        _ekf(bad)
    c = ReplayConfig(dataset=MrclamDatasetConfig(path="x", update_iterations=bad))
    with pytest.raises(build.ConfigError, match=r"^dataset\.update_iterations: must be an integer >= 1") as e:
        build.replay_filter(c)
    assert len(str(e.value).splitlines()) == 1


def test_iterations_refuse_the_modes_they_do_not_implement() -> None:
    with pytest.raises(ValueError, match=r"^update_iterations: 2 needs update='sequential'"):
        _ekf(2, update="joint")
    with pytest.raises(ValueError, match=r"^update_iterations: 2 needs .* retraction='exponential'"):
        _ekf(2, error="invariant", retraction="exponential")
    c = ReplayConfig(
        dataset=MrclamDatasetConfig(
            path="x", error="invariant", retraction="exponential", update_iterations=2
        )
    )
    with pytest.raises(build.ConfigError, match=r"^dataset\.update_iterations: 2 needs"):
        build.replay_filter(c)
    assert build.replay_filter(ReplayConfig(dataset=MrclamDatasetConfig(path="x")))[0].update_iterations == 1
