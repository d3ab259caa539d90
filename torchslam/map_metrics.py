"""Map uncertainty and map error of a belief: over all ``n`` landmarks (the paper's), or over the mapped ones.

The paper's state ``xi = (x, y, theta, x_1, y_1, ..., x_n, y_n)`` (Kollar & Roy, Sec. II) holds every
landmark from the start, so its map uncertainty (trace of the map covariance) and map sum-squared error
are over all ``n``. Our filter keeps one slot per landmark too, but leaves it empty until first sight
(:attr:`torchslam.types.Belief.initialized`; the slot's rows of the covariance are zero). Here an empty
slot counts as the world's prior (:func:`torchslam.world.landmark_prior`), as the paper's slot would:
estimate at the centre ``(c, c)``, variance ``v`` per axis. With ``I_j = 1`` where landmark ``j`` is
initialised, ``Sigma_jj`` its ``2 x 2`` marginal covariance, ``m_j`` its estimate and ``l_j`` its truth:

.. math::

    \\mathrm{map\\_trace} = \\sum_{j=1}^{n} I_j \\, \\mathrm{tr}\\,\\Sigma_{jj} + (1 - I_j)\\, 2 v,
    \\qquad
    \\mathrm{map\\_sse} = \\sum_{j=1}^{n} I_j \\, \\lVert m_j - l_j \\rVert^2
        + (1 - I_j)\\, \\lVert (c, c) - l_j \\rVert^2,

    \\mathrm{map\\_trace\\_mapped} = \\sum_{j} I_j \\, \\mathrm{tr}\\,\\Sigma_{jj}, \\qquad
    \\mathrm{map\\_sse\\_mapped} = \\sum_{j} I_j \\, \\lVert m_j - l_j \\rVert^2 .

The ``*_mapped`` variants (an empty slot adds zero) are the project's earlier definitions (docs/evaluation.md);
they stay so that earlier numbers remain reproducible. All four are ``(B,)`` [m^2], differentiable, in the
belief's dtype and device. Numerical core only: the world size is a plain argument.
"""

from __future__ import annotations

import torch
from torch import Tensor

from .ekf import landmark_errors
from .types import LANDMARK_DIM, POSE_DIM, Belief, Landmarks
from .world import landmark_prior


def _map_variances(belief: Belief) -> tuple[Tensor, Tensor]:
    """``(B, 2L)`` diagonal of the map block and ``(B, 2L)`` bool, its landmark is initialised."""
    var = torch.diagonal(belief.cov, dim1=-2, dim2=-1)[:, POSE_DIM:]
    return var, belief.initialized.repeat_interleave(LANDMARK_DIM, dim=-1)


def _check_landmarks(belief: Belief, landmarks: Landmarks) -> None:
    want = (belief.mean.shape[0], belief.num_landmarks, LANDMARK_DIM)
    if tuple(landmarks.shape) != want:
        raise ValueError(f"landmarks: expected shape (B, L, 2) = {want}, got {tuple(landmarks.shape)}")


def map_trace_mapped(belief: Belief) -> Tensor:
    """``(B,)`` trace of the map covariance over the initialised landmarks [m^2] (module docstring)."""
    var, init = _map_variances(belief)
    return torch.where(init, var, torch.zeros_like(var)).sum(-1)


def map_trace(belief: Belief, *, size: float) -> Tensor:
    """``(B,)`` trace of the map covariance over all ``n`` landmarks [m^2]; an uninitialised landmark adds
    the prior trace ``2 size^2 / 12`` (module docstring).

    Args:
        belief: ``L`` landmark slots, ``(B, 3 + 2L)`` mean and ``(B, 3 + 2L, 3 + 2L)`` covariance.
        size: side of the square world the landmarks are uniform over [m].
    """
    _, v = landmark_prior(size)
    var, init = _map_variances(belief)
    return torch.where(init, var, torch.full_like(var, v)).sum(-1)


def map_sse_mapped(belief: Belief, landmarks: Landmarks) -> Tensor:
    """``(B,)`` sum of squared position errors of the initialised landmark estimates [m^2].

    Args:
        landmarks: ``(B, L, 2)`` true positions [m].
    """
    _check_landmarks(belief, landmarks)
    return landmark_errors(belief, landmarks).sum(-1)


def map_sse(belief: Belief, landmarks: Landmarks, *, size: float) -> Tensor:
    """``(B,)`` sum of squared position errors over all ``n`` landmarks [m^2]; an uninitialised landmark's
    estimate is the world centre ``(size / 2, size / 2)`` (module docstring).

    Args:
        landmarks: ``(B, L, 2)`` true positions [m].
        size: side of the square world [m].
    """
    _check_landmarks(belief, landmarks)
    c, _ = landmark_prior(size)
    est = torch.where(belief.initialized[..., None], belief.landmarks, torch.full_like(landmarks, c))
    return (est - landmarks).square().sum(-1).sum(-1)
