"""The runtime non-stationary policy ``pi_1..pi_T``: one per-step classifier per leg over a fixed action set.

PSDP (:mod:`torchslam.psdp`) learns it, :func:`torchslam.runs.load_policy` reads it from a run
directory, and :func:`torchslam.episodes.run_episodes` drives legs with it. ``pi_t`` sees the features of
:func:`torchslam.mdp.waypoint_features` (the robot-frame range and bearing of the next ``K`` waypoints
from the estimated pose; a step with ``input_width`` reads only its leading columns, the waypoints still
to come) and returns an index into the ``(A, 3)`` action set.
"""

from __future__ import annotations

from collections.abc import Sequence

from torch import Tensor

from ..mdp import waypoint_features
from ..types import Belief
from .base import Classifier, step_action, step_features


class Policy:
    """A non-stationary policy ``pi_1..pi_T`` over a fixed action set.

    Args:
        classifiers: ``T`` classifiers; ``classifiers[t - 1]`` is ``pi_t``.
        actions: ``(A, 3)`` the action set the labels index (``(0, 3)`` for a policy of continuous steps).
        window: ``K``, the waypoints every ``pi_t`` sees (default ``T``: PSDP's policies see the next
            ``horizon`` waypoints).
    """

    def __init__(self, classifiers: Sequence[Classifier], actions: Tensor, window: int | None = None) -> None:
        self.classifiers = list(classifiers)
        self.actions = actions
        self.window = self.horizon if window is None else int(window)

    @property
    def horizon(self) -> int:
        return len(self.classifiers)

    def labels(self, t: int, pose: Tensor, waypoints: Tensor) -> Tensor:
        """``(B,)`` action labels of ``pi_t`` (1-based ``t``) for estimated poses ``(B, 3)`` and the next
        ``K = window`` waypoints ``(B, K, 2)``.

        Raises:
            ValueError: ``t`` outside ``1..T``, shapes other than these, or a continuous step.
        """
        clf = self._check(t, pose, waypoints)
        if getattr(clf, "continuous", False):
            raise ValueError(f"t: pi_{t} is a continuous step ({clf.kind}): it has actions, not labels")
        return clf.predict_torch(step_features(clf, waypoint_features(pose, waypoints)))

    def _check(self, t: int, pose: Tensor, waypoints: Tensor):
        """``pi_t`` after checking ``t`` and the shapes (:meth:`labels`)."""
        T = self.horizon
        if isinstance(t, bool) or not isinstance(t, int) or not 1 <= t <= T:
            raise ValueError(f"t: must be an integer step in 1..{T} (this policy has {T} steps), got {t!r}")
        if pose.dim() != 2 or pose.shape[-1] != 3:
            raise ValueError(f"pose: want (B, 3) estimated poses, got {tuple(pose.shape)}")
        if waypoints.shape != (pose.shape[0], self.window, 2):
            raise ValueError(
                f"waypoints: want (B, K, 2) = ({pose.shape[0]}, {self.window}, 2), the next K waypoints, "
                f"got {tuple(waypoints.shape)}"
            )
        return self.classifiers[t - 1]

    def decide(self, t: int, belief: Belief, waypoints: Tensor) -> Tensor:
        """``(B, 3)`` actions of ``pi_t`` given the whole belief (what an episode calls): :meth:`act` on
        the estimated pose; deciders that simulate from the belief (:mod:`torchslam.refine`) override it."""
        return self.act(t, belief.pose, waypoints)

    def act(self, t: int, pose: Tensor, waypoints: Tensor) -> Tensor:
        """``(B, 3)`` spline actions of ``pi_t`` (arguments as :meth:`labels`)."""
        clf = self._check(t, pose, waypoints)
        return step_action(clf, waypoint_features(pose, waypoints), self.actions, dtype=pose.dtype)
