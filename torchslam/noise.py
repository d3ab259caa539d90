"""Sources of the standard-normal draws that drive a rollout.

The simulator never calls ``torch.randn`` itself: it asks a noise source for the draws of each control
step, so that the caller decides what is shared. Per step a source returns

* ``motion``: ``(B, 2)`` standard normals for (d_trans, d_theta) (eqs. 5-6),
* ``sensor``: ``(B, L, 2)`` standard normals for (range, bearing) of every landmark slot.

:class:`GroupedNoise` gives *common random numbers*: batch elements with the same group id (e.g. all the
actions tried from one PSDP start state, or the learned and the hand controller on one test trial) get
identical draws at every step, and different groups get independent ones. :class:`FixedNoise` replays
pre-drawn tensors, which is what "realised noise held fixed" means for gradients. :func:`derive_seed`
keys every stream by a tuple of plain values (step, chunk, leg, ...), never by a running stream.
"""

from __future__ import annotations

import hashlib
from typing import Protocol

import torch
from torch import Tensor


def derive_seed(*parts: object) -> int:
    """A 63-bit seed from a tuple of plain values (stable across runs and platforms)."""
    digest = hashlib.sha256(repr(parts).encode()).digest()
    return int.from_bytes(digest[:8], "little") >> 1


class NoiseSource(Protocol):
    def draw(self, num_landmarks: int, *, dtype: torch.dtype, device: torch.device) -> tuple[Tensor, Tensor]:
        """Draws for the next control step: ``(B, 2)`` motion and ``(B, L, 2)`` sensor normals."""
        ...


class GroupedNoise:
    """Common random numbers within groups, independent across groups.

    Args:
        groups: ``(B,)`` long group id of every batch element, in ``[0, num_groups)``.
        generator: the stream; its state advances by one ``(num_groups, 2 + 2L)`` draw per step.
        num_groups: number of groups (default ``groups.max() + 1``).

    Example:
        >>> import torch
        >>> src = GroupedNoise(torch.tensor([0, 0, 1]), torch.Generator().manual_seed(0))
        >>> m, s = src.draw(4, dtype=torch.float64, device=torch.device("cpu"))
        >>> bool((m[0] == m[1]).all()), bool((m[0] == m[2]).all())
        (True, False)
    """

    def __init__(self, groups: Tensor, generator: torch.Generator, num_groups: int | None = None) -> None:
        self.groups = groups.long()
        self.generator = generator
        self.num_groups = int(groups.max()) + 1 if num_groups is None else int(num_groups)

    @classmethod
    def independent(cls, batch: int, seed: int, device: torch.device | str = "cpu") -> GroupedNoise:
        """Every element its own group, stream seeded by ``seed``."""
        gen = torch.Generator(device=device).manual_seed(int(seed))
        return cls(torch.arange(batch, device=device), gen, batch)

    def draw(self, num_landmarks: int, *, dtype: torch.dtype, device: torch.device) -> tuple[Tensor, Tensor]:
        eps = torch.randn(
            self.num_groups,
            2 + 2 * num_landmarks,
            generator=self.generator,
            dtype=dtype,
            device=self.generator.device,
        ).to(device)
        eps = eps[self.groups.to(device)]
        return eps[:, :2], eps[:, 2:].reshape(eps.shape[0], num_landmarks, 2)


class FixedNoise:
    """Replays pre-drawn normals; raises when a rollout needs more steps than were drawn.

    Args:
        motion: ``(K, B, 2)``.
        sensor: ``(K, B, L, 2)``.
    """

    def __init__(self, motion: Tensor, sensor: Tensor) -> None:
        if motion.shape[:2] != sensor.shape[:2]:
            raise ValueError(
                f"sensor: leading dims {tuple(sensor.shape[:2])} != motion {tuple(motion.shape[:2])}"
            )
        self.motion, self.sensor, self.k = motion, sensor, 0

    @classmethod
    def sample(
        cls,
        steps: int,
        batch: int,
        num_landmarks: int,
        *,
        seed: int,
        dtype: torch.dtype = torch.float64,
        scale: float = 1.0,
    ) -> FixedNoise:
        g = torch.Generator().manual_seed(int(seed))
        m = scale * torch.randn(steps, batch, 2, generator=g, dtype=dtype)
        s = scale * torch.randn(steps, batch, num_landmarks, 2, generator=g, dtype=dtype)
        return cls(m, s)

    def reset(self) -> FixedNoise:
        self.k = 0
        return self

    def draw(self, num_landmarks: int, *, dtype: torch.dtype, device: torch.device) -> tuple[Tensor, Tensor]:
        if self.k >= self.motion.shape[0]:
            raise RuntimeError(f"FixedNoise: exhausted after {self.k} steps")
        m, s = self.motion[self.k], self.sensor[self.k]
        self.k += 1
        return m.to(dtype=dtype, device=device), s.to(dtype=dtype, device=device)
