"""A neural spline policy trained by backpropagating the simulated return through the simulator.

======================  ===================================================================================
:mod:`.learner`         :class:`GradientLearner`: the algorithm (the equations are in its docstring), and
                        :class:`TrainerState`, what a resumed run continues from
:mod:`.estimators`      the two gradient estimators: pathwise (:func:`episode_return` in the training
                        simulator) and zeroth order (:func:`zeroth_order_gradient`)
:mod:`.settings`        :class:`GradientSettings`: every value checked, the schedule and the cost
======================  ===================================================================================

The trainer state's files (``policy/trainer_state.npz``) are the run directory's:
:func:`torchslam.runs.state_arrays`, :meth:`torchslam.runs.TrainingRun.record_trainer_state`.
"""

from .estimators import ZerothOrder, episode_return, training_simulator, zeroth_order_gradient
from .learner import GradientLearner, TrainerState
from .settings import ESTIMATORS, SHAPINGS, GradientSettings

__all__ = [
    "ESTIMATORS",
    "SHAPINGS",
    "GradientLearner",
    "GradientSettings",
    "TrainerState",
    "ZerothOrder",
    "episode_return",
    "training_simulator",
    "zeroth_order_gradient",
]
