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

import csv
import io
import json
import sys
from pathlib import Path
from typing import Any

import hydra
from hydra.utils import to_absolute_path
from omegaconf import DictConfig, OmegaConf

from torchslam.config import build, tools
from torchslam.policy.io import atomic_write_bytes
from torchslam.runs import flatten

tools.register()
EVAL_METRICS = ("win_rate.pose_trace", "win_rate.map_trace", "win_rate.map_sse")
STEP_KEYS = (
    "cv_accuracy",
    "cv_value_policy_mean",
    "cv_policy_beats_hand_fraction",
    "value_policy_mean",
    "value_hand_mean",
)


def job_row(job: Path) -> tuple[dict[str, Any], dict[str, Any]] | None:
    """``(config, results)`` of one job directory (flat dotted keys), or ``None`` for another directory."""
    if (job / "metrics.json").is_file():
        m = json.loads((job / "metrics.json").read_text())
        config = flatten({**m["config"]["effective"], "eval": m["config"]["evaluation"].get("eval", {})})
        config["checkpoint"] = m["config"]["evaluation"].get("checkpoint")
        results = {f"win_rate.{k}": v for k, v in m["win_rate"].items()}
        for side in ("rl", "baseline", "hand"):
            if side in m:
                results.update({f"{side}.{k}": m[side][k] for k in ("pose_trace", "map_trace", "map_sse")})
        return config, results
    if (job / "policy" / "manifest.json").is_file():
        m = json.loads((job / "policy" / "manifest.json").read_text())
        results = {f"step_{t}.{k}": s.get(k) for t, s in sorted(m["steps"].items()) for k in STEP_KEYS}
        results.update(complete=m.get("complete"), wall_seconds=m.get("wall_seconds"))
        return flatten(m["config"]), results
    return None


def aggregate(cfg: DictConfig) -> dict[str, Any]:
    """The rows of the sweep (``{"rows", "swept", "x", "metrics"}``); writes nothing."""
    c = OmegaConf.to_object(cfg)
    sweep = Path(to_absolute_path(c.sweep))
    if not sweep.is_dir():
        raise build.ConfigError(f"sweep: not a directory, got {c.sweep}")
    jobs = []
    for job in sorted(
        sweep.iterdir(),
        key=lambda p: (int(p.name.split("_")[0]) if p.name.split("_")[0].isdigit() else 1e9, p.name),
    ):
        found = job_row(job) if job.is_dir() else None
        if found is not None:
            jobs.append((job.name, *found))
    if not jobs:
        raise build.ConfigError(
            f"sweep: no job directory with metrics.json or policy/manifest.json under {sweep}"
        )
    keys = sorted({k for _, conf, _ in jobs for k in conf})
    swept = [k for k in keys if len({json.dumps(conf.get(k), default=str) for _, conf, _ in jobs}) > 1]
    rows = [{"job": name, **{k: conf.get(k) for k in swept}, **res} for name, conf, res in jobs]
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


def to_csv(rows: list[dict[str, Any]]) -> str:
    cols = list(dict.fromkeys(k for r in rows for k in r))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()


def table(out: dict[str, Any]) -> str:
    cols = ["job", *out["swept"], *out["metrics"]]
    fmt = lambda v: "-" if v is None else (f"{v:.4g}" if isinstance(v, float) else str(v))  # noqa: E731
    lines = ["| " + " | ".join(cols) + " |", "|" + " --- |" * len(cols)]
    lines += ["| " + " | ".join(fmt(r.get(k)) for k in cols) + " |" for r in out["rows"]]
    return "\n".join(lines)


@hydra.main(version_base="1.3", config_path="../conf", config_name="aggregate")
def main(cfg: DictConfig) -> None:
    with build.one_line_errors():
        out = aggregate(cfg)
    dest = Path(to_absolute_path(cfg.out)) if cfg.out else Path(out["sweep"])
    atomic_write_bytes(dest / "aggregate.csv", to_csv(out["rows"]).encode())
    from torchslam.plotting.sweep import plot_sweep_table

    fig = plot_sweep_table(out["rows"], out["x"], out["metrics"], title=Path(out["sweep"]).name)
    fig.savefig(dest / "aggregate.png", dpi=cfg.dpi)
    print(table(out))
    print(f"wrote {dest / 'aggregate.csv'} and {dest / 'aggregate.png'}")


if __name__ == "__main__":
    build.refuse_bad_choices(sys.argv[1:], Path(__file__).resolve().parents[1] / "conf")
    main()
