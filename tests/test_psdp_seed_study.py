"""scripts/psdp_seed_study.py: the per-seed table and the paired rule of a PSDP candidate study."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = "scripts/psdp_seed_study.py"


def _run(root: Path, cid: str, seed: int, pose: float, mp: float) -> None:
    d = root / cid / f"s{seed}"
    for part in ("one", "four"):
        (d / part / "policy").mkdir(parents=True)
        steps = {"1": {"selection": {"params": {"C": 2.0, "gamma": 0.3}, "fallback": part == "one"}}}
        (d / part / "policy" / "manifest.json").write_text(json.dumps({"steps": steps, "wall_seconds": 5.0}))
    (d / "val_c6").mkdir()
    cmp = {
        "win_rate": {"pose_trace": pose, "map_trace": mp},
        "sign_test_p": {"pose_trace": 0.01, "map_trace": 0.2},
    }
    (d / "val_c6" / "metrics.json").write_text(json.dumps({"comparisons": {"rl_vs_baseline": cmp}}))


def test_table_and_rule(tmp_path: Path, run_script, capsys) -> None:
    """Scores are the mean of the pose and map win rates; the paired difference over the seeds every
    candidate finished, its SE (sd / sqrt n) and the rule's verdict; an unfinished seed is 'not run'."""
    for seed, (a, b) in {1: (0.50, 0.60), 2: (0.40, 0.60), 3: (0.60, 0.70)}.items():
        _run(tmp_path, "A", seed, a, a)
        _run(tmp_path, "B", seed, b, b)
    args = [str(tmp_path), "--ids", "A", "B", "--seeds", "1", "2", "3", "4", "--min-seeds", "3"]
    assert run_script(SCRIPT, args) == 0
    out = capsys.readouterr().out
    assert "| A | 4 | not run |" in out and "Seeds every candidate finished: [1, 2, 3]" in out
    assert "| A | 1 | 0.500 (0.01) | 0.500 (0.2) | 0.500 | (2.0, 0.3) | const | 5, 5 |" in out
    # differences 0.1, 0.2, 0.1: mean 0.133, SE 0.0333 -> 0.133 > 0.067 and B's win rates > 0.5
    assert "| B | 0.633 | 0.633 | 0.633 | +0.133 (0.033) | yes |" in out
    assert run_script(SCRIPT, [*args[:-1], "4"]) == 0
    assert "no decision (n = 3 < 4)" in capsys.readouterr().out
    # the one subprocess run: the interpreter and exit status as a user sees them
    r = subprocess.run([sys.executable, SCRIPT, *args], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "| B | 0.633" in r.stdout, r.stderr
