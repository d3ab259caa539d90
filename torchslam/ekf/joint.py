"""The joint update of :class:`~torchslam.ekf.EKFSLAM` (``update="joint"``).

All ``m`` landmarks of a filter that are visible *and* already initialised are fused in one update with
the stacked measurement (Thrun et al., Table 10.1 with every measurement at once), linearised at the
predicted mean. ``H`` is ``(2m, d)``, row block ``k`` touching the pose columns and landmark ``k``'s two
columns; only those ``c = 3 + 2m`` columns are gathered (``P[cols, :]``, contiguous rows: ``P`` is
symmetric)::

    U      = P H^T                                      (d, 2m)
    S      = H P H^T + blockdiag(R, ..., R)             (2m, 2m)
    K      = U S^{-1}                                   (closed form for m = 1, Cholesky solve otherwise)
    mu'    = mu + K nu,   nu = z - h(mu)                 (bearings wrapped)
    Sigma' = Sigma - K U^T - U K^T + K S K^T            (Joseph form, expanded)
           = Sigma + A + A^T,   A = (K S / 2 - U) K^T

``A + A^T`` is exactly symmetric, so a symmetric prior gives an exactly symmetric posterior: this is the
symmetrisation. ``joseph="full"`` evaluates ``(I - K H) Sigma (I - K H)^T + K R K^T`` with the dense ``H``.
A batch is padded to its largest ``m``: padded rows have ``H = 0``, an identity block in ``S`` and a zero
innovation, so they change nothing. Only the filters that fuse something are touched (the whole batch in
place, or a subset through ``index_add_``).

Differences from the sequential update, all of second order in the innovation (equal when the mean does
not move, e.g. zero innovation; tested): the sequential update relinearises ``h`` after each landmark, the
joint one does not. The NIS reported (and gated on) is each landmark's *marginal* NIS
``nu_k^T S_kk^{-1} nu_k`` from its own block of ``S`` at the predicted mean, not the NIS after the
landmarks before it; a gated landmark is dropped from the stack. Landmarks seen for the first time are
initialised *after* the joint fusion, from the posterior (the sequential update initialises slot ``j``
from the posterior of slots ``< j``); several new landmarks of one filter are initialised one after
another in slot order, so their cross-covariances are those of the sequential initialisation.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from torch import Tensor

from ..geometry import wrap_angle
from ..types import LANDMARK_DIM, POSE_DIM, Belief, Measurement
from .belief import UpdateInfo, inv2x2, symmetrize

if TYPE_CHECKING:
    from .filter import EKFSLAM

__all__ = ["update_joint"]


def _block_diag(blocks: Tensor) -> Tensor:
    """``(b, m, r, s)`` blocks -> ``(b, m, r, m s)``: row block ``k`` holds ``blocks[:, k]`` in column block
    ``k`` and zeros elsewhere (reshape to ``(b, m r, m s)`` for the block-diagonal matrix)."""
    b, m, r, s = blocks.shape
    out = blocks.new_zeros(b, m, r, m, s)
    torch.diagonal(out, dim1=1, dim2=3).copy_(blocks.permute(0, 2, 3, 1))  # out[:, k, :, k] = blocks[:, k]
    return out.reshape(b, m, r, m * s)


def update_joint(
    ekf: EKFSLAM, belief: Belief, z: Measurement, visible: Tensor, overwrite: bool, positions: Tensor | None
) -> tuple[Belief, UpdateInfo]:
    """``update="joint"``: one stacked update of every visible, initialised landmark (module docstring).

    Shapes: ``b`` filters fuse something, each at most ``m`` landmarks; ``c = 3 + 2m`` compact columns
    (the pose, then the fused landmarks' columns in slot order, padding last).
    """
    mean, cov, init = belief
    B, L = init.shape
    d = mean.shape[1]
    R = ekf.sensor.unit_cov(mean)  # the constant R; the proportional one at 1 m (scaled per landmark)
    fuse = visible & init  # candidates; the gate may still drop some
    new = visible & ~init
    innovation = mean.new_zeros(B, L, 2)
    nis = mean.new_zeros(B, L)
    updated = torch.zeros_like(init)
    gated = torch.zeros_like(init)
    count = fuse.sum(1)
    m = int(count.max()) if B and L else 0  # one host sync per step
    n_new = new.sum(1)
    rounds = int(n_new.max()) if B and L else 0  # new landmarks of the busiest filter
    if (m or rounds) and not overwrite:  # one copy per call at most
        cov = cov.clone()
    if m:
        # 1. the filters that fuse anything: the whole batch (in place) or a gathered subset
        whole = bool((count > 0).all())
        rows = None if whole else (count > 0).nonzero()[:, 0]
        sel = (lambda t: t) if rows is None else (lambda t: t[rows])  # noqa: E731
        mean_s, fuse_s, cnt_s, z_s = sel(mean), sel(fuse), sel(count), sel(z)
        b = mean_s.shape[0]
        # 2. slots to fuse first, in slot order (a stable sort keeps them distinct), padding after
        slots = torch.argsort((~fuse_s).to(torch.int8), dim=1, stable=True)[:, :m]  # (b, m)
        valid = torch.arange(m, device=mean.device) < cnt_s[:, None]  # (b, m)
        pose = mean_s[:, :POSE_DIM]
        lm = mean_s[:, POSE_DIM:].reshape(b, L, LANDMARK_DIM)
        lm = lm.gather(1, slots[..., None].expand(b, m, LANDMARK_DIM))
        # padding: a benign point 1 m from the pose keeps h and its Jacobians finite; H is zeroed
        lm = torch.where(valid[..., None], lm, pose[:, None, :2] + 1.0)
        zj = z_s.gather(1, slots[..., None].expand(b, m, 2))
        # 3. stacked H in compact columns, innovation, S = H P H^T + blockdiag(R) (identity padding)
        zhat = ekf.sensor(pose, lm)
        Hx, Hm = ekf.sensor.jacobians(pose, lm)  # (b, m, 2, 3), (b, m, 2, 2)
        vmask = valid[..., None, None].to(mean.dtype)
        Hx, Hm = Hx * vmask, Hm * vmask
        ar2 = torch.arange(LANDMARK_DIM, device=mean.device)
        lm_cols = (POSE_DIM + LANDMARK_DIM * slots[..., None] + ar2).reshape(b, 2 * m)
        cols = torch.cat((torch.arange(POSE_DIM, device=mean.device).expand(b, POSE_DIM), lm_cols), 1)
        c = cols.shape[1]  # (b, c): the state indices H touches
        Hc = torch.cat((Hx, _block_diag(Hm)), -1).reshape(b, 2 * m, c)  # H on those columns
        # rows of P at those indices (P is symmetric: P[cols, :] = P[:, cols]^T), contiguous gathers
        filt = torch.arange(B, device=mean.device) if rows is None else rows
        Pr = cov.reshape(B * d, d).index_select(0, (cols + d * filt[:, None]).reshape(-1))
        Pr = Pr.reshape(b, c, d)
        Ut = Hc @ Pr  # (b, 2m, d) = (P H^T)^T
        S = Ut.gather(2, cols[:, None, :].expand(b, 2 * m, c)) @ Hc.mT  # (b, 2m, 2m) = H P H^T
        eye2 = torch.eye(2, dtype=mean.dtype, device=mean.device)
        Rm = ekf._noise_at(R, zhat[..., 0])  # (2, 2) or, proportional, (b, m, 2, 2) at the predicted r
        Rb = torch.where(valid[..., None, None], Rm, eye2)  # (b, m, 2, 2): R, identity for padding
        Rblk = _block_diag(Rb).reshape(b, 2 * m, 2 * m)
        S = symmetrize(S + Rblk)
        nu = zj - zhat
        nu = torch.stack((nu[..., 0], wrap_angle(nu[..., 1])), dim=-1) * valid[..., None]  # (b, m, 2)
        # 4. marginal NIS of each landmark from its own 2x2 block of S; the gate drops landmarks
        Sk = torch.diagonal(S.reshape(b, m, 2, m, 2), dim1=1, dim2=3).permute(0, 3, 1, 2)
        nis_s = (nu[..., :, None] * inv2x2(Sk) * nu[..., None, :]).sum((-2, -1))  # (b, m)
        g_s = valid & (nis_s > ekf.gate_threshold)
        keep = valid & ~g_s
        if ekf.gate_prob is not None:
            # a gated landmark leaves the stack: its rows of U^T and its rows/cols of S become padding
            w2 = keep.repeat_interleave(2, dim=1).to(mean.dtype)  # (b, 2m)
            Ut = Ut * w2[:, :, None]
            S = S * (w2[:, :, None] * w2[:, None, :]) + torch.diag_embed(1.0 - w2)
            nu = nu * keep[..., None]
        # 5. gain K^T = S^-1 U^T (closed form for one landmark, Cholesky otherwise)
        if m == 1:
            Kt = inv2x2(S) @ Ut
        else:
            Kt = torch.cholesky_solve(Ut, torch.linalg.cholesky_ex(S).L)  # (b, 2m, d)
        dmean = (nu.reshape(b, 1, 2 * m) @ Kt)[:, 0]  # (b, d) = K nu
        # 6. Joseph form: Sigma - K U^T - U K^T + K S K^T = Sigma + A + A^T with A = (K S / 2 - U) K^T;
        #    A + A^T is exactly symmetric, so a symmetric prior stays exactly symmetric
        if ekf.joseph == "expanded":
            A = (0.5 * (S @ Kt) - Ut).mT @ Kt
            D = A + A.mT
            if rows is None:
                cov.add_(D)
            else:
                cov.index_add_(0, rows, D)
        else:
            H = Hc.new_zeros(b, 2 * m, d).scatter_add(2, cols[:, None, :].expand(b, 2 * m, c), Hc)
            IKH = torch.eye(d, dtype=mean.dtype, device=mean.device) - Kt.mT @ H
            P = sel(cov)
            P = symmetrize(IKH @ P @ IKH.mT + Kt.mT @ Rblk @ Kt)
            if rows is None:
                cov.copy_(P)
            else:
                cov.index_copy_(0, rows, P)
        if ekf.error == "invariant":  # the transport of the stacked correction
            if rows is None:
                cov = ekf._transport(cov, dmean, positions)
            else:
                cov.index_copy_(0, rows, ekf._transport(cov[rows], dmean, positions))
        mean = mean + dmean if rows is None else mean.index_add(0, rows, dmean)
        # 7. diagnostics back into (B, L) slot layout
        bidx = (
            torch.arange(b, device=mean.device)[:, None].expand(b, m)
            if rows is None
            else rows[:, None].expand(b, m)
        )
        innovation = innovation.index_put((bidx, slots), nu)
        nis = nis.index_put((bidx, slots), nis_s * keep)
        updated = updated.index_put((bidx, slots), keep)
        gated = gated.index_put((bidx, slots), g_s)
    elif rounds and not overwrite:
        mean = mean.clone()
    # 8. initialise new landmarks from the posterior; round r takes every filter's r-th new slot (slot
    #    order), so landmarks new at the same step join one after another, as in the sequential loop
    if rounds:
        rank = torch.cumsum(new.to(torch.int8), dim=1) * new  # (B, L): 1, 2, ... on the new slots
        for r in range(1, rounds + 1):
            f_idx, j_idx = (rank == r).nonzero(as_tuple=True)  # at most one slot per filter
            mean, cov = ekf._initialise_rows(mean, cov, f_idx, j_idx, z[f_idx, j_idx], R)
    new_init = init | new
    mean = torch.cat((mean[:, :2], wrap_angle(mean[:, 2:3]), mean[:, POSE_DIM:]), dim=1)
    info = UpdateInfo(innovation, nis, updated, new, gated)
    return Belief(mean, cov, new_init), info
