"""Replay of a recorded log through EKF-SLAM with known data association.

The numerical core of ``train/replay.py`` (its metrics: :mod:`torchslam.replay.metrics`): it takes a
validated :class:`~torchslam.datasets.SlamLog` and an :class:`~torchslam.ekf.EKFSLAM` and returns tensors;
it reads no files, plots nothing and knows nothing of Hydra.

Step ``k = 0..T`` of the replay (the convention of :mod:`torchslam.ekf` and :mod:`torchslam.datasets.log`):

1. ``k > 0``: ``predict`` with ``u_k = controls[k - 1]``.
2. ``update`` with the readings taken at the end of step ``k``, in rounds: round ``r`` fuses the ``r``-th
   reading of every landmark seen at this step (at most one per landmark and round, landmarks in slot
   order), so several readings of one landmark at one step are processed in turn. A landmark's first
   reading initialises it (inverse sensor model) and is not fused as well.
3. Record the posterior pose mean and covariance.

Dead reckoning integrates the same controls through the noise-free motion model from the same initial
pose: ``p_k = g(p_{k-1}, u_k)``.

Two options of the replay, both off by default (searched with the noise values by leave-one-log-out,
``docs/replay.md``):

* ``heading_bias``: a heading-rate bias ``b`` [rad/s] (a gyro-like drift the odometry does not show) as
  one more state, a random walk, estimated by the filter. The state is ``[x, y, theta, m_1, ..., m_L, b, 0]``:
  the bias sits in an extra landmark slot that is marked initialised and never observed (its second entry
  stays zero with zero variance), so :class:`~torchslam.ekf.EKFSLAM` updates it through the
  cross-covariances and nothing in the filter changes. After each ``predict`` with ``u_k`` over
  ``dt_k = t_k - t_{k-1}``::

      theta' = theta + dt_k b,   b' = b + N(0, walk^2 dt_k)
      Sigma' = A Sigma A^T + walk^2 dt_k e_b e_b^T,   A = I + dt_k e_theta e_b^T

  exact, since the translate-then-rotate model's ``x, y`` do not depend on the new heading. The prior is
  ``b ~ N(0, initial_std^2)``, uncorrelated with everything. With ``turn_scale_std``, the slot's second
  entry is a second odometry parameter estimated online, the relative error ``e`` of the logged turn:
  ``theta' = theta + dt_k b + d_theta_k e``, ``e' = e + N(0, turn_scale_walk^2 dt_k)``, so
  ``A = I + e_theta (dt_k e_b + d_theta_k e_e)^T`` (exact likewise; ``d_theta_k`` the control's turn).
* ``init_noise_scale`` ``s``: a landmark's first reading is taken with its noise std times ``s`` when it
  initialises the landmark (``Smm = Gx Sxx Gx^T + s^2 Gz R Gz^T``), so the filter trusts a one-reading
  landmark less; later readings are fused with the plain ``R``. With ``s != 1`` each round initialises
  its new landmarks first, then fuses the others (``s = 1``: one update per round, in slot order).

:func:`replay_batch` takes either option per filter (a :class:`HeadingBias` or ``None`` each, a scale each),
so that a batch of candidates can differ in them (:mod:`torchslam.replay.tuning`).

Losing lock, and the recovery rule (``recovery``, a :class:`Recovery`; off by default). A filter whose
pose has drifted away while its covariance stayed small rejects every reading at the gate, and the gate
keeps it lost: nothing can pull it back. The replay declares **lost lock** when ``gated_run`` readings of
initialised landmarks in a row are gated with none fused between them (a round that fuses any reading
resets the count), and then **inflates the pose covariance**::

    Sxx' = Sxx + diag(position_std^2, position_std^2, heading_std^2)

(a positive semi-definite addition to the pose block: the joint covariance stays positive semi-definite,
the cross-covariances and the map are kept), after the round that completed the run. The count restarts,
so while readings keep failing the gate the inflation is applied again every ``gated_run`` gated
readings, until readings pass the gate again and pull the pose back (re-acquisition through the map the
filter kept). Every trigger is counted (:attr:`ReplayResult.recoveries`). Without the rule, lost lock is
still **detected** (``lost_lock_run`` gated readings in a row, 10 by default) and counted
(:attr:`ReplayResult.lost_lock`), the estimate left as it is. It needs the gate; without one
nothing is ever rejected and nothing triggers. A filter without the bias in
a batch where others have it carries the slot with zero prior and zero walk: its bias stays exactly 0 with
zero variance and zero cross-covariances, and its heading is left as it is where ``b = 0`` (not wrapped
again), so it computes what the replay without the option computes (``tests/test_replay_tuning.py``: to the
last bit). A batch's scales are either all 1 or none (the two orders of the update above differ).

Example:
    >>> import numpy as np
    >>> from torchslam import EKFSLAM, MotionModel, RangeBearingSensor
    >>> from torchslam.datasets import SlamLog
    >>> log = SlamLog(initial_pose=np.zeros(3), initial_cov=1e-4 * np.eye(3), controls=np.full((2, 2), 0.1),
    ...               meas_step=np.array([1, 2]), meas_landmark=np.array([0, 0]),
    ...               meas_range=np.array([2.0, 1.9]), meas_bearing=np.array([0.5, 0.4]),
    ...               landmark_ids=np.array([7]))
    >>> result = replay(log, EKFSLAM(MotionModel(), RangeBearingSensor()))
    >>> tuple(result.poses.shape), result.status.tolist()
    ((3, 3), [1, 0])
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from ..datasets.log import SlamLog
from ..ekf import EKFSLAM, initial_belief
from ..geometry import wrap_angle
from ..types import LANDMARK_DIM, POSE_DIM, Belief

__all__ = [
    "FUSED",
    "GATED",
    "INITIALIZED",
    "LOST_LOCK_RUN",
    "HeadingBias",
    "Recovery",
    "ReplayResult",
    "replay",
    "replay_batch",
]

# per-reading status codes of ReplayResult.status
FUSED = 0  # fused into an initialised landmark
INITIALIZED = 1  # initialised the landmark (first sighting)
GATED = 2  # rejected by the chi-square innovation gate
LOST_LOCK_RUN = 10  # gated readings in a row, none fused between, that count as lost lock (detection)


@dataclass(frozen=True)
class HeadingBias:
    """A heading-rate bias state of the replay (module docstring, ``heading_bias``).

    Attributes:
        initial_std: prior std of the bias [rad/s], > 0.
        walk: random-walk std of the bias [rad/s per sqrt(s)], >= 0 (0: a constant bias).
        turn_scale_std: with a value, a second odometry state: the relative error ``e`` of the turn the
            odometry reports (``theta += e d_theta``), prior ``N(0, turn_scale_std^2)``; ``None``: off.
        turn_scale_walk: its random-walk std [1 per sqrt(s)], >= 0.
    """

    initial_std: float
    walk: float = 0.0
    turn_scale_std: float | None = None
    turn_scale_walk: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.initial_std) and self.initial_std > 0):
            raise ValueError(
                f"heading_bias.initial_std: must be finite and > 0 [rad/s], got {self.initial_std}"
            )
        if not (math.isfinite(self.walk) and self.walk >= 0):
            raise ValueError(f"heading_bias.walk: must be finite and >= 0 [rad/s/sqrt(s)], got {self.walk}")
        ts = self.turn_scale_std
        if ts is not None and not (math.isfinite(ts) and ts > 0):
            raise ValueError(f"heading_bias.turn_scale_std: must be finite and > 0 or null, got {ts}")
        if not (math.isfinite(self.turn_scale_walk) and self.turn_scale_walk >= 0):
            raise ValueError(
                f"heading_bias.turn_scale_walk: must be finite and >= 0 [1/sqrt(s)], got {self.turn_scale_walk}"
            )


@dataclass(frozen=True)
class Recovery:
    """The lost-lock rule of the replay (module docstring, "Losing lock").

    Attributes:
        gated_run: gated readings of initialised landmarks in a row, none fused between, that declare lost
            lock; an integer >= 1.
        position_std: std added to the pose's x and y per trigger [m], >= 0.
        heading_std: std added to the heading per trigger [rad], >= 0 (not both zero).
    """

    gated_run: int = 10
    position_std: float = 0.5
    heading_std: float = 0.2

    def __post_init__(self) -> None:
        g = self.gated_run
        if isinstance(g, bool) or not isinstance(g, (int, np.integer)) or g < 1:
            raise ValueError(f"recovery.gated_run: must be an integer >= 1 (readings), got {g!r}")
        for name in ("position_std", "heading_std"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"recovery.{name}: must be finite and >= 0, got {v!r}")
        if self.position_std == 0 and self.heading_std == 0:
            raise ValueError("recovery.position_std: position_std and heading_std cannot both be 0, got 0")


@dataclass(frozen=True)
class ReplayResult:
    """Output of :func:`replay` (``T`` steps, ``M`` readings, ``L`` landmarks; B-less, one robot).

    Attributes:
        poses: ``(T + 1, 3)`` posterior pose mean after each step (x [m], y [m], theta [rad]).
        pose_covs: ``(T + 1, 3, 3)`` posterior pose covariance ``Sxx`` after each step.
        dead_reckoning: ``(T + 1, 3)`` the controls integrated without measurements.
        final: the final :class:`Belief` (``B = 1``), state ``[x, y, theta, x_1, y_1, ...]`` with landmark
            slots in the order of ``SlamLog.landmark_ids``.
        nis: ``(M,)`` normalised innovation squared of each reading (NaN where it initialised a landmark).
        status: ``(M,)`` int64, :data:`FUSED`, :data:`INITIALIZED` or :data:`GATED`.
        landmark_ids: ``(L,)`` the log's landmark ids.
        heading_bias: with the ``heading_bias`` option, ``(T + 1, 2)`` the posterior bias mean and std
            [rad/s] after each step (``final`` holds the landmarks only); ``None`` without it.
        turn_scale: with ``heading_bias.turn_scale_std``, ``(T + 1, 2)`` the turn-scale error's posterior
            mean and std after each step; ``None`` without it.
        recoveries: ``(T + 1,)`` int64, the lost-lock triggers of the ``recovery`` rule at each step (all
            zero without it).
        lost_lock: ``(T + 1,)`` int64, the lost-lock detections at each step, with or without the rule
            (``lost_lock_run`` gated readings in a row; with the rule, its ``gated_run``).
    """

    poses: Tensor
    pose_covs: Tensor
    dead_reckoning: Tensor
    final: Belief
    nis: Tensor
    status: Tensor
    landmark_ids: np.ndarray
    heading_bias: Tensor | None = None
    recoveries: Tensor | None = None
    turn_scale: Tensor | None = None
    lost_lock: Tensor | None = None

    @property
    def pose_cov_trace(self) -> Tensor:
        """``(T + 1,)`` trace of the posterior pose covariance (the paper's pose uncertainty)."""
        return self.pose_covs.diagonal(dim1=-2, dim2=-1).sum(-1)


def _update_rounds(log: SlamLog, dtype: torch.dtype, device: torch.device | None) -> dict[int, list]:
    """Per step, the update rounds ``(z (1, L, 2), visible (1, L), reading index (L,) or -1)``."""
    L = log.num_landmarks
    rounds: dict[int, list] = {}
    bounds = np.flatnonzero(np.diff(log.meas_step)) + 1
    for group in np.split(np.arange(log.num_measurements), bounds):
        if group.size == 0:
            continue
        k = int(log.meas_step[group[0]])
        slots = log.meas_landmark[group]
        # occurrence number of each reading among the readings of its landmark at this step
        occurrence = np.zeros(group.size, dtype=np.int64)
        counts: dict[int, int] = {}
        for n, j in enumerate(slots.tolist()):
            occurrence[n] = counts.get(j, 0)
            counts[j] = occurrence[n] + 1
        for r in range(int(occurrence.max()) + 1):
            sel = group[occurrence == r]
            z = np.zeros((1, L, 2))
            which = np.full(L, -1, dtype=np.int64)
            z[0, log.meas_landmark[sel], 0] = log.meas_range[sel]
            z[0, log.meas_landmark[sel], 1] = log.meas_bearing[sel]
            which[log.meas_landmark[sel]] = sel
            visible = torch.from_numpy(which >= 0)[None].to(device)
            rounds.setdefault(k, []).append((torch.as_tensor(z, dtype=dtype, device=device), visible, which))
    return rounds


def replay(
    log: SlamLog,
    ekf: EKFSLAM,
    *,
    heading_bias: HeadingBias | None = None,
    init_noise_scale: float = 1.0,
    recovery: Recovery | None = None,
    lost_lock_run: int | None = LOST_LOCK_RUN,
    dtype: torch.dtype = torch.float64,
    device: torch.device | str | None = None,
) -> ReplayResult:
    """Run ``ekf`` over ``log`` (see the module docstring for the order of operations).

    Args:
        log: a validated log.
        ekf: the filter (its motion and sensor noise are the replay's noise model; gating is its option).
        heading_bias: optional heading-rate bias state (module docstring; needs ``log.step_times``).
        init_noise_scale: factor on the reading noise std of a landmark's initialising reading (> 0).
        recovery: optional lost-lock rule (module docstring; needs the filter's gate).
        lost_lock_run: gated readings in a row that count as lost lock without the rule (``None``: no
            detection); the detections are in :attr:`ReplayResult.lost_lock` either way.
        dtype: computation dtype (float64 recommended for long logs).
        device: computation device.

    Returns:
        :class:`ReplayResult`.
    """
    return replay_batch(
        log,
        ekf,
        1,
        heading_bias=heading_bias,
        init_noise_scale=init_noise_scale,
        recovery=recovery,
        lost_lock_run=lost_lock_run,
        dtype=dtype,
        device=device,
    )[0]


def _init_filter(ekf: EKFSLAM, scale: float | Tensor) -> EKFSLAM:
    """``ekf`` with its sensor's noise std times ``scale`` (the filter that initialises landmarks); a
    ``(B,)`` ``scale`` needs a sensor with one noise value per filter (``(B,)`` buffers)."""
    s = ekf.sensor
    if isinstance(scale, Tensor) and s.sigma_range.ndim != 1:
        raise ValueError(
            "init_noise_scale: one value per filter needs a sensor with (B,) noise values "
            f"(torchslam.replay.tuning.BatchRangeBearingSensor), got sigma_range of shape "
            f"{tuple(s.sigma_range.shape)}"
        )
    sensor = type(s)(
        sigma_range=s.sigma_range * scale,
        sigma_bearing=s.sigma_bearing * scale,
        max_range=s.max_range,
        fov=s.fov,
        min_range=s.min_range,
        noise_model=s.noise_model,
    )
    init = EKFSLAM(
        ekf.motion,
        sensor,
        joseph=ekf.joseph,
        update=ekf.update_mode,
        backend=ekf.backend,
        error=ekf.error,
        retraction=ekf.retraction,
        update_iterations=ekf.update_iterations,
    )
    init.gate_prob, init.gate_threshold = ekf.gate_prob, ekf.gate_threshold
    return init


def _bias_predict(
    belief: Belief,
    i: int,
    dt: float,
    walk: float | Tensor,
    d_theta: Tensor | None = None,
    turn_walk: float | Tensor = 0.0,
) -> Belief:
    """The heading-bias part of the prediction (module docstring): ``theta += dt b`` with ``b`` at state
    index ``i`` (the heading untouched where ``b = 0``), ``Sigma = A Sigma A^T + walk^2 dt e_b e_b^T``,
    ``A = I + dt e_theta e_b^T``; ``walk`` a float or ``(B,)``, one per filter. With ``d_theta (B,)`` (the
    controls' turns), also the turn-scale error ``e`` at index ``i + 1``: ``theta += d_theta e``,
    ``A = I + e_theta (dt e_b + d_theta e_e)^T``, ``turn_walk^2 dt`` added to its variance."""
    mean, cov, init = belief
    mean, cov = mean.clone(), cov.clone()
    b = mean[:, i]
    if d_theta is None:
        mean[:, 2] = torch.where(b == 0, mean[:, 2], wrap_angle(mean[:, 2] + dt * b))
        r = dt * cov[:, i]  # (B, d): A adds dt * (row i) to row 2, and the same to column 2
        cov[:, 2, :] += r
        cov[:, :, 2] += r
        cov[:, 2, 2] += dt * r[:, i]
    else:
        e = mean[:, i + 1]
        step = dt * b + d_theta * e
        mean[:, 2] = torch.where(step == 0, mean[:, 2], wrap_angle(mean[:, 2] + step))
        r = dt * cov[:, i] + d_theta[:, None] * cov[:, i + 1]  # (B, d) Sigma a, a = dt e_b + d_theta e_e
        cov[:, 2, :] += r
        cov[:, :, 2] += r
        cov[:, 2, 2] += dt * r[:, i] + d_theta * r[:, i + 1]
        cov[:, i + 1, i + 1] += turn_walk**2 * dt
    cov[:, i, i] += walk**2 * dt
    return Belief(mean, cov, init)


def replay_batch(
    log: SlamLog,
    ekf: EKFSLAM,
    batch_size: int,
    *,
    control_scale: Tensor | None = None,
    controls: Tensor | np.ndarray | None = None,
    heading_bias: HeadingBias | Sequence[HeadingBias | None] | None = None,
    init_noise_scale: float | Sequence[float] = 1.0,
    recovery: Recovery | Sequence[Recovery | None] | None = None,
    range_correction: Tensor | None = None,
    lost_lock_run: int | None = LOST_LOCK_RUN,
    dtype: torch.dtype = torch.float64,
    device: torch.device | str | None = None,
) -> list[ReplayResult]:
    """Run ``batch_size`` filters over the same ``log`` at once, one :class:`ReplayResult` each.

    The filters differ only where ``ekf``'s models do: a motion model or sensor whose noise parameters
    have one value per filter (``(B,)``, e.g. :class:`torchslam.replay.tuning.BatchMotionModel`), a
    per-filter gate threshold, ``control_scale``, or the two options given per filter. Every filter sees
    the same readings at the same steps, so filter ``b`` computes what :func:`replay` computes with filter
    ``b``'s values.

    Args:
        log: a validated log.
        ekf: the filter, batched as above (or plain: ``batch_size`` identical copies).
        batch_size: ``B``.
        control_scale: optional ``(B, 2)`` factors on the controls ``(d_trans, d_theta)`` of each filter
            (dead reckoning too): an odometry calibration.
        controls: optional ``(B, T, 2)`` controls of each filter in place of ``log.controls`` (dead
            reckoning too): e.g. the same log converted with several execution models that share its
            step times (:mod:`torchslam.replay.nested`).
        heading_bias: optional heading-rate bias state (module docstring): one for every filter, or a
            sequence of ``B``, one :class:`HeadingBias` or ``None`` (no bias) per filter.
        init_noise_scale: factor on the noise std of a landmark's initialising reading (module
            docstring): one for every filter, or ``B`` values (all 1 or none 1; different values need a
            sensor with ``(B,)`` noise values).
        recovery: optional lost-lock rule (module docstring): one for every filter, or ``B``, one
            :class:`Recovery` or ``None`` (off) per filter.
        range_correction: optional ``(B, 3)`` ``(a, b, beta_max)`` per filter: filter ``b`` reads each
            range divided by ``1 + a + b min(|beta|, beta_max)^2`` (the camera's range distortion of
            :func:`torchslam.datasets.mrclam.corrected_ranges`, applied per filter; ``(0, 0, 1)``: the
            logged ranges).
        lost_lock_run: the lost-lock detection of the filters without the rule (see :func:`replay`).
        dtype: computation dtype; device: computation device.

    Returns:
        ``B`` results, filter ``b``'s at index ``b``.
    """
    device = torch.device(device) if device is not None else None
    T, L, M = log.num_steps, log.num_landmarks, log.num_measurements
    B = int(batch_size)
    kw = {"dtype": dtype, "device": device}
    scales = [init_noise_scale] * B if isinstance(init_noise_scale, (int, float)) else list(init_noise_scale)
    hbs = (
        [heading_bias] * B
        if heading_bias is None or isinstance(heading_bias, HeadingBias)
        else list(heading_bias)
    )
    recs = [recovery] * B if recovery is None or isinstance(recovery, Recovery) else list(recovery)
    for name, per in (("init_noise_scale", scales), ("heading_bias", hbs), ("recovery", recs)):
        if len(per) != B:
            raise ValueError(f"{name}: one value or one per filter ({B}), got {len(per)}")
    for s in scales:
        if not (math.isfinite(s) and s > 0):
            raise ValueError(f"init_noise_scale: must be finite and > 0, got {s}")
    if len({s == 1.0 for s in scales}) > 1:
        raise ValueError("init_noise_scale: a batch's scales must be all 1 or none 1 (two update orders)")
    heading_bias = None if all(h is None for h in hbs) else hbs
    if heading_bias is not None and log.step_times is None:
        raise ValueError("heading_bias: the log has no step_times (the bias is per second)")
    if any(r is not None for r in recs) and not torch.isfinite(torch.as_tensor(ekf.gate_threshold)).any():
        raise ValueError("recovery: the lost-lock rule needs the innovation gate (gate_prob), got no gate")
    if controls is None:
        controls = torch.as_tensor(log.controls, **kw)[:, None].expand(T, B, 2)  # (T, B, 2)
    else:
        controls = torch.as_tensor(controls, **kw)
        if controls.shape != (B, T, 2):
            raise ValueError(f"controls: expected ({B}, {T}, 2) (B, T, 2), got {tuple(controls.shape)}")
        controls = controls.transpose(0, 1)  # (T, B, 2)
    scale = None if control_scale is None else torch.as_tensor(control_scale, **kw).expand(B, 2)
    pose0 = torch.as_tensor(log.initial_pose, **kw)[None].expand(B, POSE_DIM).contiguous()
    aug = heading_bias is not None  # the bias in slot L (state index ib), marked initialised, never seen
    belief = initial_belief(pose0, torch.as_tensor(log.initial_cov, **kw), L + int(aug))
    rounds = _update_rounds(log, dtype, device)
    ib = POSE_DIM + LANDMARK_DIM * L
    if aug:
        mean, cov, init = belief
        init = init.clone()
        init[:, L] = True
        cov = cov.clone()
        # filters without the bias: zero prior and zero walk (their bias stays 0, uncorrelated)
        bias_std = torch.tensor([0.0 if h is None else h.initial_std for h in hbs], **kw)
        bias_walk = torch.tensor([0.0 if h is None else h.walk for h in hbs], **kw)
        cov[:, ib, ib] = bias_std**2
        turn = any(h is not None and h.turn_scale_std is not None for h in hbs)
        if turn:  # the turn-scale error in the slot's second entry
            ts = [0.0 if h is None or h.turn_scale_std is None else h.turn_scale_std for h in hbs]
            cov[:, ib + 1, ib + 1] = torch.tensor(ts, **kw) ** 2
            turn_walk = torch.tensor([0.0 if h is None else h.turn_scale_walk for h in hbs], **kw)
        belief = Belief(mean, cov, init)
        step_dt = np.diff(log.step_times).tolist()
        pad_z = torch.zeros(1, 1, 2, **kw)
        pad_v = torch.zeros(1, 1, dtype=torch.bool, device=device)
        rounds = {
            k: [(torch.cat((z, pad_z), 1), torch.cat((v, pad_v), 1), which) for z, v, which in rs]
            for k, rs in rounds.items()
        }
        biases = [torch.stack((belief.mean[:, ib], belief.cov[:, ib, ib].sqrt()), -1)]
        turns = [torch.stack((belief.mean[:, ib + 1], belief.cov[:, ib + 1, ib + 1].sqrt()), -1)]
    if scales[0] == 1.0:
        init_ekf = None
    elif len(set(scales)) == 1:
        init_ekf = _init_filter(ekf, float(scales[0]))
    else:
        init_ekf = _init_filter(ekf, torch.tensor(scales, dtype=torch.float64))
    Ls = L + int(aug)  # slots the filter carries
    # the bias slot is not a position: the invariant error's transport leaves it alone (torchslam.ekf)
    positions = torch.arange(Ls, device=device) < L if aug else None
    nis = torch.full((M, B), math.nan, **kw)
    status = torch.full((M, B), -1, dtype=torch.int64, device=device)
    detect = lost_lock_run is not None or any(r is not None for r in recs)
    rec_on = any(r is not None for r in recs)
    if detect:  # per filter: the run of gated readings that declares lost lock (inf: never)
        off = math.inf if lost_lock_run is None else float(lost_lock_run)
        rec_run = torch.tensor([off if r is None else float(r.gated_run) for r in recs], **kw)
        rec_mask = torch.tensor([r is not None for r in recs], device=device)
        run = torch.zeros(B, **kw)
    if rec_on:  # per filter: the pose variance the recovery adds
        rec_add = torch.diag_embed(
            torch.tensor(
                [[0.0] * 3 if r is None else [r.position_std**2] * 2 + [r.heading_std**2] for r in recs],
                **kw,
            )
        )  # (B, 3, 3)
    triggers = torch.zeros(T + 1, B, dtype=torch.int64, device=device)
    lost = torch.zeros(T + 1, B, dtype=torch.int64, device=device)
    if range_correction is not None:
        rc = torch.as_tensor(range_correction, **kw).reshape(B, 3)
        rc_a, rc_b, rc_max = (rc[:, j, None] for j in range(3))  # (B, 1) each
    poses, covs, dead = [], [], [pose0]
    for k in range(T + 1):
        # 1. predict with u_k
        if k > 0:
            u = controls[k - 1]
            if scale is not None:
                u = u * scale
            belief = ekf.predict(belief, u)
            if aug and turn:
                belief = _bias_predict(belief, ib, step_dt[k - 1], bias_walk, u[:, 1], turn_walk)
            elif aug:
                belief = _bias_predict(belief, ib, step_dt[k - 1], bias_walk)
            dead.append(ekf.motion(dead[-1], u))
        # 2. update with the readings taken at the end of step k, one reading per landmark and round
        for z, visible, which in rounds.get(k, ()):
            z, visible = z.expand(B, Ls, 2), visible.expand(B, Ls)
            if range_correction is not None:  # each filter's range distortion divided out
                beta = torch.minimum(z[..., 1].abs(), rc_max)
                z = torch.stack((z[..., 0] / (1.0 + rc_a + rc_b * beta**2), z[..., 1]), -1)
            if init_ekf is None:
                belief, info = ekf.update(belief, z, visible, positions=positions)
                initialized, gated = info.initialized, info.gated
            else:  # new landmarks first (inflated noise), then the others
                new = visible & ~belief.initialized
                belief, first = init_ekf.update(belief, z, new, positions=positions)
                belief, info = ekf.update(belief, z, visible & ~new, positions=positions)
                initialized, gated = first.initialized, info.gated
            slots = np.flatnonzero(which >= 0)
            idx = torch.as_tensor(which[slots], device=device)
            sl = torch.as_tensor(slots, device=device)
            code = torch.where(
                initialized[:, sl], INITIALIZED, torch.where(gated[:, sl], GATED, FUSED)
            ).mT  # (readings, B)
            status[idx] = code
            nis[idx] = torch.where(code == INITIALIZED, math.nan, info.nis[:, sl].mT)
            if detect:  # lost lock: a run of gated readings, none fused between
                fused_any = (code == FUSED).any(0)
                run = torch.where(fused_any, 0.0, run + (code == GATED).sum(0))
                fire = run >= rec_run
                if bool(fire.any()):
                    lost[k] += fire
                    run = torch.where(fire, 0.0, run)
                    fire = fire & rec_mask
                    if bool(fire.any()):  # the recovery rule, where a filter has it
                        mean, cov, init = belief
                        cov = cov.clone()
                        cov[:, :POSE_DIM, :POSE_DIM] += fire[:, None, None] * rec_add
                        belief = Belief(mean, cov, init)
                        triggers[k] += fire
        # 3. record the posterior pose
        # (copies: a view would keep each step's whole (B, d, d) covariance alive)
        poses.append(belief.mean[:, :POSE_DIM].clone())
        covs.append(belief.cov[:, :POSE_DIM, :POSE_DIM].clone())
        if aug and k > 0:
            biases.append(torch.stack((belief.mean[:, ib], belief.cov[:, ib, ib].sqrt()), -1))
            turns.append(torch.stack((belief.mean[:, ib + 1], belief.cov[:, ib + 1, ib + 1].sqrt()), -1))
    # gated readings carry NIS zero in UpdateInfo; report theirs as NaN too (it was not fused)
    nis = torch.where(status == GATED, math.nan, nis)
    poses_t, covs_t, dead_t = torch.stack(poses, 1), torch.stack(covs, 1), torch.stack(dead, 1)
    bias_t = torch.stack(biases, 1) if aug else None
    turn_t = torch.stack(turns, 1) if aug and turn else None
    mean, cov, init = belief
    if aug:  # the landmarks only, as without the option
        mean, cov, init = mean[:, :ib], cov[:, :ib, :ib], init[:, :L]
    return [
        ReplayResult(
            poses=poses_t[b],
            pose_covs=covs_t[b],
            dead_reckoning=dead_t[b],
            final=Belief(mean[b : b + 1], cov[b : b + 1], init[b : b + 1]),
            nis=nis[:, b],
            status=status[:, b],
            landmark_ids=log.landmark_ids.copy(),
            heading_bias=None if bias_t is None or hbs[b] is None else bias_t[b],
            recoveries=triggers[:, b],
            lost_lock=lost[:, b],
            turn_scale=None
            if turn_t is None or hbs[b] is None or hbs[b].turn_scale_std is None
            else turn_t[b],
        )
        for b in range(B)
    ]
