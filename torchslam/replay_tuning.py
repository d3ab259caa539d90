"""The former path of :mod:`torchslam.replay.tuning`, kept so that ``import torchslam.replay_tuning`` still works."""

from .replay.tuning import *  # noqa: F403
from .replay.tuning import __all__  # noqa: F401
