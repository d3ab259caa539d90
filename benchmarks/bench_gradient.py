#!/usr/bin/env python
"""The gradient actor's training iteration (issue 27): seconds per iteration and legs/s by batch, forward and
backward, the reference backward (autograd through every operation of the filter's update) against the
hand-written one (``torchslam.ekf.fused_grad``), side by side in one process.

    .venv/bin/python benchmarks/bench_gradient.py                      # batches 128 .. 2048, 3 repeats
    .venv/bin/python benchmarks/bench_gradient.py --profile            # also the top operations at batch 256
    .venv/bin/python benchmarks/bench_gradient.py --quick --no-write   # CI smoke run

One iteration is ``train/gradient.py horizon=1``'s (``GradientLearner.objective`` of iteration ``r`` for
repeat ``r``, then ``backward`` of ``-mean(return)``) with the box-centre actors of the default run and
config (seed 0), in the default world. The two backward paths run on the same states and noise one after
the other within each repeat, so their ratio is measured under the same load; the fastest repeat of each
is reported, and the largest difference between the two paths' actor gradients (relative to its largest
entry) is checked on the way.
"""

from __future__ import annotations

import dataclasses
import time

import common
import torch

BACKWARDS = {"reference": False, "fused": True}  # EKFSLAM.fused_grad


def learner(device: str):
    """The default one-step run's learner and box-centre actors (``conf/gradient.yaml``, seed 0)."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from torchslam.config import build
    from torchslam.config import gradient as schema

    schema.register()
    with initialize_config_dir(version_base="1.3", config_dir=str(common.ROOT / "conf")):
        cfg = compose("gradient", overrides=["horizon=1", f"device={device}"])
    job = build.GradientTraining(OmegaConf.to_object(cfg))
    lrn = job.learner()
    return lrn, lrn.make_actors()


def iteration(lrn, actors, i: int) -> tuple[float, float, list[torch.Tensor]]:
    """``(forward s, backward s, actor gradients)`` of training iteration ``i``."""
    for a in actors:
        a.zero_grad(set_to_none=True)
    t0 = time.perf_counter()
    ret, _ = lrn.objective(actors, i)
    t1 = time.perf_counter()
    (-ret.mean()).backward()
    t2 = time.perf_counter()
    return t1 - t0, t2 - t1, [p.grad.detach().clone() for a in actors for p in a.parameters()]


def profile_table(lrn, actors, rows: int) -> str:
    """The ``rows`` operations with the most self CPU time in one iteration, for each backward."""
    from torch.profiler import ProfilerActivity, profile

    out = []
    for name, fused in BACKWARDS.items():
        lrn.sim.ekf.fused_grad = fused
        iteration(lrn, actors, 0)  # warm
        with profile(activities=[ProfilerActivity.CPU]) as p:
            iteration(lrn, actors, 1)
        ev = sorted(p.key_averages(), key=lambda e: -e.self_cpu_time_total)
        total = sum(e.self_cpu_time_total for e in ev)
        out.append(
            common.print_table(
                f"top operations, batch {lrn.settings.batch}, {name} backward (total self CPU {total / 1e6:.2f} s)",
                ["operation", "calls", "self CPU [s]", "share"],
                [
                    [
                        e.key,
                        e.count,
                        e.self_cpu_time_total / 1e6,
                        f"{100 * e.self_cpu_time_total / total:.1f} %",
                    ]
                    for e in ev[:rows]
                ],
            )
        )
    return "\n\n".join(out)


def main() -> None:
    p = common.parser(__doc__.split("\n")[0])
    p.add_argument("--batches", type=int, nargs="+", default=[128, 256, 512, 1024, 2048])
    p.add_argument(
        "--repeats", type=int, default=3, help="iterations per batch and path; the fastest is reported"
    )
    p.add_argument(
        "--profile", action="store_true", help="also the top operations of one iteration at batch 256"
    )
    args = p.parse_args()
    common.set_threads(args.threads)
    info = common.machine_info(args.threads, args.device, "default")
    batches = [4] if args.quick else args.batches
    repeats = 1 if args.quick else args.repeats
    lrn, actors = learner(args.device)
    base = lrn.settings
    rows, results = [], {}
    for B in batches:
        lrn.settings = dataclasses.replace(base, batch=B)
        times: dict[str, list[tuple[float, float]]] = {k: [] for k in BACKWARDS}
        worst = 0.0
        for r in range(repeats):
            grads = {}
            for name, fused in BACKWARDS.items():
                lrn.sim.ekf.fused_grad = fused  # the training simulator shares the filter
                f, b, grads[name] = iteration(lrn, actors, r)
                times[name].append((f, b))
            for x, y in zip(grads["reference"], grads["fused"]):
                worst = max(worst, float((x - y).abs().max() / x.abs().max().clamp_min(1e-30)))
        for name in BACKWARDS:
            f, b = min(times[name], key=sum)
            results[(B, name)] = f + b
            rows.append([B, name, f, b, f + b, B / (f + b)])
        ratio = results[(B, "reference")] / results[(B, "fused")]
        rows[-1].append(f"{ratio:.2f}x")
        rows[-2].append("-")
        rows[-1].append(f"{worst:.1e}")
        rows[-2].append("-")
        print(f"  batch {B}: reference {results[(B, 'reference')]:.2f} s, fused {results[(B, 'fused')]:.2f} s "
              f"({ratio:.2f}x), largest gradient difference {worst:.1e}", flush=True)  # fmt: skip
    headers = [
        "batch",
        "backward",
        "forward [s]",
        "backward [s]",
        "s/iteration",
        "legs/s",
        "speed-up",
        "max rel. gradient difference",
    ]
    md = common.print_table(
        f"gradient one-step iteration (horizon=1, box-centre actors), fastest of {repeats}", headers, rows
    )
    prof = ""
    if args.profile and not args.quick:
        lrn.settings = dataclasses.replace(base, batch=256)
        prof = "\n\n" + profile_table(lrn, actors, 12)
    if not args.no_write:
        body = (
            "## Gradient actor: one training iteration (`bench_gradient.py`)\n\n"
            "One iteration of `train/gradient.py horizon=1` (forward: the `batch` one-leg returns with a graph; "
            "backward: `-mean(return)`), box-centre actors, the reference backward (autograd through every "
            "operation of the filter's sequential update) and the hand-written one (`torchslam.ekf.fused_grad`) "
            "on the same states and noise in the same process; the fastest of the repeats.\n\n"
            + common.info_block(info)
            + "\n\n"
            + md
            + prof
        )
        common.write_section(args.out, "bench_gradient", body)


if __name__ == "__main__":
    main()
