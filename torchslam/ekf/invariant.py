"""The invariant error of :class:`~torchslam.ekf.EKFSLAM` (``error="invariant"``): the covariance
transport at each correction and the exponential retraction.

The filter of :mod:`torchslam.ekf.filter` is the standard EKF: its error is additive, ``e = mu - x``, and its Jacobians are
evaluated at the current estimate, which makes EKF-SLAM gain spurious information about the global
heading, which nothing observes (Huang, Mourikis & Roumeliotis, "Analysis and improvement of the
consistency of extended Kalman filter based SLAM", ICRA 2008): the filter becomes over-confident.
``error="invariant"`` keeps the covariance of the *right-invariant* error instead (Barrau & Bonnabel, "An
EKF-SLAM algorithm with consistency properties", arXiv:1510.06263, 2015): the state read as an element of
``SE_{1+L}(2)``, ``eta = chi_hat chi^{-1}``, whose linearisation ``xi`` is, with ``J = [[0, -1], [1, 0]]``
and every world-frame position ``p`` (the robot's and each landmark's)::

    xi_theta = e_theta,     xi_p = e_p - e_theta J p_hat,     i.e.  xi = T(mu) e

In ``xi`` the unobservable directions (a global translation or rotation) are constant, whatever the
estimate, so no linearisation point can make them observable. The prediction and the initialisation of the
filter are already that filter written in ``e`` (``G``'s heading column is ``J (p_{k|k-1} - p_{k-1|k-1})``: the
identity in ``xi``). What differs is the update: where the invariant filter keeps ``xi``'s covariance as the
mean moves by ``delta = K nu``, the covariance in ``e`` at the new mean is transported::

    Sigma' <- M Sigma' M^T,   M = T(mu + delta)^{-1} T(mu) = I + w e_theta^T,   w_p = J delta_p

(``w`` is zero at the heading and at slots that are not positions). ``M Sigma M^T = Sigma + w s^T + s w^T +
Sigma_theta,theta w w^T`` with ``s = Sigma e_theta`` (O(d^2), exactly symmetric). By default
(``retraction="additive"``) the mean is corrected additively, the exponential map's first order; with
``retraction="exponential"`` by the group's exponential of ``xi = T(mu) delta``, ``chi <- exp(xi) chi``
(Barrau & Bonnabel 2015): ``theta += phi`` and each position ``q <- R(phi) q + V(phi) (delta_q - phi J q)``,
``phi = delta_theta``, ``V`` the left Jacobian of SO(2), so that a correction which is a rotation of the whole
map is applied as one, however large (the additive one moves each position along its tangent, off by
``|q| phi^2 / 2``); ``delta_p`` of the transport is then what the mean moved by. Only the torch code implements the update (the compiled
prediction is used, the compiled update and step are not); with ``update="joint"`` the transport follows
the stacked update. ``update(positions=...)``
names the slots that hold positions (the replay's heading-bias slot does not).
"""

from __future__ import annotations

import torch
from torch import Tensor

from ..types import LANDMARK_DIM, POSE_DIM

__all__ = ["exponential", "transport"]


def transport(cov: Tensor, delta: Tensor, positions: Tensor | None) -> Tensor:
    """``M cov M^T`` for a correction ``delta (b, d)`` of the mean (module docstring), ``cov (b, d, d)``;
    ``positions (L,)`` bool or ``None`` (all): the slots that move with the heading."""
    b = delta.shape[0]
    xy = delta[:, POSE_DIM:].reshape(b, -1, LANDMARK_DIM)
    if positions is not None:
        xy = xy * positions[:, None].to(delta.dtype)
    w = torch.cat(
        (
            torch.stack((-delta[:, 1], delta[:, 0], torch.zeros_like(delta[:, 0])), -1),  # J delta_p, 0
            torch.stack((-xy[..., 1], xy[..., 0]), -1).reshape(b, -1),  # J delta_l
        ),
        dim=1,
    )
    s = cov[:, :, 2]  # (b, d) = Sigma e_theta
    ws = w[:, :, None] * s[:, None, :]
    return cov + ws + ws.mT + cov[:, 2, 2, None, None] * (w[:, :, None] * w[:, None, :])


def exponential(mean: Tensor, delta: Tensor, init: Tensor | None, positions: Tensor | None) -> Tensor:
    """``retraction="exponential"``: the mean ``(b, d)`` corrected by ``delta (b, d)`` (in ``e``) through
    the exponential of ``SE_{1+L}(2)`` (module docstring): ``theta += phi`` and, for the robot's and every
    initialised landmark's position ``q``, ``q <- R(phi) q + V(phi) (delta_q - phi J q)`` with
    ``phi = delta_theta`` and ``V(phi) = [[sin phi, cos phi - 1], [1 - cos phi, sin phi]] / phi``;
    other slots (not positions, not initialised) are corrected additively."""
    b = mean.shape[0]
    phi = delta[:, 2, None]  # (b, 1), broadcast over the positions
    small = phi.abs() < 1e-6
    safe = torch.where(small, torch.ones_like(phi), phi)
    sinc = torch.where(small, 1.0 - phi**2 / 6.0, torch.sin(phi) / safe)
    cosc = torch.where(small, 0.5 * phi, (1.0 - torch.cos(phi)) / safe)
    c, s = torch.cos(phi), torch.sin(phi)
    q = torch.cat((mean[:, None, :2], mean[:, POSE_DIM:].reshape(b, -1, LANDMARK_DIM)), 1)  # (b, 1 + L, 2)
    dq = torch.cat((delta[:, None, :2], delta[:, POSE_DIM:].reshape(b, -1, LANDMARK_DIM)), 1)
    xi = dq - phi[..., None] * torch.stack((-q[..., 1], q[..., 0]), -1)  # delta_q - phi J q
    x = c * q[..., 0] - s * q[..., 1] + sinc * xi[..., 0] - cosc * xi[..., 1]
    y = s * q[..., 0] + c * q[..., 1] + cosc * xi[..., 0] + sinc * xi[..., 1]
    moved = q + dq
    use = torch.ones(b, q.shape[1], dtype=torch.bool, device=mean.device)
    if init is not None:
        use[:, 1:] &= init
    if positions is not None:
        use[:, 1:] &= positions
    moved = torch.where(use[..., None], torch.stack((x, y), -1), moved)
    heading = mean[:, 2:3] + delta[:, 2:3]
    return torch.cat((moved[:, 0], heading, moved[:, 1:].reshape(b, -1)), 1)
