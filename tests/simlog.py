"""A simulated recorded log for the replay tests: the package's own noisy models drive a robot through given
odometry among landmarks and record every visible landmark's reading at every step."""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from torchslam import MotionModel, RangeBearingSensor
from torchslam.datasets import SlamLog


def record_log(
    motion: MotionModel,
    sensor: RangeBearingSensor,
    landmarks: Tensor,
    controls: Tensor,
    pose: Tensor,
    g: torch.Generator,
    *,
    dt: float,
    initial_cov: float,
    landmark_ids: np.ndarray,
    drift: Tensor | None = None,
    source: str = "<memory>",
) -> SlamLog:
    """Drive ``pose (1, 3)`` through ``controls (T, 2)`` among ``landmarks (1, L, 2)`` and log it.

    Per step the motion noise is drawn before the readings' (``randn`` from ``g``); ``drift (1, 2)``, if
    given, is added to every executed command but not to the logged odometry. ``initial_cov``: the
    variance of each of the logged initial pose's three components.
    """
    T, L = controls.shape[0], landmarks.shape[1]
    poses, steps, slots, zs = [pose], [], [], []
    for t in range(T + 1):
        if t > 0:
            u = controls[t - 1 : t] if drift is None else controls[t - 1 : t] + drift
            pose, _ = motion.sample(pose, u, torch.randn(1, 2, generator=g, dtype=pose.dtype))
            poses.append(pose)
        vis = sensor.visible(pose, landmarks)[0]
        z = sensor.sample(pose, landmarks, torch.randn(1, L, 2, generator=g, dtype=pose.dtype))[0]
        for j in torch.nonzero(vis)[:, 0].tolist():
            steps.append(t)
            slots.append(j)
            zs.append(z[j].tolist())
    z = np.asarray(zs)
    return SlamLog(
        initial_pose=poses[0][0].numpy(),
        initial_cov=np.diag([initial_cov] * 3),
        controls=controls.numpy(),
        meas_step=np.asarray(steps),
        meas_landmark=np.asarray(slots),
        meas_range=z[:, 0],
        meas_bearing=z[:, 1],
        landmark_ids=landmark_ids,
        step_times=dt * np.arange(T + 1),
        true_poses=torch.cat(poses).numpy(),
        true_landmarks=landmarks[0].numpy(),
        source=source,
    )
