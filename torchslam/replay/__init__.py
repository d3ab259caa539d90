"""Replay of recorded logs: the filter on real data, its metrics, and choosing its settings across logs.

======================  ===================================================================================
:mod:`.engine`          the replay through EKF-SLAM with known data association (:func:`replay`,
                        :func:`replay_batch`; the heading-bias state, the lost-lock rule)
:mod:`.metrics`         errors against the log's truth (:func:`replay_metrics`, :func:`trajectory_metrics`)
:mod:`.tuning`          the search space of replay settings, batched scoring, the selection rule
:mod:`.nested`          nested leave-one-log-out: structure and values chosen inside each fold
:mod:`.lolo`            leave-one-log-out over MRCLAM logs: the protocol, merging and reusing runs, tables
:mod:`.smoother`        the GTSAM batch smoother, the offline reference (optional ``gtsam`` extra)
======================  ===================================================================================

The engine's and the metrics' names are importable from here (``from torchslam.replay import replay,
replay_metrics``); the others from their modules. The former module paths ``torchslam.replay_tuning``,
``torchslam.replay_nested`` and ``torchslam.smoother`` still import.
"""

from .engine import (
    FUSED,
    GATED,
    INITIALIZED,
    LOST_LOCK_RUN,
    HeadingBias,
    Recovery,
    ReplayResult,
    replay,
    replay_batch,
)
from .metrics import replay_metrics, trajectory_metrics

__all__ = [
    "FUSED",
    "GATED",
    "INITIALIZED",
    "LOST_LOCK_RUN",
    "HeadingBias",
    "Recovery",
    "ReplayResult",
    "replay",
    "replay_batch",
    "replay_metrics",
    "trajectory_metrics",
]
