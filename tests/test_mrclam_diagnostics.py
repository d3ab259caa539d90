"""scripts/mrclam_diagnostics.py end to end on the shared MRCLAM logs (skipped without ../shared): the tables
of docs/datasets.md "How the MRCLAM robots execute their commands" come out, one row per log."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared" / "data" / "mrclam"
LOGS = ("dataset6 Robot1", "dataset6 Robot2", "dataset6 Robot4", "dataset7 Robot1", "dataset7 Robot3")


@pytest.mark.slow  # the default tables (not --probes): six odometry fits and the readings of five logs
def test_mrclam_diagnostics_prints_its_tables() -> None:
    if not all((SHARED / d).is_dir() for d in ("dataset6", "dataset7")):
        pytest.skip(f"the shared MRCLAM logs not found under {SHARED}")
    proc = subprocess.run(
        [sys.executable, str(REPO / "scripts" / "mrclam_diagnostics.py"), "--root", str(SHARED)],
        cwd=REPO, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = proc.stdout
    heads = (
        "Execution model fitted per log:",
        "Readings against Vicon:",
        "The range distortion:",
        "First landmark sightings:",
    )
    for head in heads:
        assert head in out, head
    for name in LOGS:
        assert out.count(f"| {name} |") >= 4, (
            name
        )  # in the fits, the readings, the ranges, the first sightings
    fit_all = next(line for line in out.splitlines() if line.startswith("| all five |"))
    assert fit_all.split(" | ")[1] == "0.20"  # the delay of the execution model (docs/datasets.md)
    ranges = next(line for line in out.splitlines() if line.startswith("| all five (the fit) |"))
    assert [c.strip() for c in ranges.split("|")][
        3
    ] == "+0.0332, -0.458"  # the range distortion fitted on all five logs
