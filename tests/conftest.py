"""Shared fixtures: a seeded simulator of the true robot, its odometry and its range-bearing measurements.

Every tensor is built with an explicit dtype; the global default dtype is never changed.
"""

from __future__ import annotations

import logging
import math
import runpy
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import NamedTuple

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig
from torch import Tensor

from torchslam import MotionModel, RangeBearingSensor

# small tensors gain nothing from intra-op threads, and `-n auto` already runs one worker per core; a
# test that measures threads sets its own (tests/test_ekf_ext.py, tests/test_benchmarks.py)
torch.set_num_threads(1)


class Drive(NamedTuple):
    """A simulated run of ``T`` steps for ``B`` robots.

    Attributes:
        controls: ``(T, B, 2)`` commanded odometry ``u_k`` (what the filter is told).
        poses: ``(T + 1, B, 3)`` true poses; ``poses[0]`` is the start, ``poses[k]`` is reached by ``u_k``.
        z: ``(T, B, L, 2)`` noisy range-bearing measurements taken at ``poses[k + 1]``.
        visible: ``(T, B, L)`` bool, from the true pose.
    """

    controls: Tensor
    poses: Tensor
    z: Tensor
    visible: Tensor


def _simulate(
    motion: MotionModel,
    sensor: RangeBearingSensor,
    landmarks: Tensor,
    start: Tensor,
    steps: int,
    gen: torch.Generator,
    controls: Tensor | None = None,
    centre: tuple[float, float] = (0.0, 0.0),
    radius: float = 4.0,  # [m] the random drive steers back towards ``centre`` outside this radius
) -> Drive:
    """Simulate ``steps`` noisy motions and measurements; ``controls (T, B, 2)`` or a random drive."""
    dtype = start.dtype
    B = start.shape[0]
    L = landmarks.shape[1]
    pose = start
    us, poses, zs, vis = [], [pose], [], []
    for k in range(steps):
        if controls is None:
            d_trans = 0.1 + 0.2 * torch.rand(B, generator=gen, dtype=dtype)  # [m]
            to_c = torch.atan2(centre[1] - pose[:, 1], centre[0] - pose[:, 0]) - pose[:, 2]
            to_c = torch.atan2(torch.sin(to_c), torch.cos(to_c))
            far = (pose[:, :2] - pose.new_tensor(centre)).norm(dim=-1) > radius
            wander = 0.3 * (2.0 * torch.rand(B, generator=gen, dtype=dtype) - 1.0)  # [rad]
            d_theta = torch.where(far, (0.5 * to_c).clamp(-0.4, 0.4), wander)
            u = torch.stack((d_trans, d_theta), dim=-1)
        else:
            u = controls[k]
        eps_m = torch.randn(B, 2, generator=gen, dtype=dtype)
        pose, _ = motion.sample(pose, u, eps_m)
        eps_z = torch.randn(B, L, 2, generator=gen, dtype=dtype)
        zs.append(sensor.sample(pose, landmarks, eps_z))
        vis.append(sensor.visible(pose, landmarks))
        us.append(u)
        poses.append(pose)
    return Drive(torch.stack(us), torch.stack(poses), torch.stack(zs), torch.stack(vis))


@pytest.fixture
def simulate() -> Callable[..., Drive]:
    """The seeded simulator :func:`_simulate` (randomness only through the caller's generator)."""
    return _simulate


@pytest.fixture
def ring_landmarks() -> Callable[[int, int, torch.dtype], Tensor]:
    """``(B, L, 2)`` landmarks on a ring of radius 3 m (same map in every batch element)."""

    def make(B: int, L: int, dtype: torch.dtype) -> Tensor:
        ang = torch.arange(L, dtype=dtype) * (2 * math.pi / L)
        lm = 3.0 * torch.stack((torch.cos(ang), torch.sin(ang)), dim=-1)  # [m]
        return lm.expand(B, L, 2).clone()

    return make


CONF = Path(__file__).resolve().parents[1] / "conf"


def _compose(config_name: str, overrides: list[str] | tuple[str, ...] = ()) -> DictConfig:
    """``conf/<config_name>.yaml`` composed with ``overrides``, as the script's ``@hydra.main`` would
    (without the ``hydra`` node); every schema registered first."""
    from torchslam.config import evaluate, gradient, ppo, psdp, replay, tools, tune

    tools.register()
    ppo.register()
    tune.register()
    gradient.register()
    psdp.register()
    evaluate.register()
    replay.register()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name=config_name, overrides=list(overrides))


@pytest.fixture(scope="session")
def compose_config() -> Callable[..., DictConfig]:
    """Compose a script's config in-process: ``compose_config("psdp", ["horizon=2"])``."""
    return _compose


ROOT = CONF.parent


def _run_script(path: str | Path, argv: Sequence[str] = ()) -> int:
    """Run the script ``path`` (relative to the repository root) in this process as its command line
    would, ``python <path> <argv...>``: its ``if __name__ == "__main__":`` block with ``sys.argv`` set, so
    a Hydra script refuses a bad choice, composes, runs and exits as launched. Returns the exit status;
    its stdout and stderr go to the test's ``capsys``. Hydra's global state and the logging handlers
    its job installs are reset afterwards, so the next test composes and logs as before."""
    from hydra.core.global_hydra import GlobalHydra

    root, handlers, level = logging.getLogger(), logging.getLogger().handlers[:], logging.getLogger().level
    argv_before = sys.argv
    sys.argv = [str(ROOT / path), *argv]
    try:
        runpy.run_path(str(ROOT / path), run_name="__main__")
        status = 0
    except SystemExit as e:
        status = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
        if isinstance(e.code, str):  # SystemExit("error: ...") prints its message, as the interpreter does
            print(e.code, file=sys.stderr)
    finally:
        sys.argv = argv_before
        GlobalHydra.instance().clear()
        for h in root.handlers:
            if h not in handlers:
                h.close()
        root.handlers[:] = handlers
        root.setLevel(level)
    return status


@pytest.fixture
def run_script() -> Callable[..., int]:
    """Run a script in-process: ``run_script("train/psdp.py", ["psdp.m1=-5"])`` -> its exit status, with
    stdout and stderr in ``capsys``. For refusals and small runs; one subprocess run per script stays in
    its test file (the interpreter, the working directory and the exit status as a user sees them)."""
    return _run_script
