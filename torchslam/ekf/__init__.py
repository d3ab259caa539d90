"""Batched EKF-SLAM with range-bearing landmarks (Kollar & Roy Sec. II; Thrun et al., Probabilistic
Robotics, Ch. 10): :class:`EKFSLAM`, one ``torch.nn.Module`` with three update paths.

======================  ===================================================================================
:mod:`.filter`          :class:`EKFSLAM`: the time-index convention, predict, the sequential update (the
                        reference), initialisation on first sight, gating
:mod:`.joint`           ``update="joint"``: every visible landmark of a step in one stacked update
:mod:`.invariant`       ``error="invariant"``: the right-invariant error's transport, the exponential retraction
:mod:`.compiled`        ``backend="auto"/"cpp"``: when a call may use the C++ loops, and the calls into them
:mod:`.belief`          :func:`initial_belief`, :class:`UpdateInfo`, :func:`landmark_errors`, helpers
======================  ===================================================================================

The filter's public names import from here as before (``from torchslam.ekf import EKFSLAM, ERRORS,
initial_belief``).
"""

from .belief import UpdateInfo, initial_belief, inv2x2, landmark_errors, symmetrize
from .filter import BACKENDS, EKFSLAM, ERRORS, RETRACTIONS, UPDATE_MODES

__all__ = [
    "BACKENDS",
    "ERRORS",
    "RETRACTIONS",
    "UPDATE_MODES",
    "EKFSLAM",
    "UpdateInfo",
    "initial_belief",
    "inv2x2",
    "landmark_errors",
    "symmetrize",
]
