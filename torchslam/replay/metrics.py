"""Metrics of a replay, and of any estimate of a log, against the log's truth.

:func:`replay_metrics` counts what the replay did with the readings (fused, initialised, gated, lost
lock) and adds :func:`trajectory_metrics`: the pose and landmark errors of an estimate (the replay's, the
batch smoother's, dead reckoning's) against the truth the log carries, with and without the rigid
alignment of the map (:func:`torchslam.alignment.align_points`). Everything returned is
JSON-serialisable.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from torch import Tensor

from ..alignment import align_points
from ..consistency import nees, pose_errors
from ..datasets.log import SlamLog
from ..geometry import wrap_angle
from .engine import FUSED, GATED, INITIALIZED, ReplayResult

__all__ = ["replay_metrics", "trajectory_metrics"]


def replay_metrics(log: SlamLog, result: ReplayResult) -> dict[str, Any]:
    """Error and bookkeeping metrics of a replay; JSON-serialisable (floats, ints, dicts).

    Pose errors are evaluated at every step ``0..T`` with ground truth (``true_poses`` rows not NaN),
    uniformly weighted; ``pose_rmse_m`` is the RMS of the position error ``||(x, y) - (x*, y*)||``,
    ``heading_rmse_rad`` that of the wrapped heading error. With ``step_times``,
    ``pose_rmse_time_weighted_m`` weights the squared error by time instead (trapezoidal rule), so that
    stretches with many short steps (e.g. frequent readings) do not dominate. ``landmark_rmse_m`` is the
    RMS position error over the landmarks that were initialised and have truth, in the log's frame (no
    alignment: the replay starts at the logged initial pose). With at least two such landmarks, the rigid
    transform that best aligns them to the truth (:func:`torchslam.alignment.align_points`, Kabsch on the
    landmarks, unweighted) gives ``map_rotation_rad`` (its angle), ``landmark_rmse_aligned_m`` (the
    landmark RMSE after it: the map's shape error) and ``pose_rmse_map_aligned_m`` (the trajectory moved by
    the same transform). Keys whose truth is absent are omitted.

    Returns:
        A dict with (always) ``steps``, ``measurements``, ``measurements_fused``,
        ``measurements_initialized``, ``measurements_gated``, ``mean_nis``, ``landmarks_total``,
        ``landmarks_seen``, ``final_pose_cov_trace``; (with pose truth) ``pose_rmse_m``, ``heading_rmse_rad``,
        ``pose_mean_error_m``, ``pose_max_error_m``, ``pose_final_error_m``, ``pose_rmse_time_weighted_m``
        (with ``step_times``), ``pose_nees_mean`` (3 dof), the same prefixed ``dead_reckoning_`` (except
        NEES), ``pose_truth_steps``; (with landmark truth) ``landmark_rmse_m``,
        ``landmark_max_error_m``, ``landmark_errors_m`` (by id), ``landmarks_evaluated``; (with two or more
        of them) ``map_rotation_rad``, ``landmark_rmse_aligned_m``, ``pose_rmse_map_aligned_m`` (with pose
        truth).
    """
    status = result.status.cpu().numpy()
    nis = result.nis.detach().cpu().numpy()
    init = result.final.initialized[0].cpu().numpy()
    fused = status == FUSED
    out: dict[str, Any] = {
        "steps": log.num_steps,
        "measurements": log.num_measurements,
        "measurements_fused": int(fused.sum()),
        "measurements_initialized": int((status == INITIALIZED).sum()),
        "measurements_gated": int((status == GATED).sum()),
        "mean_nis": float(nis[fused].mean()) if fused.any() else None,
        "landmarks_total": log.num_landmarks,
        "landmarks_seen": int(init.sum()),
        "final_pose_cov_trace": float(result.pose_cov_trace[-1]),
    }
    rec = result.recoveries
    rec_steps = [] if rec is None else torch.nonzero(rec)[:, 0].tolist()
    out["recovery_triggers"] = 0 if rec is None else int(rec.sum())
    out["recovery_steps"] = rec_steps[:50]  # the first 50 steps at which the lost-lock rule fired
    lost = result.lost_lock
    out["lost_lock_detections"] = 0 if lost is None else int(lost.sum())
    out["lost_lock_steps"] = [] if lost is None else torch.nonzero(lost)[:, 0].tolist()[:50]
    out.update(
        trajectory_metrics(
            log,
            poses=result.poses.detach().cpu().numpy(),
            pose_covs=result.pose_covs.detach().cpu().numpy(),
            landmarks=result.final.landmarks[0].detach().cpu().numpy(),
            seen=init,
            dead_reckoning=result.dead_reckoning.detach().cpu().numpy(),
        )
    )
    if "pose_rmse_m" in out and "dead_reckoning_pose_rmse_m" in out:
        out["worse_than_dead_reckoning"] = bool(out["pose_rmse_m"] > out["dead_reckoning_pose_rmse_m"])
    return out


def _mean_nees(err: Tensor, cov: Tensor) -> float:
    """The mean pose NEES, NaN for a diverged estimate (a non-finite error or covariance, or one whose
    pseudo-inverse does not converge): undefined, which the leave-one-log-out search counts as bad."""
    if not (torch.isfinite(err).all() and torch.isfinite(cov).all()):
        return math.nan
    try:
        return float(nees(err, cov).mean())
    except torch.linalg.LinAlgError:
        return math.nan


def trajectory_metrics(
    log: SlamLog,
    *,
    poses: np.ndarray,
    pose_covs: np.ndarray | None,
    landmarks: np.ndarray,
    seen: np.ndarray,
    dead_reckoning: np.ndarray | None = None,
) -> dict[str, Any]:
    """The error metrics of any estimate of ``log`` against its truth (see :func:`replay_metrics`).

    Args:
        log: the log (its truth).
        poses: ``(T + 1, 3)`` estimated poses; pose_covs: ``(T + 1, 3, 3)`` their covariance, or ``None``
            (then no ``pose_nees_mean``).
        landmarks: ``(L, 2)`` estimated landmarks; seen: ``(L,)`` bool, which of them are estimated.
        dead_reckoning: ``(T + 1, 3)`` or ``None``: the ``dead_reckoning_`` keys.

    Returns:
        The truth-dependent keys of :func:`replay_metrics` (those whose truth is absent are omitted).
    """
    out: dict[str, Any] = {}
    if log.has_pose_truth:
        truth = log.true_poses
        ok = np.isfinite(truth).all(axis=1)
        out["pose_truth_steps"] = int(ok.sum())
        trajs = [("", poses)] + ([] if dead_reckoning is None else [("dead_reckoning_", dead_reckoning)])
        for prefix, traj in trajs:
            est = np.asarray(traj)[ok]
            pos = np.linalg.norm(est[:, :2] - truth[ok, :2], axis=1)
            head = wrap_angle(torch.as_tensor(est[:, 2] - truth[ok, 2])).numpy()
            out[f"{prefix}pose_rmse_m"] = float(np.sqrt(np.mean(pos**2)))
            out[f"{prefix}heading_rmse_rad"] = float(np.sqrt(np.mean(head**2)))
            out[f"{prefix}pose_mean_error_m"] = float(pos.mean())
            out[f"{prefix}pose_max_error_m"] = float(pos.max())
            out[f"{prefix}pose_final_error_m"] = float(pos[-1])
            if log.step_times is not None and ok.sum() > 1:  # steps are not evenly spaced in time
                t = log.step_times[ok]
                mean_sq = np.sum(0.5 * (pos[1:] ** 2 + pos[:-1] ** 2) * np.diff(t)) / (t[-1] - t[0])
                out[f"{prefix}pose_rmse_time_weighted_m"] = float(np.sqrt(mean_sq))
        if pose_covs is not None:
            # pose NEES with the estimator's own covariance: ~3 for a consistent estimator
            est = torch.as_tensor(np.asarray(poses)[ok], dtype=torch.float64)
            err = pose_errors(torch.as_tensor(truth[ok], dtype=torch.float64), est)
            cov = torch.as_tensor(np.asarray(pose_covs)[ok], dtype=torch.float64)
            out["pose_nees_mean"] = _mean_nees(err, cov)
    if log.has_landmark_truth:
        ok = np.asarray(seen, dtype=bool) & np.isfinite(log.true_landmarks).all(axis=1)
        errs = np.linalg.norm(np.asarray(landmarks) - log.true_landmarks, axis=1)
        out["landmarks_evaluated"] = int(ok.sum())
        if ok.any():
            out["landmark_rmse_m"] = float(np.sqrt(np.mean(errs[ok] ** 2)))
            out["landmark_max_error_m"] = float(errs[ok].max())
        else:
            out["landmark_rmse_m"] = None
            out["landmark_max_error_m"] = None
        out["landmark_errors_m"] = {str(int(i)): float(e) for i, e, s in zip(log.landmark_ids, errs, ok) if s}
        finite = np.isfinite(np.asarray(landmarks)[ok]).all() and np.isfinite(np.asarray(poses)).all()
        if ok.sum() >= 2 and finite:  # the error left after the rigid transform that best aligns the map
            fit = align_points(np.asarray(landmarks)[ok], log.true_landmarks[ok])
            moved = fit.apply(np.asarray(landmarks)[ok]) - log.true_landmarks[ok]
            out["map_rotation_rad"] = fit.rotation
            out["landmark_rmse_aligned_m"] = float(np.sqrt(np.mean(np.sum(moved**2, axis=1))))
            if log.has_pose_truth:
                sel = np.isfinite(log.true_poses).all(axis=1)
                pos = fit.apply(np.asarray(poses)[sel, :2]) - log.true_poses[sel, :2]
                out["pose_rmse_map_aligned_m"] = float(np.sqrt(np.mean(np.sum(pos**2, axis=1))))
    return out
