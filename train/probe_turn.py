"""Filter consistency of the hand controller's point turn: rate-limited vs one odometry command.

    python train/probe_turn.py trials=2000 landmarks=[0,10] angles=[0.3,1,2,3]
    python train/probe_turn.py noise.sigma_theta=0.1 sensor.max_range=10

One leg per trial: the hand controller turns by ``phi`` and drives ``leg`` (10 m), from the middle of
the world, with the noise, sensor, controller and filter groups of ``conf/probe_turn.yaml`` (the
repository defaults; any key can be overridden). Each trial draws its own landmarks (uniform, the same
for both modes) and both modes share the noise stream. For each ``(landmarks, phi)`` it reports the
median and mean final pose-covariance trace, the fraction of trials where the single command ends with
the *lower* trace, the true position MSE, and the mean pose NEES (3 for a consistent filter; Bar-Shalom,
Li & Kirubarajan 2001, Sec. 5.4): a Markdown table on stdout and ``probe_turn.json`` in the Hydra run
directory (``logs/probe_turn/<date>_<time>``).
"""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path
from typing import Any

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from torchslam import initial_belief
from torchslam.config import build, cli, tools
from torchslam.config.sim import GROUPS
from torchslam.consistency import nees, pose_errors
from torchslam.noise import GroupedNoise
from torchslam.policy.io import atomic_write_json
from torchslam.types import POSE_DIM

F64 = torch.float64
SIM = ("noise", "sensor", "controller", "filter")  # the simulator groups of the probe
tools.register()


def probe(
    trials: int,
    num_landmarks: int,
    phi: float,
    seed: int,
    leg: float = 10.0,
    *,
    groups: dict[str, Any] | None = None,
    size: float = 35.0,
) -> dict[str, float]:
    """Both hand-turn modes on the same ``trials`` legs in a ``size`` world; returns the reported
    statistics. ``groups``: the ``noise``, ``sensor``, ``controller``, ``filter`` schema dataclasses
    (default: the repository defaults)."""
    groups = {name: GROUPS[name]() for name in SIM} if groups is None else groups
    pose = torch.zeros(trials, 3, dtype=F64)
    pose[:, :2] = 0.5 * size
    goal = pose[:, :2] + leg * torch.tensor([math.cos(phi), math.sin(phi)], dtype=F64)
    g = torch.Generator().manual_seed(seed)
    landmarks = torch.rand(trials, num_landmarks, 2, generator=g, dtype=F64) * size
    P0 = build.pose_cov(groups["filter"])
    out: dict[str, float] = {}
    for mode in ("rate", "single"):
        controller = dataclasses.replace(groups["controller"], hand_turn=mode)
        sim = build.simulator(**{**{k: groups[k] for k in SIM}, "controller": controller})
        res = sim.leg(
            true_pose=pose,
            belief=initial_belief(pose, P0, num_landmarks),
            landmarks=landmarks,
            goal=goal,
            action=None,
            noise=GroupedNoise.independent(trials, seed + 1),
        )
        err = pose_errors(res.true_pose, res.belief.mean[:, :POSE_DIM])
        e2 = nees(err, res.belief.cov[:, :POSE_DIM, :POSE_DIM])
        out[f"{mode}_trace"] = res.pose_trace
        out[f"{mode}_trace_median"] = float(res.pose_trace.median())
        out[f"{mode}_trace_mean"] = float(res.pose_trace.mean())
        out[f"{mode}_pos_mse"] = float(err[:, :2].square().sum(-1).mean())
        out[f"{mode}_nees"] = float(e2.mean())
    out["single_lower_fraction"] = float((out.pop("single_trace") < out.pop("rate_trace")).double().mean())
    return out


COLUMNS = (
    "rate_trace_median single_trace_median rate_trace_mean single_trace_mean single_lower_fraction "
    "rate_pos_mse single_pos_mse rate_nees single_nees"
).split()


def probe_all(cfg: DictConfig) -> list[dict[str, float]]:
    """Every ``(landmarks, angle)`` of ``cfg``; one row each."""
    c = OmegaConf.to_object(cfg)
    if not (isinstance(c.trials, int) and c.trials >= 1):
        raise build.ConfigError(f"trials: must be an integer >= 1, got {c.trials}")
    if any(L < 0 for L in c.landmarks):
        raise build.ConfigError(f"landmarks: must be counts >= 0, got {c.landmarks}")
    size = build.world_settings(c.world).size
    groups = {k: getattr(c, k) for k in SIM}
    build.simulator(**groups)  # every simulator value checked before any work
    return [
        {"landmarks": L, "phi": phi, **probe(c.trials, L, phi, c.seed, c.leg, groups=groups, size=size)}
        for L in c.landmarks
        for phi in c.angles
    ]


def table(rows: list[dict[str, float]]) -> str:
    lines = ["| landmarks | phi [rad] | " + " | ".join(COLUMNS) + " |", "| --- " * (len(COLUMNS) + 2) + "|"]
    lines += [
        f"| {r['landmarks']} | {r['phi']:g} | " + " | ".join(f"{r[k]:.3g}" for k in COLUMNS) + " |"
        for r in rows
    ]
    return "\n".join(lines)


@hydra.main(version_base="1.3", config_path="../conf", config_name="probe_turn")
def main(cfg: DictConfig) -> None:
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    with cli.one_line_errors(run_dir):
        rows = probe_all(cfg)
    atomic_write_json(run_dir / "probe_turn.json", rows)
    print(table(rows))


if __name__ == "__main__":
    cli.refuse_bad_choices(sys.argv[1:], Path(__file__).resolve().parents[1] / "conf", "probe_turn")
    main()
