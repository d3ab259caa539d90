"""The consistency metrics: pose squared error and pose NEES (torchslam.consistency, torchslam.evaluation)."""

import torch

from torchslam import MotionModel, RangeBearingSensor, initial_belief
from torchslam.consistency import nees, pose_errors
from torchslam.evaluation import METRICS, pose_consistency
from torchslam.noise import GroupedNoise
from torchslam.rollout import LegResult, Simulator
from torchslam.types import Belief

F64 = torch.float64


def _leg(true_pose, mean, cov):
    B = true_pose.shape[0]
    z = torch.zeros(B, dtype=F64)
    bel = Belief(mean, cov, torch.zeros(B, 0, dtype=torch.bool))
    return LegResult(true_pose, bel, z, z, z, z, z, z, z.long(), torch.ones(B, dtype=torch.bool))


def test_values_against_hand_computation():
    cov = torch.diag(torch.tensor([0.04, 0.01, 0.0025], dtype=F64)).expand(3, 3, 3).clone()
    mean = torch.tensor([[1.0, 2.0, 3.1], [0.0, 0.0, 0.0], [5.0, 5.0, -3.1]], dtype=F64)
    true = mean.clone()
    true[0, :2] += torch.tensor([0.2, -0.1], dtype=F64)  # NEES 0.04/0.04 + 0.01/0.01 = 2
    true[2, 2] = 3.1  # heading error wraps: 3.1 - (-3.1) = 6.2 -> 6.2 - 2 pi
    sq, nees = pose_consistency(_leg(true, mean, cov))
    e2 = 6.2 - 2 * torch.pi
    torch.testing.assert_close(sq, torch.tensor([0.05, 0.0, 0.0], dtype=F64))
    torch.testing.assert_close(nees, torch.tensor([2.0, 0.0, e2**2 / 0.0025], dtype=F64))
    # a singular covariance (noise free) with zero error is consistent, not NaN
    sq0, nees0 = pose_consistency(_leg(mean, mean, torch.zeros(3, 3, 3, dtype=F64)))
    assert torch.equal(nees0, torch.zeros(3, dtype=F64)) and torch.equal(sq0, torch.zeros(3, dtype=F64))
    assert {"pose_sq_error", "pose_nees"} <= set(METRICS)


def test_shared_helpers_broadcast_and_match_solve():
    """pose_errors and nees work on any leading dims; on a regular covariance the pseudo-inverse NEES is
    the ``solve`` one, and swapping truth and estimate negates the error and keeps the NEES."""
    g = torch.Generator().manual_seed(0)
    true = 3.0 * torch.randn(4, 5, 3, generator=g, dtype=F64)
    est = 3.0 * torch.randn(4, 5, 3, generator=g, dtype=F64)
    A = torch.randn(4, 5, 3, 3, generator=g, dtype=F64)
    P = A @ A.mT + 0.1 * torch.eye(3, dtype=F64)
    e = pose_errors(true, est)
    assert e.shape == (4, 5, 3) and bool((e[..., 2].abs() <= torch.pi).all())
    torch.testing.assert_close(e[..., :2], true[..., :2] - est[..., :2], rtol=0, atol=0)
    torch.testing.assert_close(pose_errors(est, true), -e, rtol=0, atol=1e-15)
    n = nees(e, P)
    assert n.shape == (4, 5)
    torch.testing.assert_close(n, (e[..., None, :] @ torch.linalg.solve(P, e[..., :, None]))[..., 0, 0])


def test_straight_drive_is_consistent_monte_carlo():
    """Seeded Monte Carlo: the truth drawn from the prior, then straight legs (no turns, so the EKF's
    linearisation is mild). The mean NEES is 3 and the squared error matches the position variance."""
    S = 2000
    g = torch.Generator().manual_seed(0)
    pose = torch.zeros(S, 3, dtype=F64)
    pose[:, :2] = 10.0
    pose[:, 2] = torch.rand(S, generator=g, dtype=F64) * 2 * torch.pi
    goal = pose[:, :2] + 10.0 * torch.stack((pose[:, 2].cos(), pose[:, 2].sin()), -1)
    P0 = torch.diag(torch.tensor([0.01, 0.01, 0.0025], dtype=F64))
    true = pose + torch.randn(S, 3, generator=g, dtype=F64) @ torch.linalg.cholesky(P0).T
    lms = torch.rand(S, 10, 2, generator=g, dtype=F64) * 35.0
    sim = Simulator(MotionModel(0.05, 0.3), RangeBearingSensor())
    res = sim.leg(
        true_pose=true,
        belief=initial_belief(pose, P0, 10),
        landmarks=lms,
        goal=goal,
        action=None,
        noise=GroupedNoise.independent(S, 4),
    )
    sq, nees = pose_consistency(res)
    # chi-square(3): the mean of 2000 draws has std sqrt(6 / 2000) = 0.055
    assert 2.8 < float(nees.mean()) < 3.4, float(nees.mean())
    var = (res.belief.cov[:, 0, 0] + res.belief.cov[:, 1, 1]).mean()
    assert abs(float(sq.mean() / var) - 1.0) < 0.1
