"""torchslam: batched, differentiable EKF-SLAM simulation for learning SLAM-friendly trajectories.

Reimplements Kollar & Roy, "Using Reinforcement Learning to Improve Exploration Trajectories for Error
Minimization" (ICRA 2006).
"""

from .ekf import EKFSLAM, UpdateInfo, initial_belief, landmark_errors, symmetrize
from .motion import MotionModel
from .sensor import RangeBearingSensor
from .types import Belief


def load_policy(run_dir, device: str = "cpu", dtype=None):
    """Load the learned policy of a PSDP run directory (see :func:`torchslam.runs.load_policy`)."""
    import torch

    from .runs import load_policy as _load

    return _load(run_dir, device=device, dtype=torch.float32 if dtype is None else dtype)


__version__ = "0.1.0"

__all__ = [
    "EKFSLAM",
    "Belief",
    "MotionModel",
    "RangeBearingSensor",
    "UpdateInfo",
    "initial_belief",
    "landmark_errors",
    "load_policy",
    "symmetrize",
    "__version__",
]
