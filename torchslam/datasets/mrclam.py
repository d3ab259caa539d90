"""Parser of the UTIAS Multi-Robot Cooperative Localization and Mapping dataset (MRCLAM) -> :class:`SlamLog`.

Leung, Halpern, Barfoot, Liu, "The UTIAS multi-robot cooperative localization and mapping dataset",
IJRR 30(8), 2011. A dataset directory holds, for robots ``Robot1``..``Robot5``::

    Barcodes.dat               subject, barcode                      (subjects 1-5 robots, 6-20 landmarks)
    Landmark_Groundtruth.dat   subject, x [m], y [m], x std [m], y std [m]
    RobotN_Odometry.dat        time [s], forward velocity [m/s], angular velocity [rad/s]   (~100 Hz)
    RobotN_Measurement.dat     time [s], barcode, range [m], bearing [rad]
    RobotN_Groundtruth.dat     time [s], x [m], y [m], orientation [rad]                   (Vicon)

Lines starting with ``#`` and blank lines are comments. (The measurement file's header says "Subject #"
but the column holds barcodes; ``Barcodes.dat`` maps them to subjects.)

Conversion to control steps
---------------------------
The replay window is ``[t_0, t_end]`` with ``t_0`` the later of the first odometry and the first
ground-truth time (the filter starts at the true pose) and ``t_end`` the earlier of the last odometry and
the last ground-truth time (``clip_to_groundtruth=True``) or the last odometry time. Step boundaries are
``t_0``, ``t_end`` and every distinct measurement time in between; a gap longer than ``max_period`` is
split evenly so that no control period exceeds it. Each odometry sample is held until the next one
(zero-order hold), so per period::

    d_trans = integral of v dt,    d_theta = integral of omega dt

computed exactly from the cumulative integrals, after mapping the logged (commanded) velocities to
the executed ones (:func:`executed_velocities`: ``odometry_scale``, ``odometry_turn_slowdown``,
``odometry_drift``) and shifting their times by ``odometry_delay``. With
periods of ``max_period = 0.1 s`` the translate-then-rotate model of :mod:`torchslam.motion` lags the
arc's heading by at most ``omega * dt / 2 <= 0.02 rad`` within a period; this is not cumulative.

Each reading's range is divided by the camera's range distortion (:func:`corrected_ranges`:
``range_offset``, ``range_bearing_sq``, ``range_max_bearing``; none by default).

Rows with equal timestamps
--------------------------
MRCLAM logs, as recorded, repeat timestamps: most measurement files hold several readings per time stamp,
and the odometry of most robots (all but Robot1 in datasets 6 and 7) holds a few rows at an already logged
time, most of them exact copies of the row before. Timestamps must not go backwards; rows at one time are
treated by this rule, per file:

* an **exact duplicate** (every cell equal to an earlier row at the same time) is dropped, in every file;
* **odometry** rows at one time with different values: each sample is held until the next one, so all
  but the last row at that time are held for a zero-length interval (they contribute nothing to the
  integrals) and the last one is held from there on;
* **ground truth** rows at one time with different values are merged into their mean (circular mean of the
  heading), one pose per time;
* **measurement** rows at one time with different values are all kept, in file order (a robot reads
  several barcodes in one camera frame).

``SlamLog.info["files"]`` counts, per file, the data rows read, the exact duplicates dropped and the rows
at an already logged time that the rule above handled (``same_time_rows``), with the first line numbers
of each, so that nothing is discarded silently.

What is skipped and what is refused
-----------------------------------
Skipped (counted in ``SlamLog.info["skipped"]``): readings of other robots (subjects ``1..num_robots``),
readings outside the replay window, and, with ``unknown_barcode="skip"``, readings of barcodes missing
from ``Barcodes.dat`` (Dataset 6, Robot1 has one: barcode 43, a misread). Refused with
:class:`LogFormatError` naming the file and line: a missing file, a line with the wrong number of
columns, a non-numeric or non-finite cell, a non-integer subject or barcode, a timestamp before the
previous one, duplicate subjects or barcodes, a landmark ground-truth row of an unknown subject or of a
robot, and, with ``unknown_barcode="error"`` (the default), a reading of an unknown barcode.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .log import LogFormatError, SlamLog

__all__ = [
    "check_range_model",
    "corrected_ranges",
    "executed_velocities",
    "load_mrclam",
    "read_groundtruth",
    "read_odometry",
    "read_table",
    "same_time_rows",
]

NUM_ROBOTS = 5  # subjects 1..5 are robots in every MRCLAM dataset


def read_table(
    path: str | Path,
    columns: Sequence[str],
    *,
    integer_columns: Sequence[int] = (),
    time_order: str | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Read a whitespace-separated numeric table with ``#`` comments, checking every cell.

    Args:
        path: the text file.
        columns: column names, used in error messages; their number is the required column count.
        integer_columns: 0-based columns that must hold integers.
        time_order: check column 0: ``"strict"`` (increasing), ``"nondecreasing"`` or ``None``.

    Returns:
        ``values (N, C)`` float64 and ``lines (N,)`` int64, the 1-based line number of each row.

    Raises:
        LogFormatError: naming the file and line.
    """
    path = Path(path)
    if not path.is_file():
        raise LogFormatError("file not found" if not path.exists() else "not a regular file", path=str(path))
    ncol = len(columns)
    rows: list[list[float]] = []
    lines: list[int] = []
    with path.open("r", encoding="utf-8", errors="replace") as f:
        for lineno, raw in enumerate(f, start=1):
            text = raw.strip()
            if not text or text.startswith("#"):
                continue
            cells = text.split()
            if len(cells) != ncol:
                raise LogFormatError(
                    f"expected {ncol} columns ({', '.join(columns)}), got {len(cells)}",
                    path=str(path),
                    line=lineno,
                )
            row = []
            for c, cell in enumerate(cells):
                try:
                    value = float(cell)
                except ValueError:
                    raise LogFormatError(
                        f"non-numeric value {cell!r} in column {c + 1} ({columns[c]})",
                        path=str(path),
                        line=lineno,
                    ) from None
                if not math.isfinite(value):
                    raise LogFormatError(
                        f"non-finite value {cell!r} in column {c + 1} ({columns[c]})",
                        path=str(path),
                        line=lineno,
                    )
                if c in integer_columns and value != round(value):
                    raise LogFormatError(
                        f"expected an integer in column {c + 1} ({columns[c]}), got {cell!r}",
                        path=str(path),
                        line=lineno,
                    )
                row.append(value)
            if time_order is not None and rows:
                prev = rows[-1][0]
                if row[0] < prev or (time_order == "strict" and row[0] == prev):
                    word = "is not after" if time_order == "strict" else "is before"
                    raise LogFormatError(
                        f"non-monotonic timestamp: {cells[0]} {word} the previous {prev!r} "
                        f"(line {lines[-1]})",
                        path=str(path),
                        line=lineno,
                    )
            rows.append(row)
            lines.append(lineno)
    if not rows:
        raise LogFormatError("no data rows", path=str(path))
    return np.asarray(rows, dtype=np.float64), np.asarray(lines, dtype=np.int64)


MAX_LINES_LISTED = 20  # line numbers listed per file and kind in info["files"] (the counts are complete)


def same_time_rows(values: np.ndarray, lines: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Classify the rows of a table with non-decreasing times (column 0) that repeat an earlier time.

    Args:
        values: ``(N, C)`` rows, ``values[:, 0]`` non-decreasing.
        lines: ``(N,)`` their 1-based line numbers.

    Returns:
        ``duplicate (N,)`` bool: the row equals, cell for cell, an earlier row at the same time;
        ``same_time (N,)`` bool: the row is at the time of an earlier row but differs from every earlier
        row at that time; ``group (N,)`` int64: the index of the row's time among the distinct times.
    """
    n = values.shape[0]
    duplicate = np.zeros(n, dtype=bool)
    same_time = np.zeros(n, dtype=bool)
    new_time = np.ones(n, dtype=bool)
    new_time[1:] = values[1:, 0] != values[:-1, 0]
    group = np.cumsum(new_time) - 1
    first = np.flatnonzero(new_time)  # first row of each distinct time
    for i in np.flatnonzero(~new_time):  # rows repeating an earlier time
        if (values[first[group[i]] : i] == values[i]).all(axis=1).any():
            duplicate[i] = True
        else:
            same_time[i] = True
    return duplicate, same_time, group


def _file_counts(lines: np.ndarray, duplicate: np.ndarray, same_time: np.ndarray, rule: str) -> dict:
    """The per-file counts of ``info["files"]``."""
    return {
        "rows_read": int(lines.shape[0]),
        "duplicates_dropped": int(duplicate.sum()),
        "duplicate_lines": lines[duplicate][:MAX_LINES_LISTED].tolist(),
        "same_time_rows": int(same_time.sum()),
        "same_time_lines": lines[same_time][:MAX_LINES_LISTED].tolist(),
        "same_time_rule": rule,
    }


def _merge_groundtruth(gt: np.ndarray, group: np.ndarray) -> np.ndarray:
    """One pose per distinct time: the mean position and circular-mean heading of the rows at that time."""
    n = int(group[-1]) + 1
    count = np.bincount(group, minlength=n).astype(np.float64)
    out = np.empty((n, 4))
    out[:, 0] = gt[np.r_[0, np.flatnonzero(np.diff(group)) + 1], 0]
    for c in (1, 2):
        out[:, c] = np.bincount(group, weights=gt[:, c], minlength=n) / count
    s = np.bincount(group, weights=np.sin(gt[:, 3]), minlength=n)
    co = np.bincount(group, weights=np.cos(gt[:, 3]), minlength=n)
    out[:, 3] = np.arctan2(s, co)
    return out


def read_odometry(path: str | Path) -> tuple[np.ndarray, dict]:
    """``RobotN_Odometry.dat`` as ``(N, 3)`` rows ``(time [s], v [m/s], omega [rad/s])``, exact duplicates
    dropped (rows at one time with other values stay: each is held until the next row), and its counts."""
    odo, lines = read_table(
        path, ("time", "forward velocity", "angular velocity"), time_order="nondecreasing"
    )
    dup, same, _ = same_time_rows(odo, lines)
    counts = _file_counts(lines, dup, same, "held for a zero-length interval (the last row at a time holds)")
    return odo[~dup], counts


def read_groundtruth(path: str | Path) -> tuple[np.ndarray, dict]:
    """``RobotN_Groundtruth.dat`` as ``(N, 4)`` rows ``(time [s], x [m], y [m], theta [rad])``, one per
    time (duplicates dropped, other rows at one time merged into their mean pose), and its counts."""
    gt, lines = read_table(path, ("time", "x", "y", "orientation"), time_order="nondecreasing")
    dup, same, _ = same_time_rows(gt, lines)
    counts = _file_counts(lines, dup, same, "merged into their mean pose (circular mean of the heading)")
    gt = gt[~dup]
    if same.any():
        gt = _merge_groundtruth(gt, same_time_rows(gt, lines[~dup])[2])
    return gt, counts


def _robot_number(robot: str) -> int:
    m = re.fullmatch(r"Robot([1-9][0-9]*)", robot)
    if m is None or not 1 <= int(m.group(1)) <= NUM_ROBOTS:
        raise ValueError(f"robot: expected 'Robot1'..'Robot{NUM_ROBOTS}', got {robot!r}")
    return int(m.group(1))


def _step_boundaries(t0: float, t_end: float, knots: np.ndarray, max_period: float) -> np.ndarray:
    """``(T + 1,)`` increasing times: ``t0``, ``knots``, ``t_end``; gaps split to ``<= max_period``."""
    knots = np.unique(np.concatenate(([t0], knots[(knots > t0) & (knots < t_end)], [t_end])))
    pieces = [knots[:1]]
    for a, b in zip(knots[:-1], knots[1:]):
        n = max(1, math.ceil((b - a) / max_period - 1e-9))
        inner = a + (b - a) * np.arange(1, n) / n
        pieces.append(inner)
        pieces.append(np.array([b]))
    return np.concatenate(pieces)


def _interp_poses(t: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """``(len(t), 3)`` ground truth linearly interpolated (heading unwrapped); NaN outside its span."""
    th = np.unwrap(gt[:, 3])
    out = np.stack(
        (np.interp(t, gt[:, 0], gt[:, 1]), np.interp(t, gt[:, 0], gt[:, 2]), np.interp(t, gt[:, 0], th)),
        axis=-1,
    )
    out[:, 2] = np.arctan2(np.sin(out[:, 2]), np.cos(out[:, 2]))
    out[(t < gt[0, 0]) | (t > gt[-1, 0])] = np.nan
    return out


def executed_velocities(
    commanded: np.ndarray,
    *,
    scale: Sequence[float] = (1.0, 1.0),
    turn_slowdown: float = 0.0,
    drift: float = 0.0,
) -> np.ndarray:
    r"""The velocities an MRCLAM robot executes for the logged (commanded) ones.

    .. math::

        v' = \begin{cases} \max(0,\ s_v v - k |\omega|) & v > 0 \\ s_v v & v \le 0 \end{cases}
        \qquad \omega' = s_\omega \omega + c\, v'

    MRCLAM logs the commanded velocities. Against Vicon, an arc commanded at ``(0.086 m/s, +-0.40 rad/s)``
    is driven at about ``(0.050, +-0.39)`` (the forward speed drops by ``k |omega|``, ``k ~ 0.09 m/rad``,
    on all five shared logs), a straight line at the logged speed, and a robot commanded straight turns
    slowly clockwise (``c ~ -0.04 rad/m``); ``docs/replay.md`` has the measurements and
    :func:`torchslam.datasets.mrclam_odometry.fit_odometry_model` fits ``s_v, s_w, k, c``.

    Args:
        commanded: ``(N, 2)`` logged ``(v [m/s], omega [rad/s])``.
        scale: ``(s_v, s_w)``; turn_slowdown: ``k`` [m/rad]; drift: ``c`` [rad/m].

    Returns:
        ``(N, 2)`` executed ``(v', omega')``.
    """
    v, w = commanded[:, 0], commanded[:, 1]
    s_v, s_w = float(scale[0]), float(scale[1])
    v_exec = np.where(v > 0, np.maximum(0.0, s_v * v - turn_slowdown * np.abs(w)), s_v * v)
    return np.stack((v_exec, s_w * w + drift * v_exec), axis=-1)


def corrected_ranges(
    ranges: np.ndarray,
    bearings: np.ndarray,
    *,
    offset: float = 0.0,
    bearing_sq: float = 0.0,
    max_bearing: float = 0.6,
) -> np.ndarray:
    r"""The ranges an MRCLAM camera would read without its range distortion.

    .. math::

        r = \frac{r_{\text{logged}}}{1 + a + b \min(|\beta|, \beta_{\max})^2}

    MRCLAM's ranges come from the apparent size of a landmark's barcode in the camera image. Against Vicon
    they are about 3 % long near the image centre and 8-10 % short at its edge (``|beta| ~ 0.55 rad``) on
    all five shared logs, the same shape on each (``docs/replay.md``, "The readings");
    :func:`torchslam.datasets.mrclam_sensor.fit_range_model` fits ``a, b``. Bearings beyond
    ``max_bearing`` (outside the field of view the model was fitted over) are corrected as at it.

    Args:
        ranges, bearings: ``(M,)`` logged range [m] and bearing [rad] of each reading.
        offset: ``a``; bearing_sq: ``b`` [1/rad^2]; max_bearing: ``beta_max`` [rad].

    Returns:
        ``(M,)`` corrected ranges [m].

    Raises:
        ValueError: a value that is not finite, ``max_bearing`` not > 0, or a divisor not > 0 on
            ``|beta| <= max_bearing``.
    """
    check_range_model(offset, bearing_sq, max_bearing)
    beta = np.minimum(np.abs(np.asarray(bearings, dtype=np.float64)), max_bearing)
    return np.asarray(ranges, dtype=np.float64) / (1.0 + offset + bearing_sq * beta**2)


def check_range_model(offset: float, bearing_sq: float, max_bearing: float) -> None:
    """Refuse a range model :func:`corrected_ranges` cannot apply (``ValueError`` naming the parameter)."""
    for name, value in (("range_offset", offset), ("range_bearing_sq", bearing_sq)):
        if not math.isfinite(value):
            raise ValueError(f"{name}: must be finite, got {value}")
    if not (math.isfinite(max_bearing) and max_bearing > 0):
        raise ValueError(f"range_max_bearing: must be finite and > 0 [rad], got {max_bearing}")
    for name, value in (
        ("range_offset", 1.0 + offset),
        ("range_bearing_sq", 1.0 + offset + bearing_sq * max_bearing**2),
    ):
        if not value > 0:
            raise ValueError(
                f"{name}: the divisor 1 + a + b beta^2 must be > 0 for |beta| <= range_max_bearing, got "
                f"{value:g} (range_offset={offset}, range_bearing_sq={bearing_sq}, range_max_bearing={max_bearing})"
            )


def load_mrclam(
    path: str | Path,
    robot: str = "Robot1",
    *,
    max_period: float = 0.1,
    odometry_delay: float = 0.0,
    odometry_scale: Sequence[float] = (1.0, 1.0),
    odometry_turn_slowdown: float = 0.0,
    odometry_drift: float = 0.0,
    range_offset: float = 0.0,
    range_bearing_sq: float = 0.0,
    range_max_bearing: float = 0.6,
    initial_pose_std: Sequence[float] = (0.01, 0.01, 0.01),
    unknown_barcode: str = "error",
    clip_to_groundtruth: bool = True,
) -> SlamLog:
    """Load one robot of an MRCLAM dataset as a :class:`SlamLog` (landmark slots by ascending subject).

    Args:
        path: the dataset directory (e.g. ``.../MRCLAM_Dataset6``).
        robot: ``"Robot1"`` .. ``"Robot5"``.
        max_period: longest control period [s] (see the module docstring).
        odometry_delay: the robot executes a logged velocity this much later [s] (odometry times are
            shifted by it; MRCLAM logs commanded velocities).
        odometry_scale: ``(2,)`` factors ``(s_v, s_w)`` on the logged forward and angular velocity.
        odometry_turn_slowdown: ``k`` [m/rad]: the forward speed lost per rad/s of logged turn rate
            while driving forward (:func:`executed_velocities`).
        odometry_drift: ``c`` [rad/m]: heading change per metre driven that the log does not show.
        range_offset, range_bearing_sq, range_max_bearing: the camera's range distortion ``a``, ``b``
            [1/rad^2], ``beta_max`` [rad]; every reading's range is divided by it (:func:`corrected_ranges`;
            ``a = b = 0``: the logged ranges).
        initial_pose_std: ``(3,)`` std of the initial pose (x [m], y [m], theta [rad]); the initial mean is
            the ground truth interpolated at ``t_0``.
        unknown_barcode: ``"error"`` (refuse) or ``"skip"`` readings of barcodes missing from
            ``Barcodes.dat``.
        clip_to_groundtruth: end the replay at the last ground-truth time (else at the last odometry
            time; later steps then have NaN truth).

    Returns:
        The log, with ``step_times`` in seconds since ``t_0`` (``info["t0"]`` holds the absolute time),
        ``true_poses`` and ``true_landmarks``; ``info`` counts the readings used and skipped.

    Raises:
        LogFormatError: malformed files (see the module docstring); ``ValueError``: bad arguments.
    """
    if unknown_barcode not in ("error", "skip"):
        raise ValueError(f"unknown_barcode: expected 'error' or 'skip', got {unknown_barcode!r}")
    if not math.isfinite(odometry_delay):
        raise ValueError(f"odometry_delay: must be finite [s], got {odometry_delay}")
    for name, value in (
        ("odometry_turn_slowdown", odometry_turn_slowdown),
        ("odometry_drift", odometry_drift),
    ):
        if not math.isfinite(value):
            raise ValueError(f"{name}: must be finite, got {value}")
    if not max_period > 0:
        raise ValueError(f"max_period: must be > 0 [s], got {max_period}")
    check_range_model(range_offset, range_bearing_sq, range_max_bearing)
    scale = np.asarray(odometry_scale, dtype=np.float64)
    if scale.shape != (2,) or not np.all(np.isfinite(scale)) or np.any(scale <= 0):
        raise ValueError(f"odometry_scale: expected 2 finite values > 0, got {list(odometry_scale)}")
    std = np.asarray(initial_pose_std, dtype=np.float64)
    if std.shape != (3,) or not np.all(np.isfinite(std)) or np.any(std < 0):
        raise ValueError(f"initial_pose_std: expected 3 finite values >= 0, got {list(initial_pose_std)}")
    robot_no = _robot_number(robot)
    root = Path(path)
    if not root.is_dir():
        raise LogFormatError("dataset directory not found", path=str(root))
    files = {
        "barcodes": root / "Barcodes.dat",
        "landmarks": root / "Landmark_Groundtruth.dat",
        "odometry": root / f"{robot}_Odometry.dat",
        "measurement": root / f"{robot}_Measurement.dat",
        "groundtruth": root / f"{robot}_Groundtruth.dat",
    }

    # 1. subjects and barcodes
    bc, bc_lines = read_table(files["barcodes"], ("subject", "barcode"), integer_columns=(0, 1))
    subject_of: dict[int, int] = {}
    seen_subjects: dict[int, int] = {}
    for (subject, barcode), line in zip(bc.astype(np.int64).tolist(), bc_lines.tolist()):
        if barcode in subject_of:
            raise LogFormatError(f"duplicate barcode {barcode}", path=str(files["barcodes"]), line=line)
        if subject in seen_subjects:
            raise LogFormatError(f"duplicate subject {subject}", path=str(files["barcodes"]), line=line)
        subject_of[barcode] = subject
        seen_subjects[subject] = line
    landmark_ids = np.array(sorted(s for s in seen_subjects if s > NUM_ROBOTS), dtype=np.int64)
    slot_of = {int(s): j for j, s in enumerate(landmark_ids)}

    # 2. landmark ground truth (rows of subjects that are not landmarks are refused)
    lm, lm_lines = read_table(
        files["landmarks"], ("subject", "x", "y", "x std", "y std"), integer_columns=(0,), time_order=None
    )
    true_landmarks = np.full((len(landmark_ids), 2), np.nan)
    filled: set[int] = set()
    for row, line in zip(lm, lm_lines.tolist()):
        subject = int(row[0])
        if subject not in slot_of:
            what = "a robot" if subject in seen_subjects else "not in Barcodes.dat"
            raise LogFormatError(
                f"unknown landmark subject {subject} ({what})", path=str(files["landmarks"]), line=line
            )
        if subject in filled:
            raise LogFormatError(
                f"duplicate landmark subject {subject}", path=str(files["landmarks"]), line=line
            )
        filled.add(subject)
        true_landmarks[slot_of[subject]] = row[1:3]

    # 3. time series; rows at one time: exact duplicates dropped, the others by the rule of the module
    # docstring (odometry: zero-length hold, ground truth: mean, measurements: all kept); counted per file
    file_info: dict[str, dict] = {}
    odo, file_info[files["odometry"].name] = read_odometry(files["odometry"])
    odo[:, 0] += odometry_delay
    odo[:, 1:] = executed_velocities(
        odo[:, 1:], scale=scale, turn_slowdown=odometry_turn_slowdown, drift=odometry_drift
    )
    gt, file_info[files["groundtruth"].name] = read_groundtruth(files["groundtruth"])
    meas, meas_lines = read_table(
        files["measurement"],
        ("time", "barcode", "range", "bearing"),
        integer_columns=(1,),
        time_order="nondecreasing",
    )
    dup, same, _ = same_time_rows(meas, meas_lines)
    file_info[files["measurement"].name] = _file_counts(meas_lines, dup, same, "all kept, in file order")
    meas_rows = int(meas.shape[0])
    meas, meas_lines = meas[~dup], meas_lines[~dup]
    t0 = max(odo[0, 0], gt[0, 0])
    t_end = min(odo[-1, 0], gt[-1, 0]) if clip_to_groundtruth else odo[-1, 0]
    if not t_end > t0:
        raise LogFormatError(
            f"odometry ({odo[0, 0]}..{odo[-1, 0]} s) and ground truth ({gt[0, 0]}..{gt[-1, 0]} s) "
            "do not overlap",
            path=str(files["odometry"]),
        )

    for table in (odo, gt, meas):  # seconds since t_0 from here on
        table[:, 0] -= t0
    t0, t_end, t_abs0 = 0.0, t_end - t0, t0

    # 4. classify readings: landmark (kept), robot (skipped), unknown barcode (refused or skipped), outside
    skipped = {"other_robot": 0, "unknown_barcode": 0, "outside_window": 0}
    keep_rows: list[int] = []
    for i, (barcode, line) in enumerate(zip(meas[:, 1].astype(np.int64).tolist(), meas_lines.tolist())):
        subject = subject_of.get(barcode)
        if subject is None:
            if unknown_barcode == "error":
                raise LogFormatError(
                    f"unknown barcode {barcode} (not in Barcodes.dat; dataset.unknown_barcode=skip skips it)",
                    path=str(files["measurement"]),
                    line=line,
                )
            skipped["unknown_barcode"] += 1
        elif subject <= NUM_ROBOTS:
            skipped["other_robot"] += 1
        elif not t0 <= meas[i, 0] <= t_end:
            skipped["outside_window"] += 1
        else:
            keep_rows.append(i)
    kept = meas[keep_rows]
    bad = np.flatnonzero(kept[:, 2] <= 0)
    if bad.size:
        line = int(meas_lines[keep_rows[bad[0]]])
        raise LogFormatError(
            f"range must be > 0, got {kept[bad[0], 2]}", path=str(files["measurement"]), line=line
        )
    kept[:, 2] = corrected_ranges(
        kept[:, 2],
        kept[:, 3],
        offset=range_offset,
        bearing_sq=range_bearing_sq,
        max_bearing=range_max_bearing,
    )

    # 5. control steps: boundaries at measurement times, odometry integrated exactly (zero-order hold)
    times = _step_boundaries(t0, t_end, kept[:, 0], max_period)
    dt = np.diff(odo[:, 0])
    cum_trans = np.concatenate(([0.0], np.cumsum(odo[:-1, 1] * dt)))  # [m] at the odometry times
    cum_theta = np.concatenate(([0.0], np.cumsum(odo[:-1, 2] * dt)))  # [rad]
    controls = np.stack(
        (np.diff(np.interp(times, odo[:, 0], cum_trans)), np.diff(np.interp(times, odo[:, 0], cum_theta))),
        axis=-1,
    )
    meas_step = np.searchsorted(times, kept[:, 0])
    assert np.array_equal(times[meas_step], kept[:, 0]), "measurement times are step boundaries"

    # 6. truth at the step times; start at the true pose
    true_poses = _interp_poses(times, gt)
    info = {
        "dataset": "mrclam",
        "path": str(root),
        "robot": robot,
        "robot_subject": robot_no,
        "t0": float(t_abs0),
        "t_end": float(t_abs0 + t_end),
        "duration_s": float(t_end),
        "max_period_s": float(max_period),
        "odometry_delay_s": float(odometry_delay),
        "odometry_scale": scale.tolist(),
        "odometry_turn_slowdown": float(odometry_turn_slowdown),
        "odometry_drift": float(odometry_drift),
        "range_model": {
            "offset": float(range_offset),
            "bearing_sq": float(range_bearing_sq),
            "max_bearing": float(range_max_bearing),
        },
        "odometry_samples": int(odo.shape[0]),
        "groundtruth_samples": int(gt.shape[0]),
        "measurements_in_file": meas_rows,
        "measurements_kept": len(keep_rows),
        "skipped": skipped,
        "files": file_info,
        "unknown_barcode": unknown_barcode,
    }
    return SlamLog(
        initial_pose=true_poses[0],
        initial_cov=np.diag(std**2),
        controls=controls,
        meas_step=meas_step,
        meas_landmark=np.array([slot_of[subject_of[int(b)]] for b in kept[:, 1]], dtype=np.int64),
        meas_range=kept[:, 2],
        meas_bearing=kept[:, 3],
        landmark_ids=landmark_ids,
        step_times=times,
        true_poses=true_poses,
        true_landmarks=true_landmarks,
        source=str(root),
        info=info,
    )
