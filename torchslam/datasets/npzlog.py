"""The generic ``.npz`` log format: reader and writer of :class:`SlamLog`.

One ``numpy.savez`` archive per run (``T`` control steps, ``M`` readings, ``L`` landmarks; see
:mod:`torchslam.datasets.log` for the step convention). Keys, shapes, dtypes and units:

==================  ==============  =====  ================================================================
key                 shape           dtype  meaning
==================  ==============  =====  ================================================================
``initial_pose``    ``(3,)``        float  pose at step 0: x [m], y [m], theta [rad]
``initial_cov``     ``(3, 3)``      float  its covariance [m^2, m rad, rad^2], symmetric PSD
``controls``        ``(T, 2)``      float  ``u_k = (d_trans [m], d_theta [rad])``: move forward, then turn
``meas_step``       ``(M,)``        int    step ``0..T`` at whose end the reading was taken, non-decreasing
``meas_landmark``   ``(M,)``        int    landmark index ``0..L-1``
``meas_range``      ``(M,)``        float  range [m], > 0
``meas_bearing``    ``(M,)``        float  bearing [rad], counter-clockwise from the heading
``landmark_ids``    ``(L,)``        int    optional: external landmark ids (default ``0..L-1``)
``step_times``      ``(T + 1,)``    float  optional: time of each step [s], strictly increasing
``true_poses``      ``(T + 1, 3)``  float  optional: true pose per step (NaN row: unknown)
``true_landmarks``  ``(L, 2)``      float  optional: true landmark positions [m] (NaN row: unknown)
``format``          ``()``          str    optional: ``"torchslam-log-1"``
==================  ==============  =====  ================================================================

``L`` is the length of ``landmark_ids`` if present, else of ``true_landmarks``, else
``max(meas_landmark) + 1``. Integer keys may be stored as integral floats. Refused with
:class:`LogFormatError` (naming the file and key, and the element index where there is one): a missing
file, a file that is not an npz archive, a missing required key, an unknown key (a typo such as
``true_pose`` would otherwise silently drop the truth), an object (pickled) array, and everything
:class:`SlamLog` refuses (wrong shape, non-finite values, unknown landmark index, steps out of range or
decreasing, times not increasing, ranges <= 0, an asymmetric or indefinite covariance).

Example:
    >>> import numpy as np, tempfile, os
    >>> from torchslam.datasets import SlamLog, load_npz_log, save_npz_log
    >>> log = SlamLog(initial_pose=np.zeros(3), initial_cov=np.eye(3) * 1e-4, controls=np.zeros((1, 2)),
    ...               meas_step=np.array([1]), meas_landmark=np.array([0]), meas_range=np.array([2.0]),
    ...               meas_bearing=np.array([0.1]), landmark_ids=np.array([0]))
    >>> path = os.path.join(tempfile.mkdtemp(), "run.npz")
    >>> save_npz_log(log, path)
    >>> load_npz_log(path).meas_range.tolist()
    [2.0]
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from .log import LogFormatError, SlamLog

__all__ = ["FORMAT", "OPTIONAL_KEYS", "REQUIRED_KEYS", "load_npz_log", "save_npz_log"]

FORMAT = "torchslam-log-1"
REQUIRED_KEYS = (
    "initial_pose",
    "initial_cov",
    "controls",
    "meas_step",
    "meas_landmark",
    "meas_range",
    "meas_bearing",
)
OPTIONAL_KEYS = ("landmark_ids", "step_times", "true_poses", "true_landmarks", "format")


def load_npz_log(path: str | Path) -> SlamLog:
    """Read a generic ``.npz`` log (format in the module docstring).

    Raises:
        LogFormatError: naming the file and key.
    """
    path = Path(path)
    src = str(path)
    if not path.is_file():
        raise LogFormatError("file not found" if not path.exists() else "not a regular file", path=src)
    try:
        archive = np.load(path, allow_pickle=False)
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise LogFormatError(f"not a readable npz archive ({exc})", path=src) from None
    if not isinstance(archive, np.lib.npyio.NpzFile):
        raise LogFormatError("not an npz archive (a single .npy array?)", path=src)
    with archive:
        keys = set(archive.files)
        unknown = sorted(keys - set(REQUIRED_KEYS) - set(OPTIONAL_KEYS))
        if unknown:
            known = ", ".join(REQUIRED_KEYS + OPTIONAL_KEYS)
            raise LogFormatError(f"unknown key (known keys: {known})", path=src, key=unknown[0])
        missing = [k for k in REQUIRED_KEYS if k not in keys]
        if missing:
            raise LogFormatError("required key missing", path=src, key=missing[0])
        data = {}
        for k in sorted(keys):
            try:
                data[k] = archive[k]
            except ValueError as exc:  # object arrays need pickle, which we refuse
                raise LogFormatError(f"cannot be read without pickle ({exc})", path=src, key=k) from None
    fmt = data.pop("format", None)
    if fmt is not None and str(fmt) != FORMAT:
        raise LogFormatError(f"unsupported format {str(fmt)!r}, expected {FORMAT!r}", path=src, key="format")
    if "landmark_ids" not in data:
        if "true_landmarks" in data:
            L = int(np.shape(data["true_landmarks"])[0]) if np.ndim(data["true_landmarks"]) else 0
        else:
            lm = np.asarray(data["meas_landmark"])
            L = int(lm.max()) + 1 if lm.size and np.issubdtype(lm.dtype, np.number) else 0
        data["landmark_ids"] = np.arange(max(L, 0), dtype=np.int64)
    return SlamLog(**data, source=src, info={"dataset": "npz", "path": src})


def save_npz_log(log: SlamLog, path: str | Path) -> None:
    """Write ``log`` as a generic ``.npz`` log (optional keys only when present; ``info`` is not stored)."""
    arrays = {k: getattr(log, k) for k in REQUIRED_KEYS}
    arrays["landmark_ids"] = log.landmark_ids
    for k in ("step_times", "true_poses", "true_landmarks"):
        if getattr(log, k) is not None:
            arrays[k] = getattr(log, k)
    arrays["format"] = np.array(FORMAT)
    with open(path, "wb") as f:
        np.savez(f, **arrays)
