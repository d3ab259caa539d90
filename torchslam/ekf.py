"""Batched EKF-SLAM with range-bearing landmarks (Kollar & Roy Sec. II; Thrun et al., Probabilistic
Robotics, Ch. 10).

State layout and blocks: see :mod:`torchslam.types`. ``B`` filters run side by side, each with ``L``
landmark slots; a slot joins the estimate on its first sighting.

Time-index convention
---------------------
Step ``k`` maps the posterior of step ``k-1`` to the posterior of step ``k``:

1. ``predict(belief_{k-1|k-1}, u_k)`` -> ``belief_{k|k-1}``. ``u_k`` is the odometry commanded between
   ``t_{k-1}`` and ``t_k``; the Jacobians G, V are evaluated at the *prior* mean ``mu_{k-1|k-1}``.
2. ``update(belief_{k|k-1}, z_k, visible_k)`` -> ``belief_{k|k}``. ``z_k`` was taken at the pose reached
   *after* the motion ``u_k``.

This is the order of eq. (1): ``p(xi_t | z_t, u_t, ...) ∝ p(z_t | xi_t) ∫ p(xi_t | xi_{t-1}, u_t) ...``.

Predict (pose-map cross-covariance propagated, map block untouched)::

    mu_x' = g(mu_x, u)
    Sxx'  = G Sxx G^T + V M V^T
    Sxm'  = G Sxm

Update, one visible landmark at a time (sequential updates are exact for independent measurement noise).
With ``U = Sigma H^T`` (cost O(d), H touches 5 columns) and ``S = H Sigma H^T + R``::

    K      = U S^{-1}
    mu'    = mu + K (z - h(mu))                                       (bearing innovation wrapped)
    Sigma' = (I - K H) Sigma (I - K H)^T + K R K^T                    (Joseph form)
           = Sigma - K U^T - U K^T + K S K^T                          (same, expanded: O(d^2))

followed by symmetrisation ``(Sigma' + Sigma'^T) / 2``. ``joseph="full"`` evaluates the dense product
form (O(d^3), a reference); ``"expanded"`` (default) is the algebraically identical O(d^2) form. The
expanded form keeps the Joseph form's first-order insensitivity to errors in K; the long-run SPD tests
(10,000 steps, float32 and float64) are the evidence that it stays positive definite.

Initialisation on first sight (inverse sensor model ``m = f(x, z)`` with Jacobians Gx, Gz)::

    mu_m  = f(mu_x, z)
    Smm   = Gx Sxx Gx^T + Gz R Gz^T
    Sm,*  = Gx Sx,*                                                    (cross-covariance with everything)

A landmark initialised at step ``k`` is not also updated with the same measurement.

Optional innovation gating: a measurement whose NIS ``nu^T S^-1 nu`` exceeds the chi-square(2) quantile
``-2 ln(1 - gate_prob)`` is rejected (reported in :class:`UpdateInfo`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import Tensor, nn

from .geometry import wrap_angle
from .motion import MotionModel
from .sensor import RangeBearingSensor
from .types import LANDMARK_DIM, POSE_DIM, Belief, Control, Landmarks, Measurement, Pose, landmark_index


class UpdateInfo(NamedTuple):
    """Diagnostics of one measurement update.

    Attributes:
        innovation: ``(B, L, 2)`` z - h(mu) (zero where not updated).
        nis: ``(B, L)`` normalised innovation squared (zero where not updated).
        updated: ``(B, L)`` bool, the landmark measurement was fused.
        initialized: ``(B, L)`` bool, the landmark was initialised by this measurement.
        gated: ``(B, L)`` bool, the measurement was rejected by the innovation gate.
    """

    innovation: Tensor
    nis: Tensor
    updated: Tensor
    initialized: Tensor
    gated: Tensor


def symmetrize(cov: Tensor) -> Tensor:
    """``(cov + cov^T) / 2`` over the last two dims."""
    return 0.5 * (cov + cov.mT)


def inv2x2(S: Tensor) -> Tensor:
    """Closed-form inverse of a batch of 2x2 matrices ``(..., 2, 2)`` (cheaper than a batched LAPACK call;
    the innovation covariance is SPD, so the determinant is positive)."""
    a, b, c, d = S[..., 0, 0], S[..., 0, 1], S[..., 1, 0], S[..., 1, 1]
    det = a * d - b * c
    return torch.stack((torch.stack((d, -b), -1), torch.stack((-c, a), -1)), -2) / det[..., None, None]


def initial_belief(pose_mean: Pose, pose_cov: Tensor, num_landmarks: int) -> Belief:
    """Belief with a known pose distribution and no landmark initialised yet.

    Args:
        pose_mean: ``(B, 3)``.
        pose_cov: ``(B, 3, 3)`` or ``(3, 3)`` (broadcast).
        num_landmarks: ``L`` slots.

    Returns:
        :class:`Belief` with mean ``(B, 3 + 2L)`` (landmark entries zero) and covariance zero outside
        the pose block.
    """
    B = pose_mean.shape[0]
    d = POSE_DIM + LANDMARK_DIM * num_landmarks
    mean = torch.cat((pose_mean, pose_mean.new_zeros(B, d - POSE_DIM)), dim=-1)
    cov = pose_mean.new_zeros(B, d, d)
    cov[:, :POSE_DIM, :POSE_DIM] = pose_cov.to(pose_mean).expand(B, POSE_DIM, POSE_DIM)
    init = torch.zeros(B, num_landmarks, dtype=torch.bool, device=pose_mean.device)
    return Belief(mean, cov, init)


class EKFSLAM(nn.Module):
    """Batched EKF-SLAM filter.

    Args:
        motion: the odometry model (eqs. 5-9) used for prediction.
        sensor: the range-bearing model used for updates and initialisation.
        gate_prob: chi-square gate probability (e.g. 0.999); ``None`` disables gating.
        joseph: ``"expanded"`` (O(d^2) per landmark) or ``"full"`` (dense reference, O(d^3)).

    Example:
        >>> import torch
        >>> from torchslam import EKFSLAM, MotionModel, RangeBearingSensor, initial_belief
        >>> ekf = EKFSLAM(MotionModel(), RangeBearingSensor())
        >>> bel = initial_belief(torch.zeros(2, 3), 1e-4 * torch.eye(3), num_landmarks=1)
        >>> bel = ekf.predict(bel, torch.tensor([[0.25, 0.1], [0.25, 0.0]]))
        >>> z = torch.tensor([[[2.0, 0.3]], [[9.0, 0.0]]])
        >>> bel, info = ekf.update(bel, z, visible=torch.tensor([[True], [False]]))
        >>> bel.initialized.tolist()
        [[True], [False]]
    """

    def __init__(
        self,
        motion: MotionModel,
        sensor: RangeBearingSensor,
        gate_prob: float | None = None,
        joseph: str = "expanded",
    ) -> None:
        super().__init__()
        if joseph not in ("expanded", "full"):
            raise ValueError(f"joseph: must be 'expanded' or 'full', got {joseph!r}")
        if gate_prob is not None and not 0.0 < gate_prob < 1.0:
            raise ValueError(f"gate_prob: must be in (0, 1) or None, got {gate_prob}")
        self.motion = motion
        self.sensor = sensor
        self.joseph = joseph
        self.gate_prob = gate_prob
        # chi-square(2) quantile in closed form: CDF(x) = 1 - exp(-x / 2)
        self.gate_threshold = math.inf if gate_prob is None else -2.0 * math.log(1.0 - gate_prob)

    # 1. predict ---------------------------------------------------------------------------------------
    def predict(
        self, belief: Belief, control: Control, active: Tensor | None = None, *, overwrite: bool = False
    ) -> Belief:
        """Prediction step ``belief_{k-1|k-1} -> belief_{k|k-1}``.

        Args:
            belief: prior belief, mean ``(B, d)``.
            control: ``(B, 2)`` commanded odometry ``u_k``.
            active: optional ``(B,)`` bool; inactive filters are returned unchanged.
            overwrite: the caller hands ``belief``'s covariance over, so its pose rows and columns are
                updated in place instead of copying the whole matrix first (the map block is untouched).
        """
        mean, cov, init = belief
        pose = mean[:, :POSE_DIM]
        G, V = self.motion.jacobians(pose, control)  # at the prior pose
        Q = V @ self.motion.control_cov(control) @ V.mT
        new_pose = self.motion(pose, control)
        Pxx = cov[:, :POSE_DIM, :POSE_DIM].clone()  # small copies: autograd keeps them, cov changes in place
        Sxx = symmetrize(G @ Pxx @ G.mT + Q)
        # G = I except G[0, 2] and G[1, 2]: G Sxm adds multiples of the heading row to the x and y rows
        g02, g12 = G[:, 0, 2:3], G[:, 1, 2:3]
        if active is not None:
            w = active.to(mean.dtype)[:, None]
            g02, g12 = g02 * w, g12 * w
            new_pose = torch.where(active[:, None], new_pose, pose)
            Sxx = torch.where(active[:, None, None], Sxx, Pxx)
        heading_row = cov[:, 2, POSE_DIM:].clone()  # (B, 2L), read before the rows change
        new_cov = cov if overwrite else cov.clone()
        new_cov[:, 0, POSE_DIM:] += g02 * heading_row
        new_cov[:, 1, POSE_DIM:] += g12 * heading_row
        new_cov[:, POSE_DIM:, :2] = new_cov[:, :2, POSE_DIM:].mT
        new_cov[:, :POSE_DIM, :POSE_DIM] = Sxx
        new_mean = torch.cat((new_pose, mean[:, POSE_DIM:]), dim=1)
        return Belief(new_mean, new_cov, init)

    # 2. update ----------------------------------------------------------------------------------------
    def update(
        self, belief: Belief, z: Measurement, visible: Tensor, *, overwrite: bool = False
    ) -> tuple[Belief, UpdateInfo]:
        """Measurement step ``belief_{k|k-1} -> belief_{k|k}`` with known data association.

        Args:
            belief: predicted belief with ``L`` slots.
            z: ``(B, L, 2)`` measurements (range, bearing) of every slot; entries with ``visible`` False
                are ignored (any finite value).
            visible: ``(B, L)`` bool, which slots were observed at this step.
            overwrite: the caller hands ``belief``'s tensors over (e.g. fresh from :meth:`predict`), so
                they are updated in place instead of copied first.

        Returns:
            The posterior belief and :class:`UpdateInfo`.
        """
        mean, cov, init = belief
        B, L = init.shape
        R = self.sensor.noise_cov(mean)
        zeros_f, zeros_b = mean.new_zeros(B), torch.zeros(B, dtype=torch.bool, device=mean.device)
        innovations, nises, updated, gated = [], [], [], []
        new_init = init.clone()
        owned = overwrite
        for j in range(L):
            # Only the filters that see landmark j do any work: gather them, fuse, scatter back. The
            # result is the same as masking the whole batch, at the cost of the visible subset.
            i = landmark_index(j)
            vis_j = visible[:, j]
            upd_idx = (vis_j & init[:, j]).nonzero()[:, 0]
            new_idx = (vis_j & ~init[:, j]).nonzero()[:, 0]
            if (upd_idx.numel() or new_idx.numel()) and not owned:  # one copy per call at most
                mean, cov, owned = mean.clone(), cov.clone(), True
            nu_j, nis_j, upd_j, g_j = mean.new_zeros(B, 2), zeros_f, zeros_b, zeros_b
            if upd_idx.numel():
                # 2a. fuse landmarks already in the map
                m_sub, c_sub, nu, nis, upd, g = self._fuse(mean[upd_idx], cov[upd_idx], i, z[upd_idx, j], R)
                mean[upd_idx] = m_sub
                cov[upd_idx] = c_sub
                nu_j = nu_j.index_put((upd_idx,), nu)
                nis_j = zeros_f.index_put((upd_idx,), nis)
                upd_j = zeros_b.index_put((upd_idx,), upd)
                g_j = zeros_b.index_put((upd_idx,), g)
            if new_idx.numel():
                # 2b. initialise landmarks seen for the first time (inverse sensor model)
                m_new, rows = self._initialise(
                    mean[new_idx, :POSE_DIM], cov[new_idx, :POSE_DIM], i, z[new_idx, j], R
                )
                mean[new_idx, i : i + LANDMARK_DIM] = m_new
                cov[new_idx, i : i + LANDMARK_DIM, :] = rows
                cov[new_idx, :, i : i + LANDMARK_DIM] = rows.mT
                new_init[new_idx, j] = True
            innovations.append(nu_j)
            nises.append(nis_j)
            updated.append(upd_j)
            gated.append(g_j)
        # bearing of the pose stays wrapped
        mean = torch.cat((mean[:, :2], wrap_angle(mean[:, 2:3]), mean[:, POSE_DIM:]), dim=1)
        if L == 0:
            empty = mean.new_zeros(B, 0)
            info = UpdateInfo(mean.new_zeros(B, 0, 2), empty, init.clone(), init.clone(), init.clone())
        else:
            info = UpdateInfo(
                torch.stack(innovations, 1),
                torch.stack(nises, 1),
                torch.stack(updated, 1),
                new_init & ~init,
                torch.stack(gated, 1),
            )
        return Belief(mean, cov, new_init), info

    def _fuse(
        self, mean: Tensor, cov: Tensor, i: int, zj: Tensor, R: Tensor
    ) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor, Tensor]:
        """Fuse the measurement of the landmark at state index ``i`` for filters that all observed it.

        Args:
            mean: ``(b, d)``, cov: ``(b, d, d)``, zj: ``(b, 2)``, R: ``(2, 2)``.

        Returns:
            mean, cov, innovation ``(b, 2)`` and NIS ``(b,)`` (zero where gated), fused ``(b,)``,
            gated ``(b,)``.
        """
        b = mean.shape[0]
        pose = mean[:, :POSE_DIM]
        m = mean[:, i : i + LANDMARK_DIM]
        zhat = self.sensor(pose, m[:, None])[:, 0]
        Hx, Hm = (J[:, 0] for J in self.sensor.jacobians(pose, m[:, None]))
        U = cov[:, :, :POSE_DIM] @ Hx.mT + cov[:, :, i : i + LANDMARK_DIM] @ Hm.mT  # (b, d, 2)
        S = symmetrize(Hx @ U[:, :POSE_DIM] + Hm @ U[:, i : i + LANDMARK_DIM] + R)  # (b, 2, 2)
        nu = zj - zhat
        nu = torch.stack((nu[:, 0], wrap_angle(nu[:, 1])), dim=-1)
        S_inv = inv2x2(S)
        nis = (nu[:, None, :] @ S_inv @ nu[..., None])[:, 0, 0]
        g = nis > self.gate_threshold
        w = (~g).to(mean.dtype)
        K = (U @ S_inv) * w[:, None, None]  # (b, d, 2), zero where gated
        mean = mean + (K @ nu[..., None])[..., 0]
        if self.joseph == "expanded":
            # Sigma - K U^T - U K^T + K S K^T  ==  Sigma + K (K S - U)^T - U K^T   (two fused bmm-adds)
            cov = torch.baddbmm(cov, K, (K @ S - U).mT)
            cov = torch.baddbmm(cov, U, K.mT, alpha=-1.0)
        else:
            d = cov.shape[-1]
            H = cov.new_zeros(b, LANDMARK_DIM, d)
            H = torch.cat((Hx, H[:, :, POSE_DIM:i], Hm, H[:, :, i + LANDMARK_DIM :]), dim=2)
            A = torch.eye(d, dtype=cov.dtype, device=cov.device) - K @ H
            cov = A @ cov @ A.mT + K @ R @ K.mT
        return mean, symmetrize(cov), nu * w[:, None], nis * w, ~g, g

    def _initialise(
        self, pose: Tensor, pose_rows: Tensor, i: int, zj: Tensor, R: Tensor
    ) -> tuple[Tensor, Tensor]:
        """Inverse-sensor-model initialisation of the landmark at state index ``i``.

        Args:
            pose: ``(b, 3)`` pose mean; pose_rows: ``(b, 3, d)`` pose rows of the covariance (the slot's
                own columns are zero: not initialised yet); zj: ``(b, 2)``; R: ``(2, 2)``.

        Returns:
            The landmark mean ``(b, 2)`` and its covariance rows ``(b, 2, d)`` (cross-covariances with
            every state, ``Smm`` at the slot itself).
        """
        m_new = self.sensor.inverse(pose, zj[:, None])[:, 0]
        Gx, Gz = (J[:, 0] for J in self.sensor.inverse_jacobians(pose, zj[:, None]))
        Smm = Gx @ pose_rows[:, :, :POSE_DIM] @ Gx.mT + Gz @ R @ Gz.mT
        cross = Gx @ pose_rows  # (b, 2, d); zero at the slot itself (its columns were zero)
        rows = torch.cat((cross[:, :, :i], symmetrize(Smm), cross[:, :, i + LANDMARK_DIM :]), dim=2)
        return m_new, rows

    def step(
        self, belief: Belief, control: Control, z: Measurement, visible: Tensor, active: Tensor | None = None
    ) -> tuple[Belief, UpdateInfo]:
        """One full filter step: predict with ``u_k``, then update with ``z_k`` (see the convention)."""
        belief = self.predict(belief, control, active)  # a fresh copy, owned from here on
        if active is not None:
            visible = visible & active[:, None]
        return self.update(belief, z, visible, overwrite=True)


def landmark_errors(belief: Belief, landmarks: Landmarks) -> Tensor:
    """``(B, L)`` squared position error of each initialised landmark estimate (zero if not initialised)."""
    err = (belief.landmarks - landmarks).square().sum(-1)
    return torch.where(belief.initialized, err, torch.zeros_like(err))
