#!/usr/bin/env python
"""Choose the MRCLAM replay settings by leave-one-log-out over several logs (protocol: docs/replay.md).

    python train/replay_lolo.py                                   # the five shared logs (conf/replay_lolo.yaml)
    python train/replay_lolo.py stage1=64 neighbours=8            # a quick look
    python train/replay_lolo.py error=invariant                   # every candidate with the invariant error
    python train/replay_lolo.py error=invariant retraction=exponential   # ... corrected by the group exponential
    python train/replay_lolo.py error=invariant fit_range=true    # the ranges corrected by each fold's fit too
    python train/replay_lolo.py merge=[<run>/results.json,<run>/results.json]   # choose among finished runs
    python train/replay_lolo.py rule=targets reuse=[<run>,<run>]  # stage 1 of finished runs, another rule
    python train/replay_lolo.py protocol=nested                   # structure and values chosen in each fold
    python train/replay_lolo.py protocol=nested_inner             # ... by an inner leave-one-log-out in each

Reads top to bottom: config -> paths resolved against the launch directory -> the protocol
(:func:`torchslam.replay.lolo.protocol`: for every fold the odometry model fitted on its training logs and
the noise search; with ``merge`` no replays, each fold takes the choice of the run that did best on its
training logs) -> its tables printed. Writes to the Hydra run directory
(``logs/replay_lolo/<date>_<time>``): ``results.json``, ``scores.npz`` and ``lolo.md`` (``nested.md``
with ``protocol=nested`` or ``nested_inner``), described in :mod:`torchslam.replay.lolo`.
"""

from __future__ import annotations

import logging
import sys
import time
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.utils import to_absolute_path
from omegaconf import DictConfig, OmegaConf

from torchslam.config import build, cli
from torchslam.config.replay import ReplayLoloConfig, register
from torchslam.replay import lolo

log = logging.getLogger(__name__)
register()


def resolved(c: ReplayLoloConfig) -> ReplayLoloConfig:
    """``c`` with its log and merge paths absolute (relative ones against the launch directory); the
    ``reuse`` directories stay as given (``results.json`` records them so)."""
    absolute = lambda p: str(Path(to_absolute_path(p)).resolve())  # noqa: E731
    for r in c.logs:
        r.path = absolute(r.path)
    c.merge = [absolute(p) for p in c.merge]
    return c


@hydra.main(version_base="1.3", config_path="../conf", config_name="replay_lolo")
def main(cfg: DictConfig) -> None:
    t0 = time.perf_counter()
    out_dir = Path(HydraConfig.get().runtime.output_dir)
    with cli.one_line_errors(out_dir):
        c = resolved(OmegaConf.to_object(cfg))
        build.num_threads(c.num_threads)
        progress = lambda msg: log.info("%.0f s: %s", time.perf_counter() - t0, msg)  # noqa: E731
        res, md = lolo.protocol(c, out_dir, progress=progress)
    print(md)
    if c.protocol != "search":
        log.info("nested leave-one-log-out in %.0f s -> %s", res["wall_time_s"], out_dir)
    else:
        log.info("%d candidates in %.0f s -> %s", res["num_candidates"], res["wall_time_s"], out_dir)


if __name__ == "__main__":
    cli.refuse_bad_choices(sys.argv[1:], Path(__file__).resolve().parents[1] / "conf", "replay_lolo")
    main()
