#!/usr/bin/env python
"""Legs per second of the Gymnasium environment against the raw leg pass it wraps (docs/rl.md's target:
the environment steps >= 1/2 of the raw ``Simulator.leg`` legs/s).

    .venv/bin/python benchmarks/bench_env.py [--batch 256 1024] [--horizon 4] [--world default] [--quick]

Per batch size ``B``, in one process and one world (the calibrated default unless ``--world``), box
actions drawn uniformly in [-1, 1]:

* ``raw leg``: ``Simulator.leg`` of ``B`` episodes of ``T`` legs from fresh start states through their
  waypoints (what the environment's steps cost at least), the states and actions prepared outside the
  timing;
* ``vector env``: ``ExplorationVectorEnv.step`` of ``B`` copies (``T = --horizon`` legs per episode, the
  NEXT_STEP autoreset step included, which runs no leg), legs simulated per second of stepping;
* ``SB3 adapter``: ``SB3VecEnv.step`` of the same (finished copies reset in the same step).

The ratio columns are each row's legs/s over the raw leg pass's, measured in the same run. The table goes
to the ``bench_env`` section of ``--out`` (default ``docs/rl.md``).
"""

from __future__ import annotations

import time
from pathlib import Path

import common
import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    p = common.add_world_option(common.parser(__doc__.split("\n")[0]))
    p.set_defaults(out=ROOT / "docs" / "rl.md", world="default")
    p.add_argument("--batch", type=int, nargs="+", default=[256, 1024])
    p.add_argument("--horizon", type=int, default=4)
    p.add_argument("--legs", type=int, default=8192, help="legs per measurement (per batch size)")
    a = p.parse_args()
    if a.quick:
        a.batch, a.legs = [8], 32
    common.set_threads(a.threads)
    if not a.no_write:
        common.require_section(a.out, "bench_env")
    from torchslam.mdp import sample_start_states
    from torchslam.noise import GroupedNoise
    from torchslam.rl import make_vector
    from torchslam.rl.env import box_action
    from torchslam.rl.sb3 import SB3VecEnv

    w = common.world(a.world)
    groups = {g: vars(w[g]) for g in common.WORLD_GROUPS}
    rows = []
    for B in a.batch:
        env = make_vector(B, horizon=a.horizon, device=a.device, **groups)
        rng = np.random.default_rng(0)
        n_calls = max(1, a.legs // B)
        # raw: Simulator.leg on fresh start states, n_calls times
        g = torch.Generator().manual_seed(0)
        st = sample_start_states(
            B, num_waypoints=a.horizon, world=env.settings.world, pose_cov=env.pose_cov, generator=g
        ).to(device=env.device, dtype=env.dtype)
        acts = [
            box_action(torch.as_tensor(rng.uniform(-1, 1, (B, 3)), dtype=env.dtype), env.lo, env.hi)
            for _ in range(n_calls)
        ]
        with torch.no_grad():  # warm-up (kernel caches, allocator), not timed
            env.sim.leg(
                true_pose=st.true_pose,
                belief=st.belief,
                landmarks=st.landmarks,
                goal=st.waypoints[:, 0],
                action=acts[0],
                noise=GroupedNoise.independent(B, -1 % 2**31),
            )
        t0 = time.perf_counter()
        with torch.no_grad():
            for k in range(n_calls):  # episodes of T legs through the start states' waypoints
                if k % a.horizon == 0:
                    pose, belief = st.true_pose, st.belief
                res = env.sim.leg(
                    true_pose=pose,
                    belief=belief,
                    landmarks=st.landmarks,
                    goal=st.waypoints[:, k % a.horizon],
                    action=acts[k],
                    noise=GroupedNoise.independent(B, k),
                )
                pose, belief = res.true_pose, res.belief
        raw = n_calls * B / (time.perf_counter() - t0)
        # the vector env and the SB3 adapter: stepped until they have simulated as many legs
        out = [("raw Simulator.leg", raw)]
        for name, stepper in (
            ("vector env", env),
            ("SB3 adapter", SB3VecEnv(make_vector(B, horizon=a.horizon, device=a.device, **groups), seed=0)),
        ):
            base = stepper.env if isinstance(stepper, SB3VecEnv) else stepper
            if isinstance(stepper, SB3VecEnv):
                stepper.reset()
            else:
                stepper.reset(seed=0)
            stepper.step(rng.uniform(-1, 1, (B, 3)).astype(np.float32))  # warm-up, not timed
            start = base.legs
            t0 = time.perf_counter()
            while base.legs - start < n_calls * B:
                stepper.step(rng.uniform(-1, 1, (B, 3)).astype(np.float32))
            out.append((name, (base.legs - start) / (time.perf_counter() - t0)))
        for name, rate in out:
            rows.append([B, name, rate, rate / raw])
    info = common.machine_info(a.threads, a.device, a.world)
    md = common.print_table(
        f"legs per second, horizon {a.horizon}", ["B", "stepper", "legs/s", "vs raw leg"], rows
    )
    if not a.no_write:
        common.write_section(a.out, "bench_env", md + "\n\n" + common.info_block(info))


if __name__ == "__main__":
    main()
