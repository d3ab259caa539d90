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

Update (``update="sequential"``, the default and the reference), one visible landmark at a time
(sequential updates are exact for independent measurement noise).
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

Iterated update (``update_iterations=n > 1``; Bell & Cathey, "The iterated Kalman filter update as a
Gauss-Newton method", IEEE TAC 1993; Bar-Shalom, Li & Kirubarajan 2001, sec. 10.5): each reading's fusion
takes ``n`` Gauss-Newton steps on its MAP cost ``|x - mu|^2_{Sigma^-1} + |z - h(x)|^2_{R^-1}`` instead of one,
relinearising ``h`` (and the proportional ``R``) at each iterate ``x_i`` (``x_0 = mu``; ``H_i``, ``U_i``,
``S_i``, ``K_i`` at ``x_i``, the prior ``Sigma`` throughout)::

    x_{i+1} = mu + K_i (z - h(x_i) + H_i (x_i - mu)),   i = 0 .. n - 1      (bearing wrapped)
    mu'     = x_n,   Sigma' = the Joseph form above with K_{n-1}, U_{n-1}, S_{n-1}

so ``n = 1`` is the EKF above, operation for operation. The gate, the NIS and the innovation are those of
the prior linearisation ``x_0`` (a reading is accepted or refused on the prediction alone, as in the
EKF); a gated reading moves nothing at any step. A fixed number of steps, no convergence test (no branch
on tensor values). With ``error="invariant"`` the steps are the same (the first-order prior of the
additive retraction is the same quadratic in ``e``) and the transport takes the whole correction
``x_n - mu``; the exponential retraction and ``update="joint"`` refuse ``n > 1``. ``n > 1`` runs the torch
code (the compiled and the autograd-fused updates are the ``n = 1`` update).

Measurement noise ``R`` (:class:`~torchslam.sensor.RangeBearingSensor`, ``noise_model``): the constant
model's ``R`` is one ``(2, 2)`` matrix. The proportional model's range std is ``sigma_range * r``: the
update evaluates ``R`` at the *predicted* range ``r = |m_hat - x_hat|`` of each landmark (at the
linearisation point, as ``H`` is; ``dR/dx`` is not part of ``H``), the initialisation at the *measured*
range ``z_r`` (``Smm = Gx Sxx Gx^T + Gz R(z_r) Gz^T``).

Optional innovation gating: a measurement whose NIS ``nu^T S^-1 nu`` exceeds the chi-square(2) quantile
``-2 ln(1 - gate_prob)`` is rejected (reported in :class:`UpdateInfo`).

The other update paths have their own modules: the joint update (:mod:`torchslam.ekf.joint`), the
invariant error (:mod:`torchslam.ekf.invariant`) and the compiled backend (:mod:`torchslam.ekf.compiled`),
each with its equations.
"""

from __future__ import annotations

import math
import numbers

import torch
from torch import Tensor, nn

from .. import csrc
from ..geometry import wrap_angle
from ..motion import MotionModel
from ..sensor import RangeBearingSensor
from ..types import LANDMARK_DIM, POSE_DIM, Belief, Control, Measurement, landmark_index
from . import compiled, fused_grad
from .belief import UpdateInfo, inv2x2, symmetrize
from .invariant import exponential, transport
from .joint import update_joint

__all__ = ["BACKENDS", "ERRORS", "RETRACTIONS", "UPDATE_MODES", "EKFSLAM"]

UPDATE_MODES = ("sequential", "joint")
ERRORS = ("additive", "invariant")
RETRACTIONS = ("additive", "exponential")  # how the invariant filter's mean takes a correction
BACKENDS = ("auto", "torch", "cpp")


class EKFSLAM(nn.Module):
    """Batched EKF-SLAM filter.

    Args:
        motion: the odometry model (eqs. 5-9) used for prediction.
        sensor: the range-bearing model used for updates and initialisation.
        gate_prob: chi-square gate probability (e.g. 0.999); ``None`` disables gating.
        joseph: ``"expanded"`` (O(d^2) per landmark) or ``"full"`` (dense reference, O(d^3)).
        update: ``"sequential"`` (one visible landmark at a time, the reference) or ``"joint"`` (all
            visible, initialised landmarks of a step in one stacked update; faster for large batches).
        backend: the sequential filter's implementation: ``"torch"`` (the reference), ``"cpp"`` (the
            compiled loops, :meth:`step` fused into one pass; raises if they cannot be built) or ``"auto"``
            (compiled when it can be built, one warning and torch otherwise). Either compiled choice
            runs torch where the compiled loops do not apply (module docstring); ``TORCHSLAM_NO_EXT=1``
            forces torch.
        error: ``"additive"`` (the standard EKF) or ``"invariant"`` (the covariance of the right-invariant
            error, transported at each correction: module docstring; torch code only).
        retraction: with ``error="invariant"``, how the mean takes a correction: ``"additive"`` (the
            exponential map's first order, the default) or ``"exponential"`` (the group's exponential,
            exact for large heading corrections; module docstring; ``update="sequential"`` only).
        update_iterations: Gauss-Newton steps per fused reading, an integer >= 1: 1 is the EKF, more the
            iterated EKF (module docstring; ``update="sequential"`` and the additive retraction only).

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
        update: str = "sequential",
        backend: str = "auto",
        error: str = "additive",
        retraction: str = "additive",
        update_iterations: int = 1,
    ) -> None:
        super().__init__()
        n = update_iterations
        if isinstance(n, bool) or not isinstance(n, numbers.Integral) or n < 1:
            raise ValueError(f"update_iterations: must be an integer >= 1, got {n!r}")
        if n > 1 and (update != "sequential" or retraction != "additive"):
            raise ValueError(
                f"update_iterations: {n} needs update='sequential' and retraction='additive', got "
                f"update={update!r}, retraction={retraction!r}"
            )
        if error not in ERRORS:
            raise ValueError(f"error: must be one of {', '.join(map(repr, ERRORS))}, got {error!r}")
        if retraction not in RETRACTIONS:
            raise ValueError(
                f"retraction: must be one of {', '.join(map(repr, RETRACTIONS))}, got {retraction!r}"
            )
        if retraction == "exponential" and (error != "invariant" or update != "sequential"):
            raise ValueError(
                f"retraction: 'exponential' needs error='invariant' and update='sequential', got error={error!r}, "
                f"update={update!r}"
            )
        if joseph not in ("expanded", "full"):
            raise ValueError(f"joseph: must be 'expanded' or 'full', got {joseph!r}")
        if update not in UPDATE_MODES:
            raise ValueError(f"update: must be one of {', '.join(map(repr, UPDATE_MODES))}, got {update!r}")
        if gate_prob is not None and not 0.0 < gate_prob < 1.0:
            raise ValueError(f"gate_prob: must be in (0, 1) or None, got {gate_prob}")
        if backend not in BACKENDS:
            raise ValueError(f"backend: must be one of {', '.join(map(repr, BACKENDS))}, got {backend!r}")
        if backend == "cpp" and not csrc.disabled() and csrc.ekf_extension() is None:
            raise RuntimeError(
                f"backend='cpp': the compiled EKF update could not be built ({csrc.ekf_extension_error()}); "
                "use backend='auto' or 'torch'"
            )
        self.backend = backend
        self.error = error
        self.retraction = retraction
        self.update_iterations = int(n)
        self.motion = motion
        self.sensor = sensor
        self.joseph = joseph
        self.update_mode = update
        self.gate_prob = gate_prob
        # chi-square(2) quantile in closed form: CDF(x) = 1 - exp(-x / 2)
        self.gate_threshold = math.inf if gate_prob is None else -2.0 * math.log(1.0 - gate_prob)
        # under autograd the sequential update is one node with a hand-written backward
        # (torchslam.ekf.fused_grad); False records the reference's operations instead
        self.fused_grad = True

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
        ext = self._extension(mean, cov, control, Sxx, updates=False)
        if ext is not None:  # the same writes in one pass over each filter's covariance
            new_cov = cov if overwrite else cov.clone()
            with torch.no_grad():
                g02, g12 = g02.reshape(-1).contiguous(), g12.reshape(-1).contiguous()
                ext.predict_cov(new_cov, g02, g12, Sxx.contiguous())
            return Belief(torch.cat((new_pose, mean[:, POSE_DIM:]), dim=1), new_cov, init)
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
        self,
        belief: Belief,
        z: Measurement,
        visible: Tensor,
        *,
        overwrite: bool = False,
        positions: Tensor | None = None,
    ) -> tuple[Belief, UpdateInfo]:
        """Measurement step ``belief_{k|k-1} -> belief_{k|k}`` with known data association.

        Args:
            belief: predicted belief with ``L`` slots.
            z: ``(B, L, 2)`` measurements (range, bearing) of every slot; entries with ``visible`` False
                are ignored (any finite value).
            visible: ``(B, L)`` bool, which slots were observed at this step.
            overwrite: the caller hands ``belief``'s tensors over (e.g. fresh from :meth:`predict`), so
                they are updated in place instead of copied first.
            positions: optional ``(L,)`` bool, the slots that hold world-frame positions (default: all);
                with ``error="invariant"`` only they move with the heading (module docstring).

        Returns:
            The posterior belief and :class:`UpdateInfo`.
        """
        L = belief.initialized.shape[1]
        if positions is not None and positions.shape != (L,):
            raise ValueError(f"positions: must have shape ({L},), got {tuple(positions.shape)}")
        if self.update_mode == "joint":
            return update_joint(self, belief, z, visible, overwrite, positions)
        return self._update_sequential(belief, z, visible, overwrite, positions)

    def _transport(self, cov: Tensor, delta: Tensor, positions: Tensor | None) -> Tensor:
        """``error="invariant"``: :func:`torchslam.ekf.invariant.transport`; ``cov`` itself for the
        additive error."""
        return transport(cov, delta, positions) if self.error == "invariant" else cov

    def _extension(self, mean: Tensor, cov: Tensor, *others: Tensor, updates: bool = True):
        """The compiled module if this call can use it, else ``None``
        (:func:`torchslam.ekf.compiled.extension`)."""
        return compiled.extension(self, mean, cov, *others, updates=updates)

    def _update_sequential(
        self, belief: Belief, z: Measurement, visible: Tensor, overwrite: bool, positions: Tensor | None
    ) -> tuple[Belief, UpdateInfo]:
        """``update="sequential"``: one visible landmark at a time, in slot order (the reference)."""
        mean, cov, init = belief
        B, L = init.shape
        R = self.sensor.unit_cov(mean)  # the constant R; the proportional one at 1 m (scaled per landmark)
        ext = self._extension(mean, cov, z, R)
        if ext is not None:
            return compiled.update_compiled(self, ext, belief, z, visible, R, overwrite)
        if fused_grad.applies(self, mean, cov, z, R):  # under autograd: one node, hand-written backward
            return fused_grad.update(self, belief, z, visible, R)
        zeros_f, zeros_b = mean.new_zeros(B), torch.zeros(B, dtype=torch.bool, device=mean.device)
        innovations, nises, updated, gated = [], [], [], []
        new_init = init.clone()
        owned = overwrite
        seen = visible.any(0).tolist()  # one host sync: slots nobody sees cost nothing below
        for j in range(L):
            # Only the filters that see landmark j do any work: gather them, fuse, scatter back. The
            # result is the same as masking the whole batch, at the cost of the visible subset.
            if not seen[j]:
                innovations.append(mean.new_zeros(B, 2))
                nises.append(zeros_f)
                updated.append(zeros_b)
                gated.append(zeros_b)
                continue
            i = landmark_index(j)
            vis_j = visible[:, j]
            upd_idx = (vis_j & init[:, j]).nonzero()[:, 0]
            new_idx = (vis_j & ~init[:, j]).nonzero()[:, 0]
            if (upd_idx.numel() or new_idx.numel()) and not owned:  # one copy per call at most
                mean, cov, owned = mean.clone(), cov.clone(), True
            nu_j, nis_j, upd_j, g_j = mean.new_zeros(B, 2), zeros_f, zeros_b, zeros_b
            if upd_idx.numel():
                # 2a. fuse landmarks already in the map
                sub_init = new_init[upd_idx] if self.retraction == "exponential" else None  # its only use
                m_sub, c_sub, nu, nis, upd, g = self._fuse(
                    mean[upd_idx], cov[upd_idx], i, z[upd_idx, j], R, positions, sub_init
                )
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

    def _noise_at(self, R: Tensor, ranges: Tensor) -> Tensor:
        """The measurement noise at ``ranges (...)`` [m] from ``R = sensor.unit_cov(...)`` ``(2, 2)``: ``R``
        itself for the constant model (it broadcasts), ``(..., 2, 2)`` ``diag((sigma_range r)^2,
        sigma_bearing^2)`` for the proportional one."""
        return self.sensor.noise_cov(R, ranges) if self.sensor.proportional else R

    def _gain(
        self, mean: Tensor, cov: Tensor, i: int, zj: Tensor, R: Tensor
    ) -> tuple[
        Tensor, Tensor, Tensor, Tensor, Tensor, Tensor, Tensor, Tensor, Tensor, Tensor, Tensor, Tensor
    ]:
        """The terms of fusing ``zj (b, 2)`` into the landmark at state index ``i`` (:meth:`_fuse`; also the
        forward of :mod:`torchslam.ekf.fused_grad`, which must compute them operation for operation alike).

        Returns:
            ``zhat (b, 2)``, ``R`` at the predicted range (``(2, 2)`` or ``(b, 2, 2)``), ``Hx (b, 2, 3)``,
            ``Hm (b, 2, 2)``, ``U = P H^T (b, d, 2)``, ``S (b, 2, 2)``, the wrapped innovation ``nu (b, 2)``,
            ``S^-1``, ``nis (b,)``, ``gated (b,)``, ``w = ~gated`` as the dtype and the gain ``K (b, d, 2)``
            (zero where gated).
        """
        pose = mean[:, :POSE_DIM]
        m = mean[:, i : i + LANDMARK_DIM]
        zhat = self.sensor(pose, m[:, None])[:, 0]
        R = self._noise_at(R, zhat[:, 0])  # (2, 2), or (b, 2, 2) at the predicted range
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
        return zhat, R, Hx, Hm, U, S, nu, S_inv, nis, g, w, K

    def _fuse(
        self,
        mean: Tensor,
        cov: Tensor,
        i: int,
        zj: Tensor,
        R: Tensor,
        positions: Tensor | None = None,
        init: Tensor | None = None,
    ) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor, Tensor]:
        """Fuse the measurement of the landmark at state index ``i`` for filters that all observed it.

        Args:
            mean: ``(b, d)``, cov: ``(b, d, d)``, zj: ``(b, 2)``, R: ``(2, 2)`` (:meth:`_noise_at`: the
                proportional model scales it at the predicted range); positions: see :meth:`update`;
            init: ``(b, L)`` the initialised slots (``retraction="exponential"`` moves only those).

        Returns:
            mean, cov, innovation ``(b, 2)`` and NIS ``(b,)`` (zero where gated), fused ``(b,)``,
            gated ``(b,)``.
        """
        b = mean.shape[0]
        R0 = R
        _, R, Hx, Hm, U, S, nu, _, nis, g, w, K = self._gain(mean, cov, i, zj, R)
        delta = (K @ nu[..., None])[..., 0]
        for _ in range(self.update_iterations - 1):
            # the iterated update (module docstring): relinearise at x = mean + delta, the gate of x_0 kept
            _, R, Hx, Hm, U, S, nu_x, S_inv, _, _, _, _ = self._gain(mean + delta, cov, i, zj, R0)
            K = (U @ S_inv) * w[:, None, None]
            moved = Hx @ delta[:, :POSE_DIM, None] + Hm @ delta[:, i : i + LANDMARK_DIM, None]
            delta = (K @ (nu_x[..., None] + moved))[..., 0]
        if self.retraction == "additive":
            mean = mean + delta
        else:  # the transport takes what the mean moved by (module docstring)
            old, mean = mean, exponential(mean, delta, init, positions)
            delta = mean - old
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
        cov = self._transport(symmetrize(cov), delta, positions)
        return mean, cov, nu * w[:, None], nis * w, ~g, g

    def _sighting(
        self, pose: Tensor, pose_rows: Tensor, zj: Tensor, R: Tensor
    ) -> tuple[Tensor, Tensor, Tensor]:
        """The inverse sensor model's new landmark for a first sighting ``zj (b, 2)`` from ``pose (b, 3)``:
        its mean ``(b, 2)``, its covariance ``Smm = sym(Gx Pxx Gx^T + Gz R Gz^T)`` ``(b, 2, 2)`` and its
        cross-covariance rows ``Gx P_x,* (b, 2, d)`` from the covariance's pose rows ``pose_rows (b, 3, d)``
        (zero at the slot itself, whose columns are zero before initialisation). ``R (2, 2)``: see
        :meth:`_noise_at` (the proportional model scales it at the measured range ``zj[:, 0]``)."""
        R = self._noise_at(R, zj[:, 0])  # (2, 2), or (b, 2, 2) at the measured range
        m_new = self.sensor.inverse(pose, zj[:, None])[:, 0]
        Gx, Gz = (J[:, 0] for J in self.sensor.inverse_jacobians(pose, zj[:, None]))
        Smm = symmetrize(Gx @ pose_rows[:, :, :POSE_DIM] @ Gx.mT + Gz @ R @ Gz.mT)
        return m_new, Smm, Gx @ pose_rows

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
        m_new, Smm, cross = self._sighting(pose, pose_rows, zj, R)
        rows = torch.cat((cross[:, :, :i], Smm, cross[:, :, i + LANDMARK_DIM :]), dim=2)
        return m_new, rows

    def _initialise_rows(
        self, mean: Tensor, cov: Tensor, f_idx: Tensor, j_idx: Tensor, zj: Tensor, R: Tensor
    ) -> tuple[Tensor, Tensor]:
        """:meth:`_initialise` of slot ``j_idx[n]`` in filter ``f_idx[n]`` (``(n,)`` long each, distinct
        filters; ``zj (n, 2)``). Returns the new mean ``(B, d)``; ``cov (B, d, d)`` is written in place."""
        d = mean.shape[1]
        n = f_idx.shape[0]
        m_new, Smm, cross = self._sighting(mean[f_idx, :POSE_DIM], cov[f_idx, :POSE_DIM], zj, R)
        cols = POSE_DIM + LANDMARK_DIM * j_idx[:, None] + torch.arange(LANDMARK_DIM, device=mean.device)
        rows = cross.scatter(2, cols[:, None, :].expand(n, LANDMARK_DIM, LANDMARK_DIM), Smm)
        mean = mean.index_put((f_idx[:, None], cols), m_new)
        cov[f_idx[:, None], cols] = rows  # (n, 2, d): the slot's rows
        cov[f_idx[:, None, None], torch.arange(d, device=mean.device)[:, None], cols[:, None, :]] = rows.mT
        return mean, cov

    def step(
        self,
        belief: Belief,
        control: Control,
        z: Measurement,
        visible: Tensor,
        active: Tensor | None = None,
        *,
        overwrite: bool = False,
    ) -> tuple[Belief, UpdateInfo]:
        """One full filter step ``belief_{k-1|k-1} -> belief_{k|k}``: predict with ``u_k``, then update with
        ``z_k`` (see the time-index convention).

        Args:
            belief: prior belief, mean ``(B, d)``.
            control: ``(B, 2)`` commanded odometry ``u_k``.
            z: ``(B, L, 2)`` measurements taken after the motion; see :meth:`update`.
            visible: ``(B, L)`` bool, which slots were observed.
            active: optional ``(B,)`` bool; inactive filters are returned unchanged and update nothing
                (their ``visible`` slots are masked out).
            overwrite: the caller hands ``belief``'s tensors over, so they are updated in place instead of
                copied first.

        Returns:
            The posterior belief and the :class:`UpdateInfo` of the update.

        Where the compiled kernel applies (module docstring; the motion model's parameters must also be
        plain values: no autograd through them) both steps run in one pass over each filter's covariance
        (``ekf_update.cpp``, ``step``); otherwise this is ``predict`` followed by ``update``.
        """
        mean, cov, init = belief
        if self.update_mode == "sequential":
            R = self.sensor.unit_cov(mean)  # the constant R; the proportional one at 1 m
            ext = self._extension(mean, cov, control, z, R)
            motion = None if ext is None else compiled.motion_params(self.motion)
            if motion is not None and hasattr(ext, "step"):  # (an extension built before `step` existed)
                return compiled.step_compiled(
                    self, ext, belief, control, z, visible, active, R, motion, overwrite
                )
        belief = self.predict(belief, control, active, overwrite=overwrite)  # a fresh copy unless overwrite
        if active is not None:
            visible = visible & active[:, None]
        return self.update(belief, z, visible, overwrite=True)
