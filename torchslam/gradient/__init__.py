"""A neural spline policy trained by backpropagating the simulated return through the simulator.

======================  ===================================================================================
:mod:`.learner`         :class:`GradientLearner`: the algorithm (the equations are in its docstring), and
                        :class:`TrainerState`, what a resumed run continues from
:mod:`.estimators`      the two gradient estimators: pathwise (:func:`episode_return` in the training
                        simulator) and zeroth order (:func:`zeroth_order_gradient`)
:mod:`.settings`        :class:`GradientSettings`: every value checked, the schedule and the cost
:mod:`.distill`         :func:`distill_policy`: the warm start fitted to a PSDP policy's decisions
======================  ===================================================================================

The trainer state's files (``policy/trainer_state.npz``) are the run directory's:
:func:`torchslam.runs.state_arrays`, :meth:`torchslam.runs.TrainingRun.record_trainer_state`.
"""

from .distill import HOLDOUT_STATES, DistillSettings, action_error, distill_policy
from .estimators import (
    PolicyStep,
    ZerothOrder,
    episode_return,
    paired_gain,
    training_simulator,
    zeroth_order_gradient,
)
from .learner import GradientLearner, TrainerState
from .settings import ESTIMATORS, SHAPINGS, GradientSettings

__all__ = [
    "ESTIMATORS",
    "HOLDOUT_STATES",
    "SHAPINGS",
    "DistillSettings",
    "GradientLearner",
    "GradientSettings",
    "PolicyStep",
    "TrainerState",
    "ZerothOrder",
    "action_error",
    "distill_policy",
    "episode_return",
    "paired_gain",
    "training_simulator",
    "zeroth_order_gradient",
]
