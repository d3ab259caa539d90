"""Statistical consistency of the EKF-SLAM filter over seeded Monte Carlo runs (Bar-Shalom et al.,
"Estimation with Applications to Tracking and Navigation", Sec. 5.4).

``N`` runs of the true robot (``MotionModel.sample``) and its noisy measurements
(``RangeBearingSensor.sample``) go through one batched EKF call (B = N). At step ``k`` the average pose
NEES over the runs, ``mean_n e_n^T Pxx_n^-1 e_n`` (heading error wrapped), times ``N`` is chi-square with
``3 N`` degrees of freedom for a consistent filter; the average NIS of the ``n_k`` measurements fused at
step ``k``, times ``n_k``, is chi-square with ``2 n_k``.

Rule: the average NEES must lie inside its two-sided 95% bounds at >= 75% of the steps, the average NIS at
>= 85%. A correct EKF is only approximately consistent (linearisation); each step falls outside by chance
with probability 5%; and the pose errors of a run are strongly correlated in time (a population of runs
that is atypical at one step stays atypical), so the NEES rule is looser than the NIS rule, whose steps
see fresh measurement noise. Over 200 other seeds this filter failed the NEES rule in 3.5% of them and the
NIS rule in none (a 90% rule: 14% and 7.5%); its mean NEES over 40 seeds was 3.04, its mean NIS 2.00.
(Those numbers are for ``update="sequential"``; the joint update runs the same rule on the same seed.)
"""

from __future__ import annotations

import math
from typing import NamedTuple

import pytest
import torch
from scipy.stats import chi2

from torchslam import EKFSLAM, MotionModel, RangeBearingSensor, initial_belief

F64 = torch.float64

N_RUNS = 200
STEPS = 40
NEES_FRACTION_INSIDE = 0.75  # of the steps
NIS_FRACTION_INSIDE = 0.85  # of the steps with fused measurements


def _wrap(a: torch.Tensor) -> torch.Tensor:
    return torch.atan2(torch.sin(a), torch.cos(a))


def _fraction_inside(avg: torch.Tensor, dof_per_sample: int, n: torch.Tensor) -> tuple[float, list]:
    """Fraction of the steps whose average lies in ``chi2.ppf([0.025, 0.975], dof * n) / n``."""
    lo = torch.tensor(chi2.ppf(0.025, dof_per_sample * n.numpy()), dtype=F64) / n
    hi = torch.tensor(chi2.ppf(0.975, dof_per_sample * n.numpy()), dtype=F64) / n
    inside = (avg >= lo) & (avg <= hi)
    report = [
        (round(a, 3), round(l, 3), round(h, 3)) for a, l, h in zip(avg.tolist(), lo.tolist(), hi.tolist())
    ]
    return inside.double().mean().item(), report


class Run(NamedTuple):
    """Per-step averages of one seeded Monte Carlo: ``nees (T,)`` pose NEES over the runs, ``nis (T,)``
    NIS over the ``nis_count (T,)`` fused measurements."""

    nees: torch.Tensor
    nis: torch.Tensor
    nis_count: torch.Tensor


def _monte_carlo(simulate, truth: RangeBearingSensor, ekf: EKFSLAM, seed: int = 2006) -> Run:
    """``N_RUNS`` robots circling a ring of six landmarks (truth measured by ``truth``), filtered by ``ekf``."""
    gen = torch.Generator().manual_seed(seed)
    motion = ekf.motion
    L = 6
    ang = torch.arange(L, dtype=F64) * (2 * math.pi / L)
    landmarks = (3.5 * torch.stack((torch.cos(ang), torch.sin(ang)), -1)).expand(N_RUNS, L, 2)  # [m]
    # the robot circles the origin with radius 2 m: d_trans 0.3 m, d_theta 0.15 rad per step
    controls = torch.tensor([0.3, 0.15], dtype=F64).expand(STEPS, N_RUNS, 2)
    mean0 = torch.tensor([0.0, -2.0, 0.0], dtype=F64).expand(N_RUNS, 3)
    P0 = torch.diag(torch.tensor([0.02, 0.02, 0.01], dtype=F64) ** 2)
    # the true start is drawn from the filter's initial belief
    start = mean0 + torch.randn(N_RUNS, 3, generator=gen, dtype=F64) @ torch.linalg.cholesky(P0).mT
    drive = simulate(motion, truth, landmarks, start, STEPS, gen, controls=controls)

    belief = initial_belief(mean0, P0, L)
    nees, nis_avg, nis_count = [], [], []
    for k in range(STEPS):
        belief, info = ekf.step(belief, drive.controls[k], drive.z[k], drive.visible[k])
        err = drive.poses[k + 1] - belief.pose
        err = torch.cat((err[:, :2], _wrap(err[:, 2:])), dim=-1)
        nees.append((err[:, None, :] @ torch.linalg.solve(belief.pose_cov, err[:, :, None]))[:, 0, 0].mean())
        n = info.updated.sum()
        nis_count.append(n)
        nis_avg.append(info.nis[info.updated].sum() / n.clamp_min(1))
    assert belief.initialized.all(), "every landmark should be seen during the run"
    return Run(torch.stack(nees), torch.stack(nis_avg), torch.stack(nis_count).to(F64))


def _nis_inside(run: Run) -> tuple[float, list]:
    """:func:`_fraction_inside` of the average NIS, over the steps with fused measurements."""
    checked = run.nis_count > 0
    # plenty of fused measurements
    assert checked.sum() >= STEPS - 2 and run.nis_count[checked].min() >= N_RUNS
    return _fraction_inside(run.nis[checked], 2, run.nis_count[checked])


def _assert_consistent(run: Run) -> None:
    """The NEES and NIS rules of the module docstring."""
    frac, report = _fraction_inside(run.nees, 3, torch.full((STEPS,), N_RUNS, dtype=F64))
    assert frac >= NEES_FRACTION_INSIDE, f"pose NEES inside its 95% bounds at {frac:.0%} of steps: {report}"
    frac, report = _nis_inside(run)
    assert frac >= NIS_FRACTION_INSIDE, f"NIS inside its 95% bounds at {frac:.0%} of steps: {report}"


# moderate noise so that the linearisation is good
MOTION = dict(sigma_trans=0.05, sigma_theta=0.05, floor_trans=0.005, floor_theta=0.005)


@pytest.mark.parametrize("update", ["sequential", "joint"])
def test_pose_nees_and_nis_are_consistent(simulate, update: str) -> None:
    motion = MotionModel(**MOTION)
    sensor = RangeBearingSensor(sigma_range=0.05, sigma_bearing=0.01, max_range=4.0)
    ekf = EKFSLAM(motion, sensor, update=update)  # joint: NIS is the marginal one, same chi-square(2)
    _assert_consistent(_monte_carlo(simulate, sensor, ekf))


# the range-proportional noise model: the truth's range std is sigma_range x the true range, the filter's R
# is evaluated at the predicted range (update) and at the measured range (initialisation)
MEAN_NEES_INTERVAL = (2.6, 3.5)  # the pose NEES averaged over the steps: 3 +- about 3 sd over seeds


@pytest.mark.parametrize("update", ["sequential", "joint"])
@pytest.mark.parametrize("sigma_range", [0.01, 0.03])  # [m/m], two of the calibration's levels
def test_proportional_noise_is_consistent(simulate, sigma_range: float, update: str) -> None:
    """The rules above, and the mean pose NEES over the steps inside ``MEAN_NEES_INTERVAL``.

    Over seeds 0..99 (sequential; the constant model of the test above on the same seeds: NEES rule
    failed 5 %, NIS rule 1 %, mean NEES 3.06 +- 0.14) this filter failed the NEES rule in 8 % (0.01 m/m)
    and 6 % (0.03 m/m) of them, the NIS rule in 0 % and 2 %; its mean NEES was 3.07 +- 0.15 and 3.07 +-
    0.14 (sd over seeds; all within 2.69 .. 3.41). The joint update: the same NEES, the NIS rule failed
    in 17 % and 10 % (the constant model: 13 %; its marginal NIS of landmarks fused together are not
    independent). At 0.1 m/m (range std up to 0.4 m) the linearisation shows: on this seed mean NEES
    3.32, NEES inside its bounds at 60 % of the steps."""
    sensor = RangeBearingSensor(
        sigma_range=sigma_range, sigma_bearing=0.01, max_range=4.0, noise_model="proportional"
    )
    ekf = EKFSLAM(MotionModel(**MOTION), sensor, update=update)
    run = _monte_carlo(simulate, sensor, ekf)
    _assert_consistent(run)
    lo, hi = MEAN_NEES_INTERVAL
    assert lo <= float(run.nees.mean()) <= hi, f"mean pose NEES {float(run.nees.mean()):.3f}"


def test_the_rules_reject_a_constant_noise_filter_on_proportional_truth(simulate) -> None:
    """The test has power: on the same proportional truth (0.03 m/m), a filter with the constant model
    fails, whether its ``R`` is the proportional one at 1 m (range scaling forgotten: overconfident, mean
    NEES ~6) or at 2.5 m (about the mean range: the NIS rule still sees R too small near, too large far)."""
    truth = RangeBearingSensor(
        sigma_range=0.03, sigma_bearing=0.01, max_range=4.0, noise_model="proportional"
    )
    for at, mean_nees_fails in ((1.0, True), (2.5, False)):
        wrong = RangeBearingSensor(sigma_range=0.03 * at, sigma_bearing=0.01, max_range=4.0)
        run = _monte_carlo(simulate, truth, EKFSLAM(MotionModel(**MOTION), wrong))
        assert _nis_inside(run)[0] < NIS_FRACTION_INSIDE
        lo, hi = MEAN_NEES_INTERVAL
        assert (not lo <= float(run.nees.mean()) <= hi) == mean_nees_fails, float(run.nees.mean())
