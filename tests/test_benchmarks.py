"""The benchmark scripts (issue 5) in their --quick modes, and the helpers they share.

A quick mode measures for a fraction of a second; what costs is starting Python with torch (about 3 s on
the 2-core CI machine), once for the script and once per child process it launches. So one script,
``bench_filter`` (no children), runs end to end in a subprocess, as a user runs it; the others run their
``main`` in this process with the same command line, and the child processes they would launch run in
this process too (:func:`_in_process_child`: the same ``--child`` command line in, the same tagged JSON
line out). ``common.run_child`` itself is tested on a tiny child. Every run writes to a temporary page
(``--out``), never to ``docs/performance.md``.
"""

import contextlib
import importlib
import io
import json
import os
import subprocess
import sys
from pathlib import Path
from unittest import mock

import pytest
import torch

from torchslam.noise import GroupedNoise

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks"
sys.path.insert(0, str(BENCH))

import common  # noqa: E402

SECTIONS = {  # script -> the section of the performance page its --quick mode writes
    "bench_filter": "bench_filter",
    "bench_rollout": "bench_rollout",
    "bench_psdp": "bench_psdp_quick",
    "bench_classifier": "bench_classifier",
    "bench_scaling": "bench_scaling",
    "bench_leg_pass": "bench_leg_pass",
    "bench_gradient": "bench_gradient",
}
SUBPROCESS = "bench_filter"
QUICK = ["--quick", "--threads", "1"]


def _check_quick_run(stdout: str, page: Path, script: str) -> None:
    """The table is printed and the script's section written, with the machine and the command."""
    assert "| --- |" in stdout, stdout[-2000:]
    text = page.read_text()
    name = SECTIONS[script]
    assert f"<!-- {name}:start -->" in text and f"<!-- {name}:end -->" in text
    assert "Model name" in text or "lscpu" in text
    assert "--quick" in text  # the command is recorded


def _in_process_child(args, *, timeout: float | None = None, env: dict[str, str] | None = None) -> dict:
    """``common.run_child`` without the process: ``python <script> --child <json>`` as ``main()`` here."""
    script, *rest = args
    module = importlib.import_module(Path(script).stem)
    out = io.StringIO()
    with mock.patch.object(sys, "argv", [script, *rest]), mock.patch.dict(os.environ, env or {}):
        with contextlib.redirect_stdout(out):
            module.main()
    for line in reversed(out.getvalue().splitlines()):
        if line.startswith(common.CHILD_TAG):
            return json.loads(line[len(common.CHILD_TAG) :])
    raise RuntimeError(f"child {' '.join(args)} reported nothing:\n{out.getvalue()[-3000:]}")


def _torch_threads(n: int) -> None:
    """``common.set_threads`` for this process: torch only (the BLAS pools of the other tests stay)."""
    assert n >= 1
    torch.set_num_threads(n)


@pytest.mark.parametrize("script", sorted(set(SECTIONS) - {SUBPROCESS}))
def test_quick_mode_in_process(tmp_path, monkeypatch, capsys, script):
    out = tmp_path / "performance.md"
    monkeypatch.setattr(common, "run_child", _in_process_child)
    monkeypatch.setattr(common, "set_threads", _torch_threads)
    monkeypatch.setattr(GroupedNoise, "draw", GroupedNoise.draw)  # bench_rollout wraps it for its profile
    monkeypatch.setattr(sys, "argv", [str(BENCH / f"{script}.py"), *QUICK, "--out", str(out)])
    threads = torch.get_num_threads()
    importlib.import_module(script).main()
    assert torch.get_num_threads() == threads
    _check_quick_run(capsys.readouterr().out, out, script)


def test_quick_mode_end_to_end_in_a_subprocess(tmp_path):
    out = tmp_path / "performance.md"
    r = subprocess.run(
        [sys.executable, str(BENCH / f"{SUBPROCESS}.py"), *QUICK, "--out", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    _check_quick_run(r.stdout, out, SUBPROCESS)


def test_run_child_reads_the_tagged_line_and_reports_a_failure():
    code = (
        "import os, sys; sys.path.insert(0, 'benchmarks'); import common; print('noise'); "
        "common.child_result({'value': os.environ['BENCH_TEST_VALUE']})"
    )
    r = common.run_child(["-c", code], timeout=60, env={"BENCH_TEST_VALUE": "7"})
    assert r["value"] == "7" and r["peak_rss_bytes"] > 0
    with pytest.raises(RuntimeError, match=r"failed \(exit 3\)[\s\S]*boom"):
        common.run_child(["-c", "import sys; print('boom', file=sys.stderr); sys.exit(3)"])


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


@pytest.mark.parametrize("name", common.WORLDS)
def test_a_world_is_what_its_hydra_groups_compose(compose_config, name):
    """``--world <name>`` simulates exactly ``noise=<name> sensor=<name> controller=<name> actions=<name>``."""
    from omegaconf import OmegaConf

    cfg = compose_config("psdp", [f"{g}={name}" for g in common.WORLD_GROUPS])
    world = common.world(name)
    for g in common.WORLD_GROUPS:
        assert world[g] == OmegaConf.to_object(cfg[g]), g
    assert common.world("short_range")["sensor"].max_range == 6.0  # the docs' tables' world


def test_gpu_rows_dry_run_runs_every_job_on_the_cpu(tmp_path, monkeypatch, capsys):
    """benchmarks/gpu_rows.py --dry-run: every job in its --quick mode on the CPU (in this process), the
    page's gpu section written with one heading and table per job, marked as a dry run."""
    import gpu_rows

    monkeypatch.setattr(common, "run_child", _in_process_child)
    monkeypatch.setattr(common, "set_threads", _torch_threads)
    monkeypatch.setattr(GroupedNoise, "draw", GroupedNoise.draw)
    ran = []

    def in_process(script, args, timeout):
        assert "--quick" in args and args[args.index("--device") + 1] == "cpu"
        with mock.patch.object(sys, "argv", [str(BENCH / f"{script}.py"), *args]):
            importlib.import_module(script).main()
        ran.append(script)
        return 0, ""

    monkeypatch.setattr(gpu_rows, "run_script", in_process)
    out = tmp_path / "performance.md"
    assert gpu_rows.main(["--dry-run", "--out", str(out)]) == 0
    assert ran == [j[0] for j in gpu_rows.JOBS]
    text = out.read_text()
    body = text[text.index("<!-- gpu:start -->") : text.index("<!-- gpu:end -->")]
    assert "Dry run on the CPU" in body
    for script in ran:
        assert f"### {script} (" in body
    assert body.count("| --- |") >= len(ran)


@pytest.mark.skipif(torch.cuda.is_available(), reason="machine has CUDA")
def test_gpu_rows_without_cuda_is_refused(tmp_path):
    import gpu_rows

    with pytest.raises(SystemExit, match="cuda is not available here"):
        gpu_rows.main(["--out", str(tmp_path / "p.md")])
    assert not (tmp_path / "p.md").exists()
