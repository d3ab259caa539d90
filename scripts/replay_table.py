"""The per-log tables of docs/replay.md ("MRCLAM defaults": in sample and held out) from replay runs.

    .venv/bin/python scripts/replay_table.py logs/replay_table_run9/*_Robot*
    .venv/bin/python scripts/replay_table.py --nested logs/replay_lolo/nested4/results.json   # held out
    .venv/bin/python scripts/replay_table.py --nested logs/replay_lolo/inner1/results.json    # ... protocol=nested_inner

Each argument is a ``train/replay.py`` run directory; its ``metrics.json`` is read as written. A run with
``estimator=gtsam`` fills every column (the EKF's under ``ekf``, the smoother's at the top level); a run
with the EKF alone leaves the smoother's columns empty. Rows in the order given, then the medians of the
pose and landmark RMSE. With ``--nested``, the nested leave-one-log-out's held-out tables from its
``results.json`` (``train/replay_lolo.py protocol=nested``; ``torchslam.replay.nested.nested_tables``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

HEAD = (
    "| log | dead reckoning pose | EKF pose | EKF landmark | EKF heading | EKF pose NEES | EKF NIS | EKF gated "
    "| smoother pose | smoother landmark | smoother heading | smoother pose NEES | steps | smoother time [s] |"
)


def row(run: Path) -> tuple[str, list[float]]:
    """One run's Markdown row and its ``[EKF pose, EKF landmark, smoother pose, smoother landmark]`` RMSE."""
    m = json.loads((run / "metrics.json").read_text())
    name = f"{Path(m['log']['path']).name} {m['log']['robot']}"
    smoothed = m.get("estimator") == "gtsam"
    ekf = m["ekf"] if smoothed else m
    cells = [
        f"{m['dead_reckoning_pose_rmse_m']:.3f}",
        f"{ekf['pose_rmse_m']:.3f}",
        f"{ekf['landmark_rmse_m']:.3f}",
        f"{ekf['heading_rmse_rad']:.3f}",
        f"{ekf['pose_nees_mean']:.1f}",
        f"{ekf['mean_nis']:.2f}",
        f"{ekf['measurements_gated']}",
    ]
    if smoothed:
        nees = m.get("pose_nees_mean")
        cells += [
            f"{m['pose_rmse_m']:.3f}",
            f"{m['landmark_rmse_m']:.3f}",
            f"{m['heading_rmse_rad']:.3f}",
            "-" if nees is None else f"{nees:.1f}",
            f"{m['steps']}",
            f"{m['smoother']['time_s']:.0f}",
        ]
        values = [ekf["pose_rmse_m"], ekf["landmark_rmse_m"], m["pose_rmse_m"], m["landmark_rmse_m"]]
    else:
        cells += ["", "", "", "", f"{m['steps']}", ""]
        values = [ekf["pose_rmse_m"], ekf["landmark_rmse_m"], np.nan, np.nan]
    return f"| {name} | " + " | ".join(cells) + " |", values


def table(runs: list[Path]) -> str:
    rows, values = zip(*(row(r) for r in runs))
    v = np.array(values)
    med = [f"{x:.3f}" if np.isfinite(x) else "" for x in np.median(v, axis=0)]
    last = f"| median | | {med[0]} | {med[1]} | | | | | {med[2]} | {med[3]} | | | | |"
    return "\n".join([HEAD, "|" + " --- |" * 14, *rows, last])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", type=Path, nargs="*", help="train/replay.py run directories")
    ap.add_argument("--nested", type=Path, help="a results.json of train/replay_lolo.py protocol=nested")
    a = ap.parse_args()
    if a.nested is not None:
        from torchslam.replay.nested import nested_tables

        if not a.nested.is_file():
            raise SystemExit(f"error: --nested: no such file {a.nested}")
        res = json.loads(a.nested.read_text())
        print(nested_tables(res, [f"{Path(r['path']).name} {r['robot']}" for r in res["logs"]]))
        if not a.runs:
            return
        print()
    if not a.runs:
        raise SystemExit("error: runs: give train/replay.py run directories or --nested results.json")
    missing = [str(r) for r in a.runs if not (r / "metrics.json").is_file()]
    if missing:
        raise SystemExit(f"error: runs: no metrics.json in {missing[0]}")
    print(table(a.runs))


if __name__ == "__main__":
    main()
