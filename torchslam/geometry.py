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


def check_shape(name: str, tensor: Tensor, shape: tuple[int | None, ...]) -> None:
    """Raise ``ValueError`` naming ``name`` unless ``tensor.shape`` matches ``shape`` (None = any)."""
    ok = tensor.dim() == len(shape) and all(s is None or s == t for s, t in zip(shape, tensor.shape))
    if not ok:
        want = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{name}: expected shape {want}, got {tuple(tensor.shape)}")
