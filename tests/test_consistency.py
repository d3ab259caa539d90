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


@pytest.mark.parametrize("update", ["sequential", "joint"])
def test_pose_nees_and_nis_are_consistent(simulate, update: str) -> None:
    gen = torch.Generator().manual_seed(2006)
    # moderate noise so that the linearisation is good
    motion = MotionModel(sigma_trans=0.05, sigma_theta=0.05, floor_trans=0.005, floor_theta=0.005)
    sensor = RangeBearingSensor(sigma_range=0.05, sigma_bearing=0.01, max_range=4.0)
    ekf = EKFSLAM(motion, sensor, update=update)  # joint: NIS is the marginal one, same chi-square(2)
    L = 6
    ang = torch.arange(L, dtype=F64) * (2 * math.pi / L)
    landmarks = (3.5 * torch.stack((torch.cos(ang), torch.sin(ang)), -1)).expand(N_RUNS, L, 2)  # [m]
    # the robot circles the origin with radius 2 m: d_trans 0.3 m, d_theta 0.15 rad per step
    controls = torch.tensor([0.3, 0.15], dtype=F64).expand(STEPS, N_RUNS, 2)
    mean0 = torch.tensor([0.0, -2.0, 0.0], dtype=F64).expand(N_RUNS, 3)
    P0 = torch.diag(torch.tensor([0.02, 0.02, 0.01], dtype=F64) ** 2)
    # the true start is drawn from the filter's initial belief
    start = mean0 + torch.randn(N_RUNS, 3, generator=gen, dtype=F64) @ torch.linalg.cholesky(P0).mT
    drive = simulate(motion, sensor, landmarks, start, STEPS, gen, controls=controls)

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

    nees = torch.stack(nees)
    frac, report = _fraction_inside(nees, 3, torch.full((STEPS,), N_RUNS, dtype=F64))
    assert frac >= NEES_FRACTION_INSIDE, f"pose NEES inside its 95% bounds at {frac:.0%} of steps: {report}"

    nis_count = torch.stack(nis_count).to(F64)
    checked = nis_count > 0
    assert checked.sum() >= STEPS - 2 and nis_count[checked].min() >= N_RUNS  # plenty of fused measurements
    frac, report = _fraction_inside(torch.stack(nis_avg)[checked], 2, nis_count[checked])
    assert frac >= NIS_FRACTION_INSIDE, f"NIS inside its 95% bounds at {frac:.0%} of steps: {report}"
