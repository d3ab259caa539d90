"""Trajectories in the TUM RGB-D format, for the standard SLAM evaluation tools (``evo``, the TUM scripts).

One pose a line, space-separated, ``#`` comments::

    timestamp x y z qx qy qz qw

``timestamp`` in seconds, position in metres, orientation a unit quaternion (Hamilton, scalar last). A
planar pose ``(x, y, theta)`` is written at ``z = 0`` with the rotation ``theta`` about ``z``:
``(qx, qy, qz, qw) = (0, 0, sin(theta / 2), cos(theta / 2))``; reading takes the yaw of the quaternion
back, ``theta = atan2(2 (qw qz + qx qy), 1 - 2 (qy^2 + qz^2))``, and ignores ``z``.

Example:
    >>> import numpy as np, tempfile, pathlib
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "estimate.txt"
    >>> write_tum(path, np.array([0.0, 0.5]), np.array([[0.0, 0.0, 0.0], [1.0, 2.0, np.pi / 2]]))
    >>> t, poses = read_tum(path)
    >>> np.allclose(poses[1], [1.0, 2.0, np.pi / 2])
    True
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .log import LogFormatError
from .mrclam import read_table

__all__ = ["read_tum", "write_tum"]

COLUMNS = ("timestamp", "x", "y", "z", "qx", "qy", "qz", "qw")


def write_tum(path: str | Path, times: np.ndarray, poses: np.ndarray, *, header: str | None = None) -> None:
    """Write planar poses as a TUM trajectory; rows whose pose has a NaN are left out (no truth there).

    Args:
        path: the text file (overwritten).
        times: ``(N,)`` [s], strictly increasing.
        poses: ``(N, 3)`` ``(x [m], y [m], theta [rad])``.
        header: optional comment line(s) written first (``#`` prepended to each).
    """
    times = np.asarray(times, dtype=np.float64)
    poses = np.asarray(poses, dtype=np.float64)
    if times.ndim != 1 or poses.shape != (times.shape[0], 3):
        raise ValueError(f"times (N,) and poses (N, 3) expected, got {times.shape} and {poses.shape}")
    if np.any(np.diff(times) <= 0):
        raise ValueError("times: must be strictly increasing")
    ok = np.isfinite(poses).all(axis=1)
    half = 0.5 * poses[ok, 2]
    zero = np.zeros(int(ok.sum()))
    rows = np.stack((times[ok], poses[ok, 0], poses[ok, 1], zero, zero, zero, np.sin(half), np.cos(half)), -1)
    lines = [] if header is None else [f"# {h}" for h in header.splitlines()]
    lines.append("# " + " ".join(COLUMNS))
    # 6 decimals of a second and 9 of a metre: the tools associate by time, so the time must survive
    lines += [f"{r[0]:.6f} " + " ".join(f"{v:.9f}" for v in r[1:]) for r in rows]
    Path(path).write_text("\n".join(lines) + "\n")


def read_tum(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a TUM trajectory as planar poses.

    Returns:
        ``times (N,)`` [s] and ``poses (N, 3)`` ``(x, y, yaw)`` (``z`` and roll/pitch are ignored).

    Raises:
        LogFormatError: naming the file and line (wrong column count, a non-numeric cell, a timestamp
            not after the previous one, a quaternion that is not of unit norm).
    """
    values, lines = read_table(path, COLUMNS, time_order="strict")
    q = values[:, 4:8]
    norm = np.linalg.norm(q, axis=1)
    bad = np.flatnonzero(np.abs(norm - 1.0) > 1e-3)
    if bad.size:
        i = int(bad[0])
        raise LogFormatError(
            f"quaternion (qx, qy, qz, qw) must have unit norm, got norm {norm[i]:.6g}",
            path=str(path),
            line=int(lines[i]),
        )
    qx, qy, qz, qw = (q / norm[:, None]).T
    yaw = np.arctan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy**2 + qz**2))
    return values[:, 0], np.stack((values[:, 1], values[:, 2], yaw), -1)
