"""Hydra callbacks of the scripts (``hydra.callbacks`` in ``conf/psdp.yaml``, ``conf/evaluate.yaml``)."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig

from ..policy.io import atomic_write_bytes
from ..runs import EVAL_METRICS, sweep_rows, sweep_table, to_csv


class SweepSummary(Callback):
    """At the end of a multirun: one table of its jobs (the keys that differ, the headline results) on
    stdout and ``aggregate.csv`` in the sweep directory (``train/aggregate.py`` draws the plot)."""

    HEADLINE = (*EVAL_METRICS, "step_1.cv_policy_beats_hand_fraction", "step_1.value_policy_mean")

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        sweep = Path(config.hydra.sweep.dir)
        if not sweep.is_dir():
            return
        rows, swept = sweep_rows(sweep)
        if not rows:
            return
        atomic_write_bytes(sweep / "aggregate.csv", to_csv(rows).encode())
        shown = [m for m in self.HEADLINE if any(r.get(m) is not None for r in rows)]
        print(f"\nsweep of {len(rows)} jobs, {sweep}:\n" + sweep_table(rows, ["job", *swept, *shown]))
        print(f"all columns: {sweep / 'aggregate.csv'}; plot: {plot_command(sweep)}")


def plot_command(sweep: Path) -> str:
    """The shell command that draws ``sweep``'s plot, runnable as printed from any directory: this
    interpreter, the checkout's ``train/aggregate.py`` and the sweep's absolute path, quoted for the shell."""
    script = Path(__file__).resolve().parents[2] / "train" / "aggregate.py"
    return " ".join(shlex.quote(str(a)) for a in (sys.executable, script, f"sweep={Path(sweep).resolve()}"))
