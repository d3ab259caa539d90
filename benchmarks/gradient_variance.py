#!/usr/bin/env python
"""Gradient norm and variance of the training objective against the number of legs backpropagated.

    .venv/bin/python benchmarks/gradient_variance.py [--world short_range] [--batches 8] [--batch 16] [--no-write]

For ``T = 1..4`` legs, the gradient of the mean ``T``-leg return (``torchslam.gradient.episode_return``)
with respect to the parameters of the first leg's actor, ``g_k``, on ``K`` independent batches (own
states and noise, training seed streams), at the fresh actors (box centre) and with random
weights of the scale training reaches. Reported: the mean norm ``|g|``, the norm of the mean
``|mean g|`` and the relative spread ``sqrt(mean |g_k - mean g|^2) / |mean g|`` (0 for a noise-free
gradient; about ``sqrt(K - 1)`` when the batches share no direction at all), for the training pass
(tanh saturation), the unmodified simulator (clamped saturation) and truncation to one leg, in the world
of ``--world`` (default ``short_range``, the pre-calibration world the table was measured in; ``default``:
the calibrated ``conf/*/default.yaml``; docs/calibration.md). The table
replaces the section between ``<!-- gradient_variance:start -->`` and ``<!-- gradient_variance:end -->``
of ``docs/differentiable.md``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import common
import torch

from torchslam.config import build
from torchslam.config.sim import FilterConfig, WorldConfig
from torchslam.gradient import GradientLearner, GradientSettings, episode_return, training_simulator
from torchslam.noise import derive_seed

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "differentiable.md"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--batches", type=int, default=8)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--out", type=Path, default=DOC)
    ap.add_argument(
        "--inits", default="centre,random", help="actors: centre (fresh), random (trained-scale weights)"
    )
    ap.add_argument(
        "--world",
        choices=common.WORLDS,
        default="short_range",
        help="simulated world: the Hydra groups noise/sensor/controller/actions=<world> (default short_range, "
        "the pre-calibration world the table of docs/differentiable.md was measured in; docs/calibration.md)",
    )
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    if not args.no_write:
        common.require_section(args.out, "gradient_variance")
    torch.set_num_threads(1)
    w = common.world(args.world)
    sim = common.simulator(w)
    world = build.world_settings(WorldConfig())
    box = build.action_box(w["actions"])  # the actors' output box
    rows = []
    t_start = time.perf_counter()
    for init in args.inits.split(","):
        for T in (1, 2, 3, 4):
            s = GradientSettings(horizon=T, batch=args.batch, seed=7, world=world)
            learner = GradientLearner(
                sim, s, pose_cov=build.pose_cov(FilterConfig()), box=box, dtype=torch.float64
            )
            actors = learner.make_actors()
            if init == "random":
                g = torch.Generator().manual_seed(derive_seed("variance", T))
                with torch.no_grad():
                    for a in actors:
                        for p in a.parameters():
                            p.copy_(0.3 * torch.randn(p.shape, generator=g, dtype=p.dtype))
            params = list(actors[0].parameters())
            for mode, pass_sim, truncate in (
                ("training pass (tanh)", training_simulator(sim, True), 0),
                ("unmodified (clamp)", sim, 0),
                ("truncated to 1 leg", training_simulator(sim, True), 1),
            ):
                if truncate and T == 1:
                    continue
                grads = []
                for k in range(args.batches):
                    states = learner.states(args.batch, (7, "variance", T, k))
                    ret, _ = episode_return(
                        pass_sim,
                        actors,
                        states,
                        noise_seed=derive_seed(7, "variance-noise", T, k),
                        world=world,
                        truncate=truncate,
                    )
                    gr = torch.autograd.grad(ret.mean(), params)
                    grads.append(torch.cat([x.flatten() for x in gr]))
                G = torch.stack(grads)
                mean = G.mean(0)
                spread = (G - mean).square().sum(1).mean().sqrt()
                rows.append(
                    (
                        init,
                        T,
                        mode,
                        float(G.norm(dim=1).mean()),
                        float(mean.norm()),
                        float(spread / mean.norm()),
                    )
                )
                print(rows[-1], file=sys.stderr)
    cmd = common.command_line()
    lines = [
        f"Measured by `{cmd}` on {time.strftime('%Y-%m-%d')} in world `{args.world}` "
        f"({common.WORLD_NAMES[args.world]}; {args.batches} batches of {args.batch} states, "
        f"{time.perf_counter() - t_start:.0f} s on the shared 2-core machine); gradients with respect to the "
        "first actor's parameters.",
        "",
        "| actors | legs T | pass | mean \\|g\\| | \\|mean g\\| | relative spread |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    lines += [f"| {a} | {T} | {m} | {n:.3g} | {mn:.3g} | {r:.2f} |" for a, T, m, n, mn, r in rows]
    table = "\n".join(lines)
    print(table)
    if not args.no_write:
        common.write_section(args.out, "gradient_variance", table)


if __name__ == "__main__":
    main()
