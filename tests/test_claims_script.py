"""scripts/claims.sh: every claim of docs/results.md in one world (train, evaluate, draw)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "claims.sh"


def _run(args: list[str], env: dict | None = None, timeout: int = 60) -> subprocess.CompletedProcess:
    return subprocess.run(
        ["bash", str(SCRIPT), *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, "PYTHON": sys.executable, **(env or {})},
    )


@pytest.mark.parametrize(
    ("args", "message"),
    [
        ([], "usage: bash scripts/claims.sh <paper|short_range|full_range> <output dir>"),
        (["paper"], "usage: bash scripts/claims.sh"),
        (
            ["shortrange", "out"],
            "error: world: no option 'shortrange' (options: paper, short_range, full_range)",
        ),
    ],
)
def test_bad_arguments_fail_with_one_line(args, message):
    r = _run(args)
    assert r.returncode == 2 and r.stderr.strip().startswith(message), r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_every_claim_on_a_tiny_budget_and_a_rerun_skips(tmp_path):
    """The whole pipeline at a smoke budget (about 90 s on one core: the 12-odd Python processes it starts
    cost more than their work); in the default set since the suite's budget allows it (2026-12-25)."""
    tiny = ["psdp.m1=6", "psdp.num_actions=4", "psdp.cv_folds=0", "example_episodes=0"]
    r = _run(["short_range", str(tmp_path), *tiny], env={"EVAL_ARGS": "eval.trials=3"}, timeout=1800)
    assert r.returncode == 0, r.stderr[-3000:]
    for f in ("fig3.png", "fig5a.png", "fig5b.png", "c6.png", "c3.png"):
        assert (tmp_path / f).is_file(), f
    m = json.loads((tmp_path / "eval_c6" / "metrics.json").read_text())
    assert m["trials"] == 3 and "rl_vs_baseline" in m["comparisons"]
    assert len(list((tmp_path / "c3" / "eval").glob("*/metrics.json"))) == 5
    assert len(list((tmp_path / "eval_fig3").glob("*/metrics.json"))) == 4
    command = (tmp_path / "command.txt").read_text().strip()
    assert (
        command == f"EVAL_ARGS=eval.trials=3 bash scripts/claims.sh short_range {tmp_path} {' '.join(tiny)}"
    )
    # the claims table of the directory: a cell for every claim, none missing, with the command
    table = (tmp_path / "claims.md").read_text()
    assert "(not run)" not in table and f"`{command}`" in table
    assert len(table.strip().splitlines()) == 3 + 7
    # a second launch trains and evaluates nothing again
    stamp = (tmp_path / "eval_c6" / "metrics.json").stat().st_mtime_ns
    drawn = {f: (tmp_path / f).stat().st_mtime_ns for f in ("fig3.png", "c6.png", "c3.png")}
    r = _run(["short_range", str(tmp_path), *tiny], env={"EVAL_ARGS": "eval.trials=3"}, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "already complete" in r.stdout + r.stderr
    assert (tmp_path / "eval_c6" / "metrics.json").stat().st_mtime_ns == stamp
    assert {f: (tmp_path / f).stat().st_mtime_ns for f in drawn} == drawn  # figures not redrawn
