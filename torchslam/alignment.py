"""The rigid planar transform that best aligns an estimated map to the true one (Kabsch in 2-D).

A SLAM map can be right in shape and still rotated and shifted as a whole against the truth; the unaligned
errors of :func:`torchslam.replay.trajectory_metrics` measure both. :func:`align_points` separates them:
it finds the rotation ``R(phi)`` and translation ``t`` that minimise the unweighted squared distance

.. math::

    (\\phi, t) = \\arg\\min \\sum_i \\lVert R(\\phi)\\, a_i + t - b_i \\rVert^2

of estimated points ``a_i`` to true points ``b_i`` (Kabsch; Umeyama's method without scale): with the
centroids ``\\bar a, \\bar b`` and ``H = \\sum_i (a_i - \\bar a)(b_i - \\bar b)^T = U S V^T``,
``R = V \\operatorname{diag}(1, \\det(V U^T)) U^T`` (a rotation, never a reflection) and
``t = \\bar b - R \\bar a``. :meth:`RigidTransform2D.apply_poses` moves a trajectory ``(x, y, theta)`` with
the same transform (positions rotated and shifted, ``phi`` added to the heading), so that a trajectory can
be scored in the frame of its own aligned map.

Numpy only, no batch dimension (an evaluation of one estimate, not part of the differentiable core).

Example:
    >>> import numpy as np
    >>> b = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 1.0]])
    >>> c, s = np.cos(0.1), np.sin(0.1)
    >>> a = b @ np.array([[c, s], [-s, c]]) + [0.5, -0.2]  # b rotated by +0.1 rad and shifted
    >>> fit = align_points(a, b)
    >>> round(fit.rotation, 6), bool(np.allclose(fit.apply(a), b))
    (-0.1, True)
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

__all__ = ["RigidTransform2D", "align_points"]


class RigidTransform2D(NamedTuple):
    """``p -> R(rotation) p + translation``."""

    rotation: float  # [rad] in (-pi, pi]
    translation: np.ndarray  # (2,) [m]

    def matrix(self) -> np.ndarray:
        """``(2, 2)`` the rotation matrix ``R(rotation)``."""
        c, s = math.cos(self.rotation), math.sin(self.rotation)
        return np.array([[c, -s], [s, c]])

    def apply(self, points: np.ndarray) -> np.ndarray:
        """``(N, 2)`` points [m] moved by the transform."""
        return np.asarray(points, dtype=float) @ self.matrix().T + self.translation

    def apply_poses(self, poses: np.ndarray) -> np.ndarray:
        """``(N, 3)`` poses ``(x, y, theta)`` moved by the transform (heading wrapped to (-pi, pi])."""
        poses = np.asarray(poses, dtype=float)
        heading = poses[:, 2] + self.rotation
        return np.column_stack((self.apply(poses[:, :2]), np.arctan2(np.sin(heading), np.cos(heading))))


def align_points(source: np.ndarray, target: np.ndarray) -> RigidTransform2D:
    """The rigid transform that moves ``source`` onto ``target`` in least squares (module docstring).

    Args:
        source: ``(N, 2)`` estimated points [m] (e.g. the landmark estimates), ``N >= 2``.
        target: ``(N, 2)`` the true points, in the same order.

    Returns:
        :class:`RigidTransform2D`; ``apply(source)`` is then as close to ``target`` as a rigid motion gets.
    """
    a, b = np.asarray(source, dtype=float), np.asarray(target, dtype=float)
    if a.ndim != 2 or a.shape[1] != 2 or a.shape != b.shape or a.shape[0] < 2:
        raise ValueError(
            f"source, target: expected two (N, 2) arrays with N >= 2, got {a.shape} and {b.shape}"
        )
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        raise ValueError("source, target: expected finite points")
    ma, mb = a.mean(0), b.mean(0)
    U, _, Vt = np.linalg.svd((a - ma).T @ (b - mb))
    R = Vt.T @ np.diag([1.0, np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0]) @ U.T  # no reflection
    return RigidTransform2D(math.atan2(R[1, 0], R[0, 0]), mb - R @ ma)
