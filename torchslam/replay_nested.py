"""The former path of :mod:`torchslam.replay.nested`, kept so that ``import torchslam.replay_nested`` still works."""

from .replay.nested import *  # noqa: F403
from .replay.nested import __all__  # noqa: F401
