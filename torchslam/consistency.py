"""Consistency of a pose estimate: its error against the truth and the normalised estimation error squared.

For a true pose ``x*`` and an estimate ``x`` with covariance ``P`` (state layout ``[x, y, theta]``):

.. math::

    e = \\big(x^*_x - x_x,\\; x^*_y - x_y,\\; \\mathrm{wrap}(\\theta^* - \\theta)\\big), \\qquad
    \\mathrm{NEES} = e^\\top P^{+} e,

with ``P^+`` the pseudo-inverse, so that a singular covariance (a noise-free run) stays finite: zero error
in a zero-variance direction adds nothing. For a consistent filter the mean NEES is the dimension, 3 for
the pose (Bar-Shalom, Li & Kirubarajan 2001, Sec. 5.4); far above it the filter is overconfident.
"""

from __future__ import annotations

import torch
from torch import Tensor

from .geometry import wrap_angle
from .types import Pose


def pose_errors(true_pose: Pose, est_pose: Pose) -> Tensor:
    """True minus estimated pose, heading wrapped to ``(-pi, pi]``.

    Args:
        true_pose: ``(..., 3)`` [m, m, rad].
        est_pose: ``(..., 3)`` (broadcast against ``true_pose``).

    Returns:
        ``(..., 3)`` [m, m, rad].
    """
    return torch.cat(
        (true_pose[..., :2] - est_pose[..., :2], wrap_angle(true_pose[..., 2:] - est_pose[..., 2:])), -1
    )


def nees(err: Tensor, cov: Tensor) -> Tensor:
    """Normalised estimation error squared ``e^T P^+ e`` (module docstring).

    Args:
        err: ``(..., n)`` errors, e.g. :func:`pose_errors`.
        cov: ``(..., n, n)`` symmetric covariances, same dtype as ``err``.

    Returns:
        ``(...,)``.
    """
    return (err[..., None, :] @ torch.linalg.pinv(cov, hermitian=True) @ err[..., :, None])[..., 0, 0]
