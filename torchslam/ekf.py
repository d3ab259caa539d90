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

Measurement noise ``R`` (:class:`~torchslam.sensor.RangeBearingSensor`, ``noise_model``): the constant
model's ``R`` is one ``(2, 2)`` matrix. The proportional model's range std is ``sigma_range * r``: the
update evaluates ``R`` at the *predicted* range ``r = |m_hat - x_hat|`` of each landmark (at the
linearisation point, as ``H`` is; ``dR/dx`` is not part of ``H``), the initialisation at the *measured*
range ``z_r`` (``Smm = Gx Sxx Gx^T + Gz R(z_r) Gz^T``).

Compiled backend (``backend="auto"`` or ``"cpp"``): the filter written as one C++ loop over filters
(:mod:`torchslam.csrc`, ``ekf_update.cpp``) that keeps a filter's covariance in cache while it works on
it. It is used only where it computes the same thing as the torch code: CPU, float32/float64, one dtype
and contiguous tensors, no autograd (``torch.is_grad_enabled()`` and an input requiring grad sends the
call to torch), ``joseph="expanded"``, ``update="sequential"`` (the other modes run torch throughout),
either noise model (the kernels scale ``R`` to each landmark's range).
The torch code stays the reference; the two agree to rounding (float64 to ~1e-12, tested). It assumes, as
every step of the filter guarantees, a symmetric covariance. Where it applies:

* :meth:`EKFSLAM.step` runs the prediction and the sequential update of each filter in one pass over its
  covariance (kernel ``step``), provided the motion model is a :class:`MotionModel` whose prediction
  methods are not overridden (eqs. 5-9 are hard-coded) and its four noise parameters can be read as
  plain numbers: scalars that do not require grad while autograd is on (otherwise ``step`` is
  ``predict`` followed by ``update``, each on its own rules below);
* :meth:`EKFSLAM.update` runs the sequential update (fusion and initialisation in slot order) as one loop
  (kernel ``sequential_update``);
* :meth:`EKFSLAM.predict` keeps its pose-block algebra in torch and runs the covariance writes
  (heading-row multiples into the x, y rows, mirrored pose columns, the new pose block) compiled
  (kernel ``predict_cov``).

Invariant error (``error="invariant"``)
---------------------------------------
The filter above is the standard EKF: its error is additive, ``e = mu - x``, and its Jacobians are
evaluated at the current estimate, which makes EKF-SLAM gain spurious information about the global
heading, which nothing observes (Huang, Mourikis & Roumeliotis, "Analysis and improvement of the
consistency of extended Kalman filter based SLAM", ICRA 2008): the filter becomes over-confident.
``error="invariant"`` keeps the covariance of the *right-invariant* error instead (Barrau & Bonnabel, "An
EKF-SLAM algorithm with consistency properties", arXiv:1510.06263, 2015): the state read as an element of
``SE_{1+L}(2)``, ``eta = chi_hat chi^{-1}``, whose linearisation ``xi`` is, with ``J = [[0, -1], [1, 0]]``
and every world-frame position ``p`` (the robot's and each landmark's)::

    xi_theta = e_theta,     xi_p = e_p - e_theta J p_hat,     i.e.  xi = T(mu) e

In ``xi`` the unobservable directions (a global translation or rotation) are constant, whatever the
estimate, so no linearisation point can make them observable. The prediction and the initialisation above
are already that filter written in ``e`` (``G``'s heading column is ``J (p_{k|k-1} - p_{k-1|k-1})``: the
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

Optional innovation gating: a measurement whose NIS ``nu^T S^-1 nu`` exceeds the chi-square(2) quantile
``-2 ln(1 - gate_prob)`` is rejected (reported in :class:`UpdateInfo`).

Joint update (``update="joint"``)
---------------------------------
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

import math
import warnings
from typing import NamedTuple

import torch
from torch import Tensor, nn

from . import csrc
from .geometry import wrap_angle
from .motion import MotionModel
from .sensor import RangeBearingSensor
from .types import LANDMARK_DIM, POSE_DIM, Belief, Control, Landmarks, Measurement, Pose, landmark_index

UPDATE_MODES = ("sequential", "joint")
ERRORS = ("additive", "invariant")
RETRACTIONS = ("additive", "exponential")  # how the invariant filter's mean takes a correction
BACKENDS = ("auto", "torch", "cpp")
_fallback_warned = False  # "auto" warns once per process when the compiled update cannot be built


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


def _block_diag(blocks: Tensor) -> Tensor:
    """``(b, m, r, s)`` blocks -> ``(b, m, r, m s)``: row block ``k`` holds ``blocks[:, k]`` in column block
    ``k`` and zeros elsewhere (reshape to ``(b, m r, m s)`` for the block-diagonal matrix)."""
    b, m, r, s = blocks.shape
    out = blocks.new_zeros(b, m, r, m, s)
    torch.diagonal(out, dim1=1, dim2=3).copy_(blocks.permute(0, 2, 3, 1))  # out[:, k, :, k] = blocks[:, k]
    return out.reshape(b, m, r, m * s)


def _new_info(mean: Tensor, init: Tensor) -> UpdateInfo:
    """Uninitialised :class:`UpdateInfo` tensors for ``B`` filters with ``L`` slots (``mean (B, d)``,
    ``init (B, L)``): the compiled kernels write every entry."""
    B, L = init.shape
    return UpdateInfo(
        mean.new_empty(B, L, 2), mean.new_empty(B, L), torch.empty_like(init), torch.empty_like(init),
        torch.empty_like(init),
    )  # fmt: skip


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
    ) -> None:
        super().__init__()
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
        self.motion = motion
        self.sensor = sensor
        self.joseph = joseph
        self.update_mode = update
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
            return self._update_joint(belief, z, visible, overwrite, positions)
        return self._update_sequential(belief, z, visible, overwrite, positions)

    def _transport(self, cov: Tensor, delta: Tensor, positions: Tensor | None) -> Tensor:
        """``error="invariant"``: ``M cov M^T`` for a correction ``delta (b, d)`` of the mean (module
        docstring), ``cov (b, d, d)``; ``cov`` itself for the additive error."""
        if self.error != "invariant":
            return cov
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

    def _exponential(
        self, mean: Tensor, delta: Tensor, init: Tensor | None, positions: Tensor | None
    ) -> Tensor:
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
        q = torch.cat(
            (mean[:, None, :2], mean[:, POSE_DIM:].reshape(b, -1, LANDMARK_DIM)), 1
        )  # (b, 1 + L, 2)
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

    def _update_sequential(
        self, belief: Belief, z: Measurement, visible: Tensor, overwrite: bool, positions: Tensor | None
    ) -> tuple[Belief, UpdateInfo]:
        """``update="sequential"``: one visible landmark at a time, in slot order (the reference)."""
        mean, cov, init = belief
        B, L = init.shape
        R = self.sensor.unit_cov(mean)  # the constant R; the proportional one at 1 m (scaled per landmark)
        ext = self._extension(mean, cov, z, R)
        if ext is not None:
            return self._update_compiled(ext, belief, z, visible, R, overwrite)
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

    def _extension(self, mean: Tensor, cov: Tensor, *others: Tensor, updates: bool = True):
        """The compiled module if this call can use it (module docstring), else ``None``. ``others``: the
        call's further tensors (same dtype; none may require grad); ``updates``: the call fuses readings
        (the prediction's covariance writes are the same for either error)."""
        if self.backend == "torch" or self.update_mode != "sequential" or self.joseph != "expanded":
            return None
        if updates and self.error != "additive":  # the compiled updates implement the additive error only
            return None
        if csrc.disabled():
            return None
        if mean.device.type != "cpu" or mean.dtype not in (torch.float32, torch.float64):
            return None
        if any(t.dtype != mean.dtype for t in (cov, *others)):
            return None
        if not (mean.is_contiguous() and cov.is_contiguous()):
            return None
        if torch.is_grad_enabled() and any(t.requires_grad for t in (mean, cov, *others)):
            return None
        global _fallback_warned
        ext = csrc.ekf_extension()
        if ext is None and self.backend == "auto" and not _fallback_warned:
            _fallback_warned = True  # once per process
            warnings.warn(
                f"torchslam: compiled EKF update unavailable, using torch ({csrc.ekf_extension_error()})",
                RuntimeWarning,
                stacklevel=4,
            )
        return ext

    def _update_compiled(
        self, ext, belief: Belief, z: Measurement, visible: Tensor, R: Tensor, overwrite: bool
    ) -> tuple[Belief, UpdateInfo]:
        """:meth:`_update_sequential` by the compiled loop: ``mean``, ``cov`` (copies unless ``overwrite``)
        and the new mask are written in place, the diagnostics into fresh tensors (the kernel writes every
        entry)."""
        mean, cov, init = belief
        if not overwrite:
            mean, cov = mean.clone(), cov.clone()
        new_init = init.clone()
        info = _new_info(mean, init)
        with torch.no_grad():  # in place on tensors that need no grad (checked by the caller)
            z, visible, prop = z.contiguous(), visible.contiguous(), self.sensor.proportional
            ext.sequential_update(mean, cov, new_init, z, visible, R, prop, self.gate_threshold, *info)
        return Belief(mean, cov, new_init), info

    def _update_joint(
        self, belief: Belief, z: Measurement, visible: Tensor, overwrite: bool, positions: Tensor | None
    ) -> tuple[Belief, UpdateInfo]:
        """``update="joint"``: one stacked update of every visible, initialised landmark (module docstring).

        Shapes: ``b`` filters fuse something, each at most ``m`` landmarks; ``c = 3 + 2m`` compact columns
        (the pose, then the fused landmarks' columns in slot order, padding last).
        """
        mean, cov, init = belief
        B, L = init.shape
        d = mean.shape[1]
        R = self.sensor.unit_cov(mean)  # the constant R; the proportional one at 1 m (scaled per landmark)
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
            zhat = self.sensor(pose, lm)
            Hx, Hm = self.sensor.jacobians(pose, lm)  # (b, m, 2, 3), (b, m, 2, 2)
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
            Rm = self._noise_at(R, zhat[..., 0])  # (2, 2) or, proportional, (b, m, 2, 2) at the predicted r
            Rb = torch.where(valid[..., None, None], Rm, eye2)  # (b, m, 2, 2): R, identity for padding
            Rblk = _block_diag(Rb).reshape(b, 2 * m, 2 * m)
            S = symmetrize(S + Rblk)
            nu = zj - zhat
            nu = torch.stack((nu[..., 0], wrap_angle(nu[..., 1])), dim=-1) * valid[..., None]  # (b, m, 2)
            # 4. marginal NIS of each landmark from its own 2x2 block of S; the gate drops landmarks
            Sk = torch.diagonal(S.reshape(b, m, 2, m, 2), dim1=1, dim2=3).permute(0, 3, 1, 2)
            nis_s = (nu[..., :, None] * inv2x2(Sk) * nu[..., None, :]).sum((-2, -1))  # (b, m)
            g_s = valid & (nis_s > self.gate_threshold)
            keep = valid & ~g_s
            if self.gate_prob is not None:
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
            if self.joseph == "expanded":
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
            if self.error == "invariant":  # the transport of the stacked correction
                if rows is None:
                    cov = self._transport(cov, dmean, positions)
                else:
                    cov.index_copy_(0, rows, self._transport(cov[rows], dmean, positions))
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
                mean, cov = self._initialise_rows(mean, cov, f_idx, j_idx, z[f_idx, j_idx], R)
        new_init = init | new
        mean = torch.cat((mean[:, :2], wrap_angle(mean[:, 2:3]), mean[:, POSE_DIM:]), dim=1)
        info = UpdateInfo(innovation, nis, updated, new, gated)
        return Belief(mean, cov, new_init), info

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
        delta = (K @ nu[..., None])[..., 0]
        if self.retraction == "additive":
            mean = mean + delta
        else:  # the transport takes what the mean moved by (module docstring)
            old, mean = mean, self._exponential(mean, delta, init, positions)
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
            motion = None if ext is None else self._motion_params()
            if motion is not None and hasattr(ext, "step"):  # (an extension built before `step` existed)
                return self._step_compiled(ext, belief, control, z, visible, active, R, motion, overwrite)
        belief = self.predict(belief, control, active, overwrite=overwrite)  # a fresh copy unless overwrite
        if active is not None:
            visible = visible & active[:, None]
        return self.update(belief, z, visible, overwrite=True)

    def _motion_params(self) -> tuple[float, float, float, float] | None:
        """``(sigma_trans, sigma_theta, floor_trans, floor_theta)`` of eqs. (5)-(6) as floats for the compiled
        step, or ``None`` where it must not take them: a motion model whose prediction is not
        :class:`MotionModel`'s (the kernel hard-codes eqs. 5-9), non-scalar parameters, or parameters that
        require grad while autograd is on (their gradients would be lost)."""
        m = self.motion
        if not isinstance(m, MotionModel) or any(
            getattr(type(m), f) is not getattr(MotionModel, f)
            for f in ("forward", "jacobians", "noise_std", "control_cov")
        ):
            return None
        params = (m.sigma_trans, m.sigma_theta, m.floor_trans, m.floor_theta)
        if any(p.numel() != 1 for p in params):
            return None
        if torch.is_grad_enabled() and any(p.requires_grad for p in params):
            return None
        return tuple(float(p) for p in params)  # type: ignore[return-value]

    def _step_compiled(
        self,
        ext,
        belief: Belief,
        control: Control,
        z: Measurement,
        visible: Tensor,
        active: Tensor | None,
        R: Tensor,
        motion: tuple[float, float, float, float],
        overwrite: bool,
    ) -> tuple[Belief, UpdateInfo]:
        """:meth:`step` by the compiled kernel: ``mean``, ``cov`` (copies unless ``overwrite``) and the new
        mask are written in place, the diagnostics into fresh tensors (the kernel writes every entry)."""
        mean, cov, init = belief
        if not overwrite:
            mean, cov = mean.clone(), cov.clone()
        new_init = init.clone()
        info = _new_info(mean, init)
        act = None if active is None else active.contiguous()
        with torch.no_grad():  # in place on tensors that need no grad (checked by the caller)
            ext.step(
                mean,
                cov,
                new_init,
                control.contiguous(),
                z.contiguous(),
                visible.contiguous(),
                act,
                R,
                self.sensor.proportional,
                *motion,
                self.gate_threshold,
                *info,
            )
        return Belief(mean, cov, new_init), info


def landmark_errors(belief: Belief, landmarks: Landmarks) -> Tensor:
    """``(B, L)`` squared position error of each initialised landmark estimate (zero if not initialised)."""
    err = (belief.landmarks - landmarks).square().sum(-1)
    return torch.where(belief.initialized, err, torch.zeros_like(err))
