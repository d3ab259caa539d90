"""torchslam: batched, differentiable EKF-SLAM simulation for learning SLAM-friendly trajectories.

Reimplements Kollar & Roy, "Using Reinforcement Learning to Improve Exploration Trajectories for Error
Minimization" (ICRA 2006).
"""

from .ekf import EKFSLAM, UpdateInfo, initial_belief, landmark_errors, symmetrize
from .motion import MotionModel
from .sensor import RangeBearingSensor
from .types import Belief

__version__ = "0.1.0"

__all__ = [
    "EKFSLAM",
    "Belief",
    "MotionModel",
    "RangeBearingSensor",
    "UpdateInfo",
    "initial_belief",
    "landmark_errors",
    "symmetrize",
    "__version__",
]
