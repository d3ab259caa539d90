"""Small geometric helpers shared by the models: angle wrapping and planar rotations."""

from __future__ import annotations

import torch
from torch import Tensor


def wrap_angle(angle: Tensor) -> Tensor:
    """Wrap angles to ``(-pi, pi]`` smoothly: ``atan2(sin a, cos a)`` has derivative 1 everywhere.

    Args:
        angle: any shape [rad].

    Returns:
        Same shape [rad].
    """
    return torch.atan2(torch.sin(angle), torch.cos(angle))
