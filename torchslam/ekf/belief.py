"""The filter's belief and its update diagnostics: :func:`initial_belief`, :class:`UpdateInfo`,
:func:`landmark_errors`, and the two small matrix helpers every update path uses (:func:`symmetrize`,
:func:`inv2x2`). State layout and blocks: :mod:`torchslam.types`.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor

from ..types import LANDMARK_DIM, POSE_DIM, Belief, Landmarks, Pose

__all__ = ["UpdateInfo", "initial_belief", "inv2x2", "landmark_errors", "symmetrize"]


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


def landmark_errors(belief: Belief, landmarks: Landmarks) -> Tensor:
    """``(B, L)`` squared position error of each initialised landmark estimate (zero if not initialised)."""
    err = (belief.landmarks - landmarks).square().sum(-1)
    return torch.where(belief.initialized, err, torch.zeros_like(err))
