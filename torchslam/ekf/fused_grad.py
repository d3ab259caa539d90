"""The sequential update of :class:`~torchslam.ekf.EKFSLAM` as one autograd node with a hand-written backward.

Under autograd the reference update (``EKFSLAM._update_sequential``) records about a hundred small
operations per landmark, and their backward allocates and copies whole ``(B, d, d)`` covariances at every
slice, gather and scatter: the gradient actor's iteration is dominated by that overhead, not by
arithmetic. :class:`SequentialUpdate` runs the same forward without a graph (in place on its own copy,
operation for operation as the reference, so the values are the reference's bit for bit) and keeps per
landmark only what the backward needs: the ``(b, d, 5)`` columns of the covariance that ``U`` reads, ``U``,
``K``, ``S``, ``S^-1``, the innovation and the Jacobians. The backward then walks the landmarks in reverse.

Fusion of slot ``j`` (state index ``i``, the filters ``b`` that see it and have it initialised; equations of
:mod:`torchslam.ekf.filter`), with ``C = [Sigma_{:,0:3}, Sigma_{:,i:i+2}]`` and ``H = [H_x, H_m]``::

    U = C H^T,  S = sym(H U_[0:3, i:i+2] + R),  K = w U S^-1,  mu' = mu + K nu,
    Sigma' = sym(Sigma + K A^T - U K^T),  A = K S - U

(``w`` 0 where gated). Its adjoint, ``G = sym(dL/dSigma')``, ``g = dL/dmu'``::

    dL/dK = 2 G A + g nu^T,         dL/dU = -2 G K + w (dL/dK) S^-1 + [H^T sym(dL/dS)]_{rows 0:3, i:i+2}
    dL/dS = K^T G K - S^-1 (w U^T dL/dK) S^-1
    dL/dSigma = G + (dL/dU) H scattered into the columns 0:3, i:i+2
    dL/dnu = K^T g,  dL/dz = dL/dnu,  dL/dzhat = -dL/dnu (+ the proportional R's 2 sigma_r^2 r dL/dR_00 on the range)
    dL/dH = sym(dL/dS) U_[0:3, i:i+2]^T + (dL/dU)^T C

and ``dL/dH`` reaches ``mu`` through the second derivatives of the range-bearing model (the bearing's
wrap has derivative 1). Initialisation of slot ``j`` (the inverse sensor model ``m = x + z_r (cos a,
sin a)``, ``a = theta + z_b``, rows ``Gx Sigma_{0:3,:}`` and ``Smm = sym(Gx Sxx Gx^T + Gz R(z_r) Gz^T)``)
overwrites the slot's rows and columns; its adjoint takes their gradient into ``Sigma_{0:3,:}``, the
pose and the reading.

What it assumes (:func:`applies` checks each): the additive error, ``joseph="expanded"``, the additive
retraction, one update iteration (the EKF's), the stock :class:`~torchslam.sensor.RangeBearingSensor`, ``R`` without gradient, and (as every
step of the filter guarantees) a symmetric covariance whose uninitialised slots are zero. The diagnostics
(:class:`~torchslam.ekf.belief.UpdateInfo`) are returned without gradient. The one difference from
the reference's gradient: where a landmark lies within ``1e-6`` m of the estimated pose, the reference's
``clamp`` of the squared range zeroes the range's gradient and this one does not (never met in a leg). The
gradient equals the reference's to rounding (``tests/test_ekf_fused_grad.py``, float64 ``gradcheck``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import torch
from torch import Tensor

from ..geometry import wrap_angle
from ..sensor import RangeBearingSensor
from ..types import LANDMARK_DIM, POSE_DIM, Belief, Measurement, landmark_index
from .belief import UpdateInfo, symmetrize

if TYPE_CHECKING:
    from .filter import EKFSLAM

__all__ = ["SequentialUpdate", "applies", "update"]

_SENSOR_METHODS = ("forward", "jacobians", "inverse", "inverse_jacobians", "noise_cov", "unit_cov")


def applies(ekf: EKFSLAM, mean: Tensor, cov: Tensor, z: Tensor, R: Tensor) -> bool:
    """Whether :func:`update` computes the reference's update and gradient for this call (module docstring):
    autograd on and some input requiring grad, the additive error and retraction, the expanded Joseph
    form, the stock sensor model, ``R`` without gradient, one floating dtype."""
    if not getattr(ekf, "fused_grad", True) or not torch.is_grad_enabled():
        return False
    if not any(t.requires_grad for t in (mean, cov, z)) or R.requires_grad:
        return False
    if ekf.error != "additive" or ekf.retraction != "additive" or ekf.joseph != "expanded":
        return False
    if getattr(ekf, "update_iterations", 1) > 1:  # the backward is the one-step update's
        return False
    s = ekf.sensor
    if not isinstance(s, RangeBearingSensor) or any(
        getattr(type(s), f) is not getattr(RangeBearingSensor, f) for f in _SENSOR_METHODS
    ):
        return False
    return mean.dtype.is_floating_point and all(t.dtype == mean.dtype for t in (cov, z, R))


def update(
    ekf: EKFSLAM, belief: Belief, z: Measurement, visible: Tensor, R: Tensor
) -> tuple[Belief, UpdateInfo]:
    """The sequential update of ``EKFSLAM._update_sequential`` (same arguments and results, the heading
    of the pose re-wrapped), its gradient by :class:`SequentialUpdate`."""
    mean, cov, init = belief
    new_mean, new_cov, new_init, nu, nis, upd, gated = SequentialUpdate.apply(
        mean, cov, z, init, visible.detach(), R.detach(), ekf
    )
    new_mean = torch.cat((new_mean[:, :2], wrap_angle(new_mean[:, 2:3]), new_mean[:, POSE_DIM:]), dim=1)
    return Belief(new_mean, new_cov, new_init), UpdateInfo(nu, nis, upd, new_init & ~init, gated)


def _range_bearing_hessian(d: Tensor, q: Tensor, r: Tensor, gJ: Tensor) -> Tensor:
    """``(b, 2)`` gradient with respect to ``d = m - x_{0:2}`` of ``<gJ, J(d)>``, ``J = [[-dx/r, -dy/r],
    [dy/q, -dx/q]]`` the position block of ``H_x`` (``q = |d|^2``, ``r = sqrt(q)``; ``gJ (b, 2, 2)``)."""
    dx, dy = d[:, 0], d[:, 1]
    r3, q2 = r * q, q * q
    dxdy = dx * dy
    diff = (dx * dx - dy * dy) / q2
    g00, g01, g10, g11 = gJ[:, 0, 0], gJ[:, 0, 1], gJ[:, 1, 0], gJ[:, 1, 1]
    gx = -g00 * dy * dy / r3 + g01 * dxdy / r3 - g10 * 2 * dxdy / q2 + g11 * diff
    gy = g00 * dxdy / r3 - g01 * dx * dx / r3 + g10 * diff + g11 * 2 * dxdy / q2
    return torch.stack((gx, gy), -1)


class SequentialUpdate(torch.autograd.Function):
    """``(mean (B, d), cov (B, d, d), z (B, L, 2), init (B, L), visible (B, L), R (2, 2), ekf) ->
    (mean', cov', init', innovations, nis, updated, gated)`` (the heading not yet re-wrapped); gradients
    to ``mean``, ``cov`` and ``z`` (module docstring)."""

    @staticmethod
    def forward(
        ctx: Any, mean: Tensor, cov: Tensor, z: Tensor, init: Tensor, visible: Tensor, R: Tensor, ekf: Any
    ):  # noqa: D102
        B, L = init.shape
        prop = ekf.sensor.proportional
        mean, cov, new_init = mean.clone(), cov.clone(), init.clone()
        innovations = mean.new_zeros(B, L, 2)
        nises = mean.new_zeros(B, L)
        updated = torch.zeros(B, L, dtype=torch.bool, device=mean.device)
        gated = torch.zeros_like(updated)
        saved: list[tuple] = []  # per slot: (j, fuse record or None, initialisation record or None)
        seen = visible.any(0).tolist()
        for j in range(L):
            if not seen[j]:
                continue
            i = landmark_index(j)
            vis_j = visible[:, j]
            upd_idx = (vis_j & init[:, j]).nonzero()[:, 0]
            new_idx = (vis_j & ~init[:, j]).nonzero()[:, 0]
            fuse = ini = None
            if upd_idx.numel():
                # fusion, operation for operation as EKFSLAM._fuse
                m_all, c_all, zj = mean[upd_idx], cov[upd_idx], z[upd_idx, j]
                pose, m = m_all[:, :POSE_DIM], m_all[:, i : i + LANDMARK_DIM]
                zhat, _, Hx, Hm, U, S, nu, S_inv, nis, g, w, K = ekf._gain(m_all, c_all, i, zj, R)
                C3, Ci = c_all[:, :, :POSE_DIM], c_all[:, :, i : i + LANDMARK_DIM]
                m_all = m_all + (K @ nu[..., None])[..., 0]
                c_new = torch.baddbmm(c_all, K, (K @ S - U).mT)
                c_new = symmetrize(torch.baddbmm(c_new, U, K.mT, alpha=-1.0))
                mean[upd_idx] = m_all
                cov[upd_idx] = c_new
                innovations[upd_idx, j] = nu * w[:, None]
                nises[upd_idx, j] = nis * w
                updated[upd_idx, j] = ~g
                gated[upd_idx, j] = g
                dxy = m - pose[:, :2]
                q = dxy.square().sum(-1).clamp_min(1e-12)
                fuse = (
                    upd_idx,
                    C3.clone(),
                    Ci.clone(),
                    U,
                    K,
                    S,
                    S_inv,
                    nu,
                    w,
                    Hx,
                    Hm,
                    dxy,
                    q,
                    q.sqrt(),
                    zhat[:, 0],
                )
            if new_idx.numel():
                # initialisation, as EKFSLAM._initialise
                pose, rows3, zj = mean[new_idx, :POSE_DIM], cov[new_idx, :POSE_DIM], z[new_idx, j]
                m_new, rows = ekf._initialise(pose, rows3, i, zj, R)
                mean[new_idx, i : i + LANDMARK_DIM] = m_new
                cov[new_idx, i : i + LANDMARK_DIM, :] = rows
                cov[new_idx, :, i : i + LANDMARK_DIM] = rows.mT
                new_init[new_idx, j] = True
                ini = (new_idx, rows3.clone(), pose[:, 2].clone(), zj.clone())
            saved.append((j, fuse, ini))
        ctx.saved = saved
        ctx.ekf, ctx.R, ctx.prop = ekf, R, prop
        ctx.mark_non_differentiable(new_init, innovations, nises, updated, gated)
        return mean, cov, new_init, innovations, nises, updated, gated

    @staticmethod
    def backward(ctx: Any, gM: Tensor | None, gC: Tensor | None, *_: Any):  # noqa: D102
        saved, ekf, R, prop = ctx.saved, ctx.ekf, ctx.R, ctx.prop
        if gM is None and gC is None:
            return None, None, None, None, None, None, None
        if gM is None:
            gM = torch.zeros(gC.shape[:2], dtype=gC.dtype, device=gC.device)
        if gC is None:
            gC = gM.new_zeros(*gM.shape, gM.shape[1])
        gM, gC = gM.clone(), gC.clone()  # written in place below, row block by row block
        Bn, L = gM.shape[0], (gM.shape[1] - POSE_DIM) // LANDMARK_DIM
        gz = gM.new_zeros(Bn, L, 2)
        s_r2 = R[0, 0]  # sigma_range^2 of the unit R (the proportional model's R_00 = s_r2 r^2)
        for j, fuse, ini in reversed(saved):
            i = landmark_index(j)
            sl = slice(i, i + LANDMARK_DIM)
            if ini is not None:
                idx, rows3, theta, zj = ini
                gCs, gMs = gC[idx], gM[idx]
                zr, zb = zj[:, 0], zj[:, 1]
                ang = theta + zb
                c, s = torch.cos(ang), torch.sin(ang)
                one, zero = torch.ones_like(c), torch.zeros_like(c)
                Gx = torch.stack(
                    (torch.stack((one, zero, -zr * s), -1), torch.stack((zero, one, zr * c), -1)), -2
                )
                Gz = torch.stack((torch.stack((c, -zr * s), -1), torch.stack((s, zr * c), -1)), -2)
                Rj = ekf._noise_at(R, zr)
                Rj = Rj.expand(idx.shape[0], 2, 2)
                # the slot's rows, its columns (its block: the column write, Smm^T) overwrite the old ones
                g_rows = gCs[:, sl, :] + gCs[:, :, sl].mT  # (b, 2, d); the block counted twice, fixed below
                g_smm = gCs[:, sl, sl].mT
                g_cross = g_rows.clone()
                g_cross[:, :, sl] = 0.0
                gY = symmetrize(g_smm)
                Pxx = rows3[:, :, :POSE_DIM]
                gGx = g_cross @ rows3.mT + gY @ Gx @ Pxx.mT + gY.mT @ Gx @ Pxx
                gP3 = Gx.mT @ g_cross  # (b, 3, d)
                gP3[:, :, :POSE_DIM] += Gx.mT @ gY @ Gx
                gGz = gY @ Gz @ Rj.mT + gY.mT @ Gz @ Rj
                gm = gMs[:, sl]
                g_zr = (gm * torch.stack((c, s), -1)).sum(-1)
                g_ang = zr * (gm[:, 1] * c - gm[:, 0] * s)
                g_zr = g_zr - gGx[:, 0, 2] * s + gGx[:, 1, 2] * c - gGz[:, 0, 1] * s + gGz[:, 1, 1] * c
                g_ang = g_ang - gGx[:, 0, 2] * zr * c - gGx[:, 1, 2] * zr * s
                g_ang = (
                    g_ang
                    - gGz[:, 0, 0] * s
                    - gGz[:, 0, 1] * zr * c
                    + gGz[:, 1, 0] * c
                    - gGz[:, 1, 1] * zr * s
                )
                if prop:
                    gR = Gz.mT @ gY @ Gz
                    g_zr = g_zr + gR[:, 0, 0] * 2.0 * s_r2 * zr
                gCs[:, sl, :] = 0.0
                gCs[:, :, sl] = 0.0
                gCs[:, :POSE_DIM, :] += gP3
                gMs = gMs.clone()
                gMs[:, :2] += gm
                gMs[:, 2] += g_ang
                gMs[:, sl] = 0.0
                gC[idx] = gCs
                gM[idx] = gMs
                gz[idx, j] += torch.stack((g_zr, g_ang), -1)
            if fuse is not None:
                idx, C3, Ci, U, K, S, S_inv, nu, w, Hx, Hm, dxy, q, r, rhat = fuse
                G = symmetrize(gC[idx])
                gMs = gM[idx]
                A = K @ S - U
                wk = w[:, None, None]
                gK = 2.0 * (G @ A) + gMs[:, :, None] * nu[:, None, :]
                gU = -2.0 * (G @ K) + wk * (gK @ S_inv.mT)
                g_sinv = wk * (U.mT @ gK)
                gS = K.mT @ G @ K - S_inv.mT @ g_sinv @ S_inv.mT
                gY = symmetrize(gS)
                U3, Ui = U[:, :POSE_DIM], U[:, sl]
                gU[:, :POSE_DIM] += Hx.mT @ gY
                gU[:, sl] += Hm.mT @ gY
                gHx = gY @ U3.mT + gU.mT @ C3
                gHm = gY @ Ui.mT + gU.mT @ Ci
                g_nu = (K.mT @ gMs[:, :, None])[..., 0]  # (b, 2)
                g_zhat = -g_nu
                if prop:
                    g_zhat = g_zhat + torch.stack(
                        (gY[:, 0, 0] * 2.0 * s_r2 * rhat, torch.zeros_like(rhat)), -1
                    )
                gd = _range_bearing_hessian(dxy, q, r, gHx[:, :, :2] - gHm)
                g_pose = (Hx.mT @ g_zhat[..., None])[..., 0]
                g_lm = (Hm.mT @ g_zhat[..., None])[..., 0] + gd
                g_pose = g_pose - torch.cat((gd, torch.zeros_like(gd[:, :1])), -1)
                G[:, :, :POSE_DIM] += gU @ Hx
                G[:, :, sl] += gU @ Hm
                gMs = gMs.clone()
                gMs[:, :POSE_DIM] += g_pose
                gMs[:, sl] += g_lm
                gC[idx] = G
                gM[idx] = gMs
                gz[idx, j] += g_nu
        return gM, gC, gz, None, None, None, None
