"""Semantic tensor aliases and the state layout, written down once.

State layout of the EKF-SLAM filter (Kollar & Roy, Sec. II)::

    xi = [x, y, theta, x_1, y_1, ..., x_L, y_L]            # (B, 3 + 2L)
    Sigma = [[Sxx, Sxm],                                    # (B, 3 + 2L, 3 + 2L)
             [Smx, Smm]]

``Sxx`` is the (3, 3) pose block, ``Smm`` the (2L, 2L) map block. Landmark ``j`` (0-based) occupies
state indices ``3 + 2j`` and ``4 + 2j``. Units: metres [m] and radians [rad].
"""

from __future__ import annotations

from typing import NamedTuple

from torch import Tensor

Pose = Tensor  # (B, 3): x [m], y [m], theta [rad]
Control = Tensor  # (B, 2): d_trans [m], d_theta [rad]  (odometry, eqs. 5-6)
Landmarks = Tensor  # (B, L, 2): x [m], y [m]
Measurement = Tensor  # (B, L, 2): range [m], bearing [rad]
Mean = Tensor  # (B, 3 + 2L)
Covariance = Tensor  # (B, 3 + 2L, 3 + 2L)

POSE_DIM = 3
LANDMARK_DIM = 2


def landmark_index(j: int) -> int:
    """First state index of landmark ``j`` (0-based)."""
    return POSE_DIM + LANDMARK_DIM * j


class Belief(NamedTuple):
    """Gaussian EKF-SLAM belief for a batch of ``B`` filters with ``L`` landmark slots.

    Attributes:
        mean: ``(B, 3 + 2L)`` state mean.
        cov: ``(B, 3 + 2L, 3 + 2L)`` state covariance. Rows and columns of landmarks that are not yet
            initialised are exactly zero (the landmark is not part of the estimate yet).
        initialized: ``(B, L)`` bool, which landmark slots hold an estimate.
    """

    mean: Mean
    cov: Covariance
    initialized: Tensor

    @property
    def num_landmarks(self) -> int:
        return self.initialized.shape[-1]

    @property
    def pose(self) -> Pose:
        return self.mean[:, :POSE_DIM]

    @property
    def pose_cov(self) -> Tensor:
        return self.cov[:, :POSE_DIM, :POSE_DIM]

    @property
    def landmarks(self) -> Landmarks:
        return self.mean[:, POSE_DIM:].reshape(self.mean.shape[0], -1, LANDMARK_DIM)
