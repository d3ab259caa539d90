"""The former path of :mod:`torchslam.replay.smoother`, kept so that ``import torchslam.smoother`` still works."""

from .replay.smoother import *  # noqa: F403
from .replay.smoother import __all__  # noqa: F401
