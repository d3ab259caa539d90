#!/usr/bin/env python
"""The pre-registered calibration of the paper-silent world (docs/calibration.md).

    python train/calibrate.py                       # stage 1 (screen): 64 design worlds + 2 anchors
    python train/calibrate.py calibrate.stage=confirm calibrate.screen_dir=logs/calibrate/<stage-1 run>
    python train/calibrate.py calibrate.stage=landmarks calibrate.confirm_dir=logs/calibrate/<stage-2 run>

Reads top to bottom: the config (today's defaults, ``conf/calibrate.yaml``) -> the stage
(:func:`torchslam.calibration_stages.calibrate`: ``screen`` scores the design worlds and the anchors,
``confirm`` re-scores the best of a screen at high fidelity and applies the selection rule,
``landmarks`` trains and scores one PSDP run per training landmark count) -> ``<stage>.json`` and
``frontier.md`` in the Hydra run directory. Each world is saved to ``worlds/<name>.json`` as it
finishes: rerunning with the same ``hydra.run.dir`` skips the worlds already scored. ``calibrate.jobs``
worlds run in parallel, one process and one torch thread each.

Cost: stage 1 scores each world on ``96 x 8 x 161`` one-leg and ``48 x 8 x 161 x 5`` legs (about 1 h
for the 66 worlds on 2 cores); stage 2 on ``400 x 16 x 161`` and ``200 x 8 x 161 x 5``.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from torchslam.calibration_stages import calibrate, frontier
from torchslam.config import cli
from torchslam.config import psdp as schema
from torchslam.policy.io import atomic_write_json

log = logging.getLogger("calibrate")
schema.register()


@hydra.main(version_base="1.3", config_path="../conf", config_name="calibrate")
def main(cfg: DictConfig) -> None:
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    with cli.one_line_errors(run_dir):
        result = calibrate(cfg, run_dir)
    result["overrides"] = list(HydraConfig.get().overrides.task)
    atomic_write_json(run_dir / f"{result['stage']}.json", result)
    table = frontier(result)
    (run_dir / "frontier.md").write_text(table + "\n")
    log.info("calibration, stage %s (%s):\n%s", result["stage"], run_dir, table)
    if result["stage"] == "landmarks":
        log.info("chosen training landmark count: %d (tied: %s)", result["chosen"], result["tied"])
    elif "chosen" in result:
        log.info(
            "chosen: %s, tied: %s; values %s", result["chosen"], result["tied"], result["chosen_overrides"]
        )


if __name__ == "__main__":
    cli.refuse_bad_choices(sys.argv[1:], Path(__file__).resolve().parents[1] / "conf", "calibrate")
    main()
