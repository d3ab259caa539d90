"""The generic in-memory SLAM log that every dataset adapter produces, and its validation.

A log is a sequence of ``T`` control steps. Step ``k`` (1-based, ``k = 1..T``) applies ``controls[k-1]``
and ends at ``step_times[k]``; step 0 is the initial pose at ``step_times[0]``. This is the time-index
convention of :mod:`torchslam.ekf` (``u_k`` moves the robot from ``t_{k-1}`` to ``t_k``, ``z_k`` is taken
at the pose reached after ``u_k``)::

    step:      0        1        2              T
    time:     t_0 ---- t_1 ---- t_2 -- ... --- t_T
    control:      u_1      u_2       ...   u_T         controls[k - 1] = u_k = (d_trans [m], d_theta [rad])
    truth:    p_0      p_1      p_2            p_T     true_poses[k]   (B-less (T + 1, 3))

A measurement ``i`` is the range-bearing reading ``(meas_range[i], meas_bearing[i])`` of landmark slot
``meas_landmark[i]`` taken at the end of step ``meas_step[i]`` (``0..T``; 0 = at the initial pose, before
any motion). Measurements are sorted by step; several readings at one step, also of one landmark, are
fused in the order given.

Landmark slot ``j`` (0-based) is the ``j``-th landmark of the filter state
``[x, y, theta, x_1, y_1, ...]``; ``landmark_ids[j]`` is its external name (e.g. the MRCLAM subject number),
and slots are ordered by ascending id.

Ground truth is optional. A NaN row of ``true_poses`` (``true_landmarks``) means "no truth for this step
(landmark)"; metrics are computed over the rows that have truth.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["LogFormatError", "SlamLog"]


class LogFormatError(ValueError):
    """A log that cannot be replayed; the message is one line naming the file and line (or key).

    Args:
        message: what is wrong, e.g. ``"expected 3 columns (time, v, w), got 2"``.
        path: the offending file (or a description of the in-memory source).
        line: 1-based line number in a text file.
        key: array name in an npz file (or field of a :class:`SlamLog`).
        index: element index within ``key``.

    Example:
        >>> str(LogFormatError("expected 4 columns, got 3", path="Robot1_Measurement.dat", line=12))
        'Robot1_Measurement.dat, line 12: expected 4 columns, got 3'
    """

    def __init__(
        self,
        message: str,
        *,
        path: str | None = None,
        line: int | None = None,
        key: str | None = None,
        index: int | None = None,
    ) -> None:
        self.reason = message
        self.path = None if path is None else str(path)
        self.line = line
        self.key = key
        self.index = index
        where = []
        if self.path is not None:
            where.append(self.path)
        if line is not None:
            where.append(f"line {line}")
        if key is not None:
            where.append(f"key '{key}'" + ("" if index is None else f" [{index}]"))
        text = " ".join(message.split())  # one line, whatever the message contained
        super().__init__(", ".join(where) + ": " + text if where else text)


def _as_array(name: str, value: Any, dtype: type, source: str) -> np.ndarray:
    try:
        arr = np.asarray(value)
    except Exception as exc:  # ragged input and the like
        raise LogFormatError(f"cannot be read as an array ({exc})", path=source, key=name) from None
    if dtype is np.int64:
        if arr.size and not np.issubdtype(arr.dtype, np.integer):
            if not np.issubdtype(arr.dtype, np.floating) or not np.all(np.isfinite(arr)):
                raise LogFormatError(f"expected integers, got dtype {arr.dtype}", path=source, key=name)
            bad = np.flatnonzero(arr.ravel() != np.round(arr.ravel()))
            if bad.size:
                raise LogFormatError(
                    f"expected integers, got {arr.ravel()[bad[0]]}", path=source, key=name, index=int(bad[0])
                )
        return arr.astype(np.int64)
    if arr.size and not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise LogFormatError(f"expected numbers, got dtype {arr.dtype}", path=source, key=name)
    return arr.astype(np.float64)


def _check_shape(name: str, arr: np.ndarray, shape: tuple[int | None, ...], source: str) -> None:
    ok = arr.ndim == len(shape) and all(s is None or s == t for s, t in zip(shape, arr.shape))
    if not ok:
        want = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise LogFormatError(f"expected shape {want}, got {arr.shape}", path=source, key=name)


def _check_finite(name: str, arr: np.ndarray, source: str, allow_nan_rows: bool = False) -> None:
    if arr.size == 0:
        return
    flat = arr.reshape(arr.shape[0], -1)  # one row per element (1-D) or per leading index
    bad_cell = ~np.isfinite(flat)
    if allow_nan_rows:
        nan_row = np.isnan(flat).all(axis=1)
        bad_cell &= ~nan_row[:, None]
    rows = np.flatnonzero(bad_cell.any(axis=1))
    if rows.size:
        what = "all-NaN rows or finite values" if allow_nan_rows else "finite values"
        got = flat[rows[0]].tolist()
        raise LogFormatError(f"expected {what}, got {got}", path=source, key=name, index=int(rows[0]))


@dataclass(frozen=True)
class SlamLog:
    """A recorded (or simulated) SLAM run with known data association; validated on construction.

    Attributes:
        initial_pose: ``(3,)`` pose at step 0 (x [m], y [m], theta [rad]).
        initial_cov: ``(3, 3)`` covariance of ``initial_pose`` (symmetric positive semi-definite).
        controls: ``(T, 2)`` odometry ``u_k = (d_trans [m], d_theta [rad])`` of steps ``1..T``.
        meas_step: ``(M,)`` int64, step ``0..T`` at whose end reading ``i`` was taken; non-decreasing.
        meas_landmark: ``(M,)`` int64, landmark slot ``0..L-1``.
        meas_range: ``(M,)`` range [m], finite and ``> 0``.
        meas_bearing: ``(M,)`` bearing [rad] in the robot frame (counter-clockwise from the heading).
        landmark_ids: ``(L,)`` int64 external landmark ids, strictly increasing (slot ``j`` is the
            ``j``-th smallest id).
        step_times: ``(T + 1,)`` [s] strictly increasing, or ``None``.
        true_poses: ``(T + 1, 3)`` true pose at the end of each step (NaN rows: unknown), or ``None``.
        true_landmarks: ``(L, 2)`` true landmark positions [m] (NaN rows: unknown), or ``None``.
        source: where the log came from (a path); used in error messages.
        info: adapter notes (e.g. counts of skipped readings), JSON-serialisable.

    Raises:
        LogFormatError: naming ``source`` and the offending field (and index) if anything is malformed.
    """

    initial_pose: np.ndarray
    initial_cov: np.ndarray
    controls: np.ndarray
    meas_step: np.ndarray
    meas_landmark: np.ndarray
    meas_range: np.ndarray
    meas_bearing: np.ndarray
    landmark_ids: np.ndarray
    step_times: np.ndarray | None = None
    true_poses: np.ndarray | None = None
    true_landmarks: np.ndarray | None = None
    source: str = "<memory>"
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        src = self.source
        fix = {}
        for name, dtype in (
            ("initial_pose", np.float64),
            ("initial_cov", np.float64),
            ("controls", np.float64),
            ("meas_step", np.int64),
            ("meas_landmark", np.int64),
            ("meas_range", np.float64),
            ("meas_bearing", np.float64),
            ("landmark_ids", np.int64),
            ("step_times", np.float64),
            ("true_poses", np.float64),
            ("true_landmarks", np.float64),
        ):
            value = getattr(self, name)
            if value is not None:
                fix[name] = _as_array(name, value, dtype, src)
        for name, arr in fix.items():
            object.__setattr__(self, name, arr)

        # 1. shapes
        _check_shape("initial_pose", self.initial_pose, (3,), src)
        _check_shape("initial_cov", self.initial_cov, (3, 3), src)
        _check_shape("controls", self.controls, (None, 2), src)
        T = self.controls.shape[0]
        _check_shape("meas_step", self.meas_step, (None,), src)
        M = self.meas_step.shape[0]
        for name in ("meas_landmark", "meas_range", "meas_bearing"):
            _check_shape(name, getattr(self, name), (M,), src)
        _check_shape("landmark_ids", self.landmark_ids, (None,), src)
        L = self.landmark_ids.shape[0]
        if self.step_times is not None:
            _check_shape("step_times", self.step_times, (T + 1,), src)
        if self.true_poses is not None:
            _check_shape("true_poses", self.true_poses, (T + 1, 3), src)
        if self.true_landmarks is not None:
            _check_shape("true_landmarks", self.true_landmarks, (L, 2), src)

        # 2. values
        for name in ("initial_pose", "initial_cov", "controls", "meas_range", "meas_bearing", "step_times"):
            if getattr(self, name) is not None:
                _check_finite(name, getattr(self, name), src)
        for name in ("true_poses", "true_landmarks"):
            if getattr(self, name) is not None:
                _check_finite(name, getattr(self, name), src, allow_nan_rows=True)
        cov = self.initial_cov
        if not np.allclose(cov, cov.T, rtol=1e-9, atol=1e-12):
            raise LogFormatError("expected a symmetric matrix", path=src, key="initial_cov")
        if np.linalg.eigvalsh(0.5 * (cov + cov.T)).min() < -1e-12 * max(1.0, np.abs(cov).max()):
            raise LogFormatError("expected a positive semi-definite matrix", path=src, key="initial_cov")
        bad = np.flatnonzero(np.diff(self.landmark_ids) <= 0)
        if bad.size:
            i = int(bad[0]) + 1
            raise LogFormatError(
                f"ids must be strictly increasing (slots ordered by id), got {self.landmark_ids[i]} "
                f"after {self.landmark_ids[i - 1]}",
                path=src,
                key="landmark_ids",
                index=i,
            )
        bad = np.flatnonzero((self.meas_step < 0) | (self.meas_step > T))
        if bad.size:
            raise LogFormatError(
                f"step {self.meas_step[bad[0]]} outside 0..{T} (the log has {T} control steps)",
                path=src,
                key="meas_step",
                index=int(bad[0]),
            )
        bad = np.flatnonzero(np.diff(self.meas_step) < 0)
        if bad.size:
            i = int(bad[0]) + 1
            raise LogFormatError(
                f"steps must be non-decreasing, got {self.meas_step[i]} after {self.meas_step[i - 1]}",
                path=src,
                key="meas_step",
                index=i,
            )
        bad = np.flatnonzero((self.meas_landmark < 0) | (self.meas_landmark >= L))
        if bad.size:
            raise LogFormatError(
                f"unknown landmark index {self.meas_landmark[bad[0]]} "
                f"(the log declares {L} landmarks, 0..{L - 1})",
                path=src,
                key="meas_landmark",
                index=int(bad[0]),
            )
        bad = np.flatnonzero(self.meas_range <= 0)
        if bad.size:
            raise LogFormatError(
                f"range must be > 0, got {self.meas_range[bad[0]]}",
                path=src,
                key="meas_range",
                index=int(bad[0]),
            )
        if self.step_times is not None:
            bad = np.flatnonzero(np.diff(self.step_times) <= 0)
            if bad.size:
                i = int(bad[0]) + 1
                raise LogFormatError(
                    f"times must be strictly increasing, got {self.step_times[i]} "
                    f"after {self.step_times[i - 1]}",
                    path=src,
                    key="step_times",
                    index=i,
                )

    # convenience ------------------------------------------------------------------------------------
    @property
    def num_steps(self) -> int:
        """``T``, the number of control steps."""
        return int(self.controls.shape[0])

    @property
    def num_landmarks(self) -> int:
        """``L``, the number of landmark slots."""
        return int(self.landmark_ids.shape[0])

    @property
    def num_measurements(self) -> int:
        """``M``, the number of range-bearing readings."""
        return int(self.meas_step.shape[0])

    @property
    def has_pose_truth(self) -> bool:
        return self.true_poses is not None and bool(np.isfinite(self.true_poses).all(axis=1).any())

    @property
    def has_landmark_truth(self) -> bool:
        return self.true_landmarks is not None and bool(np.isfinite(self.true_landmarks).all(axis=1).any())
