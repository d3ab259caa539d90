"""What an MRCLAM robot's camera reads: reading residuals against Vicon, and the range distortion fitted.

MRCLAM's range to a landmark comes from the apparent size of its barcode in the image. Against the true
range (Vicon pose interpolated at the reading time, surveyed landmark) the logged range is too long near
the image centre and too short towards its edge, the same shape on every shared log: about ``+3 %`` at
bearing 0 and ``-8 %`` to ``-10 %`` at ``|bearing| ~ 0.55 rad``, the edge of the field of view
(``docs/replay.md``, "The readings"). :func:`~torchslam.datasets.mrclam.corrected_ranges` divides each
range by ``1 + a + b min(|beta|, beta_max)^2``; :func:`fit_range_model` chooses ``a, b`` by least squares
against the ground truth of some logs (the leave-one-log-out search fits them on each fold's training
logs only):

1. :func:`reading_residuals`: every reading of a landmark inside the Vicon record (no Vicon gap over
   0.1 s around it), its true range and bearing;
2. pass 1: the readings with relative range error under 25 % and bearing error under 0.1 rad (what is
   left are misreadings, 0.1-1 % per log); ``r_logged / r_true - 1`` fitted linearly on
   ``(1, min(|beta|, beta_max)^2)``, ``beta`` the logged bearing;
3. pass 2: the same fit on the readings whose corrected range error is within 4 robust standard
   deviations (1.4826 MAD) of pass 1's, so that the misreadings do not pull the fit.

Example:
    >>> fit = fit_range_model([("../shared/data/mrclam/dataset6", "Robot1")])  # doctest: +SKIP
    >>> round(fit.offset, 2), round(fit.bearing_sq, 2)                          # doctest: +SKIP
    (0.03, -0.46)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .mrclam import NUM_ROBOTS, corrected_ranges, read_groundtruth, read_table
from .mrclam_odometry import MAX_GT_GAP  # [s] readings within a longer gap of the Vicon data are left out

__all__ = ["RangeFit", "fit_range_model", "fit_range_residuals", "reading_residuals", "robust_std"]


def robust_std(x: np.ndarray) -> float:
    """``1.4826 * median(|x - median(x)|)``: the std of a normal sample, unmoved by a few outliers."""
    x = np.asarray(x, dtype=np.float64)
    return float(1.4826 * np.median(np.abs(x - np.median(x)))) if x.size else float("nan")


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def reading_residuals(path: str | Path, robot: str, *, shift: float = 0.0) -> dict[str, np.ndarray]:
    """Step 1 for one robot of one dataset: its landmark readings against the truth.

    Readings of robots, of barcodes missing from ``Barcodes.dat`` and of landmarks without ground truth
    are left out, and so are readings outside the Vicon record or within a gap of it over
    :data:`MAX_GT_GAP`.

    Args:
        path: the dataset directory; robot: ``"Robot1"`` .. ``"Robot5"``.
        shift: the truth is taken this much later than each reading's time stamp [s] (a time-offset probe).

    Returns:
        ``{"time" (M,) [s], "subject" (M,) int64, "range" (M,) [m] and "bearing" (M,) [rad] as logged,
        "true_range" (M,), "true_bearing" (M,)}``; the residuals are ``range - true_range`` and
        ``wrap(bearing - true_bearing)``.
    """
    root = Path(path)
    gt = read_groundtruth(root / f"{robot}_Groundtruth.dat")[0]
    me = read_table(root / f"{robot}_Measurement.dat", ("time", "barcode", "range", "bearing"))[0]
    subject_of = {int(b): int(s) for s, b in read_table(root / "Barcodes.dat", ("subject", "barcode"))[0]}
    lm = read_table(
        root / "Landmark_Groundtruth.dat", ("subject", "x", "y", "x std", "y std"), time_order=None
    )[0]
    where = {int(row[0]): row[1:3] for row in lm if int(row[0]) > NUM_ROBOTS}
    subject = np.array([subject_of.get(int(b), 0) for b in me[:, 1]], dtype=np.int64)
    ok = np.isin(subject, list(where)) & (me[:, 0] > gt[0, 0]) & (me[:, 0] < gt[-1, 0])
    k = np.searchsorted(gt[:, 0], me[:, 0]).clip(1, len(gt) - 1)
    ok &= gt[k, 0] - gt[k - 1, 0] < MAX_GT_GAP
    me, subject = me[ok], subject[ok]
    xy = np.array([where[s] for s in subject.tolist()]).reshape(-1, 2)
    t = me[:, 0] + shift
    x, y, h = (np.interp(t, gt[:, 0], c) for c in (gt[:, 1], gt[:, 2], np.unwrap(gt[:, 3])))
    return {
        "time": me[:, 0],
        "subject": subject,
        "range": me[:, 2],
        "bearing": me[:, 3],
        "true_range": np.hypot(xy[:, 0] - x, xy[:, 1] - y),
        "true_bearing": _wrap(np.arctan2(xy[:, 1] - y, xy[:, 0] - x) - h),
    }


@dataclass(frozen=True)
class RangeFit:
    """The fitted range distortion (the keyword arguments of ``load_mrclam``) and its residuals."""

    offset: float  # a
    bearing_sq: float  # b [1/rad^2]
    max_bearing: float  # [rad] beta_max (given, not fitted)
    readings: int  # readings of the logs (step 1)
    inliers: int  # readings pass 2 fitted on
    robust_std_before: float  # [m] range residual (logged range), the inliers of pass 1
    robust_std_after: float  # [m] the same readings, corrected

    def load_kwargs(self) -> dict:
        """``load_mrclam`` keyword arguments."""
        return {
            "range_offset": self.offset,
            "range_bearing_sq": self.bearing_sq,
            "range_max_bearing": self.max_bearing,
        }


def _lstsq(rel: np.ndarray, beta2: np.ndarray) -> tuple[float, float]:
    A = np.stack((np.ones_like(beta2), beta2), axis=-1)
    (a, b), *_ = np.linalg.lstsq(A, rel, rcond=None)
    return float(a), float(b)


def fit_range_model(
    logs: Sequence[tuple[str | Path, str]], *, max_bearing: float = 0.6, clip: float = 4.0
) -> RangeFit:
    """Fit ``a, b`` on ``logs`` (``(dataset directory, robot)`` pairs), steps 1-3 above.

    Raises:
        ValueError: no logs, ``max_bearing`` or ``clip`` not > 0, or fewer than 10 readings to fit.
    """
    if not logs:
        raise ValueError("logs: expected at least one (path, robot) pair, got none")
    return fit_range_residuals([reading_residuals(p, r) for p, r in logs], max_bearing=max_bearing, clip=clip)


def fit_range_residuals(
    residuals: Sequence[dict[str, np.ndarray]], *, max_bearing: float = 0.6, clip: float = 4.0
) -> RangeFit:
    """Steps 2-3 on logs already read by :func:`reading_residuals` (one dict per log).

    Raises:
        ValueError: as :func:`fit_range_model`.
    """
    if not (np.isfinite(max_bearing) and max_bearing > 0):
        raise ValueError(f"max_bearing: must be finite and > 0 [rad], got {max_bearing}")
    if not clip > 0:
        raise ValueError(f"clip: must be > 0 (robust standard deviations), got {clip}")
    rng, brg, true_r, true_b = (
        np.concatenate([x[k] for x in residuals]) for k in ("range", "bearing", "true_range", "true_bearing")
    )
    beta2 = np.minimum(np.abs(brg), max_bearing) ** 2
    rel = rng / true_r - 1.0
    inl = (np.abs(rel) < 0.25) & (np.abs(_wrap(brg - true_b)) < 0.1)
    if inl.sum() < 10:
        raise ValueError(f"logs: fewer than 10 readings to fit the range model, got {int(inl.sum())}")
    a, b = _lstsq(rel[inl], beta2[inl])
    err = corrected_ranges(rng, brg, offset=a, bearing_sq=b, max_bearing=max_bearing) - true_r
    center, spread = np.median(err[inl]), robust_std(err[inl])
    keep = inl & (np.abs(err - center) <= clip * spread)
    a, b = _lstsq(rel[keep], beta2[keep])
    after = corrected_ranges(rng, brg, offset=a, bearing_sq=b, max_bearing=max_bearing) - true_r
    return RangeFit(
        offset=a,
        bearing_sq=b,
        max_bearing=float(max_bearing),
        readings=int(rng.size),
        inliers=int(keep.sum()),
        robust_std_before=robust_std((rng - true_r)[inl]),
        robust_std_after=robust_std(after[inl]),
    )
