#!/usr/bin/env python
"""One table of a multirun: every job's config keys that differ and its results, as CSV and a plot.

    python train/aggregate.py sweep=logs/psdp_multirun/<date>
    python train/aggregate.py sweep=logs/eval_multirun/<date> x=world.num_landmarks metrics=[win_rate.pose_trace]

Reads every job directory of ``sweep`` (a ``hydra.sweep.dir`` of ``train/psdp.py`` or ``train/evaluate.py``):
an evaluation's ``metrics.json`` (win rates and means of every side) or a training run's
``policy/manifest.json`` (per step: cross-validated accuracy, value and win fraction over the hand
controller; wall time). Writes ``aggregate.csv`` (one row per job: the job, the config keys that differ
between jobs, the results) and ``aggregate.png`` (``metrics`` against the swept key ``x``) to ``out``
(default: the sweep directory), and prints the table as Markdown.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import hydra
from hydra.utils import to_absolute_path
from omegaconf import DictConfig, OmegaConf

from torchslam.config import build, cli, tools
from torchslam.policy.io import atomic_write_bytes
from torchslam.runs import EVAL_METRICS, sweep_rows, sweep_table, to_csv

tools.register()


def aggregate(cfg: DictConfig) -> dict[str, Any]:
    """The rows of the sweep (``{"rows", "swept", "x", "metrics"}``); writes nothing."""
    c = OmegaConf.to_object(cfg)
    sweep = Path(to_absolute_path(c.sweep))
    if not sweep.is_dir():
        raise build.ConfigError(f"sweep: not a directory, got {c.sweep}")
    rows, swept = sweep_rows(sweep)
    if not rows:
        raise build.ConfigError(
            f"sweep: no job directory with metrics.json or policy/manifest.json under {sweep}"
        )
    x = c.x or (swept[0] if swept else "job")
    if x != "job" and x not in swept:
        raise build.ConfigError(
            f"x: {x!r} is not a key that differs between the jobs ({', '.join(swept) or 'none'})"
        )
    default = (
        *EVAL_METRICS,
        "step_1.cv_policy_beats_hand_fraction",
        "step_1.value_policy_mean",
        "step_1.value_hand_mean",
    )
    metrics = list(c.metrics) or [m for m in default if rows[0].get(m) is not None]
    bad = [m for m in metrics if m not in rows[0]]
    if bad:
        raise build.ConfigError(f"metrics: not columns of this sweep: {bad} (columns: {', '.join(rows[0])})")
    return {"rows": rows, "swept": swept, "x": x, "metrics": metrics, "sweep": str(sweep)}


@hydra.main(version_base="1.3", config_path="../conf", config_name="aggregate")
def main(cfg: DictConfig) -> None:
    with cli.one_line_errors():
        out = aggregate(cfg)
    dest = Path(to_absolute_path(cfg.out)) if cfg.out else Path(out["sweep"])
    atomic_write_bytes(dest / "aggregate.csv", to_csv(out["rows"]).encode())
    from torchslam.plotting.sweep import plot_sweep_table

    fig = plot_sweep_table(out["rows"], out["x"], out["metrics"], title=Path(out["sweep"]).name)
    fig.savefig(dest / "aggregate.png", dpi=cfg.dpi)
    print(sweep_table(out["rows"], ["job", *out["swept"], *out["metrics"]]))
    print(f"wrote {dest / 'aggregate.csv'} and {dest / 'aggregate.png'}")


if __name__ == "__main__":
    cli.refuse_bad_choices(sys.argv[1:], Path(__file__).resolve().parents[1] / "conf", "aggregate")
    main()
