"""The benchmark scripts (issue 5) in their --quick modes, end to end in a subprocess.

Each writes to a temporary page (``--out``), never to ``docs/performance.md``.
"""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks"
sys.path.insert(0, str(BENCH))

import common  # noqa: E402

SCRIPTS = {
    "bench_filter": "bench_filter",
    "bench_rollout": "bench_rollout",
    "bench_psdp": "bench_psdp_quick",
    "bench_classifier": "bench_classifier",
    "bench_scaling": "bench_scaling",
}


@pytest.mark.slow
@pytest.mark.parametrize("script", sorted(SCRIPTS))
def test_quick_mode_prints_a_table_and_writes_its_section(tmp_path, script):
    out = tmp_path / "performance.md"
    r = subprocess.run(
        [sys.executable, str(BENCH / f"{script}.py"), "--quick", "--threads", "1", "--out", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    assert "| --- |" in r.stdout, r.stdout[-2000:]
    page = out.read_text()
    name = SCRIPTS[script]
    assert f"<!-- {name}:start -->" in page and f"<!-- {name}:end -->" in page
    assert "Model name" in page or "lscpu" in page
    assert "--quick" in page  # the command is recorded


def test_sections_and_targets_are_updated_in_place(tmp_path):
    page = tmp_path / "p.md"
    common.write_section(page, "a", "first A")
    common.write_section(page, "b", "first B")
    common.update_targets(page, [["t1", ">= 1", "2", "met", "a"], ["t2", "<= 1", "3", "missed", "b"]])
    common.write_section(page, "a", "second A")
    common.update_targets(page, [["t1", ">= 1", "0.5", "missed", "a"]])
    text = page.read_text()
    assert "second A" in text and "first A" not in text and "first B" in text
    assert text.count("<!-- a:start -->") == 1 and text.count("<!-- targets:start -->") == 1
    assert "| t1 | >= 1 | 0.5 | missed | a |" in text and "| t2 | <= 1 | 3 | missed | b |" in text
    assert text.index("<!-- targets:start -->") < text.index("<!-- a:start -->")


def test_an_extrapolation_does_not_replace_a_measurement(tmp_path):
    page = tmp_path / "p.md"
    common.update_targets(
        page, [["t1", "<= 1", "0.4 (measured)", "met", "runs"], ["t2", "<= 1", "-", "not measured", "x"]]
    )
    common.update_targets(
        page,
        [
            ["t1", "<= 1", "extrapolated: 0.3", "not measured (extrapolated: would meet)", "bench"],
            ["t2", "<= 1", "extrapolated: 2", "not measured (extrapolated: would miss)", "bench"],
        ],
    )
    text = page.read_text()
    assert "| t1 | <= 1 | 0.4 (measured) | met | runs |" in text  # the measurement stays
    assert "| t2 | <= 1 | extrapolated: 2 | not measured (extrapolated: would miss) | bench |" in text
    common.update_targets(page, [["t1", "<= 1", "1.5", "missed", "bench"]])  # a new measurement replaces it
    assert "| t1 | <= 1 | 1.5 | missed | bench |" in page.read_text()
