#!/usr/bin/env python
"""Every GPU row of ``docs/performance.md`` in one command (under 5 minutes on one GPU): the filter, the
rollout engine's torch loop, classifier inference and PSDP (m1 = 125, extrapolated to the paper's scale)
with ``--device cuda``, in the calibrated default world; the tables go into the page's ``gpu`` section.

    .venv/bin/python benchmarks/gpu_rows.py               # on a machine with CUDA (torch CUDA build)
    .venv/bin/python benchmarks/gpu_rows.py --dry-run     # the same jobs on the CPU in --quick mode

Each job is one of the benchmark scripts in its own process, writing to a scratch page; the sections it
wrote are copied into the ``gpu`` section of ``--out`` under one heading per job, with the GPU's name, the
command and the date (the scripts' own ``--device`` option records the GPU in each table's header).
``--dry-run`` runs every job on the CPU in its ``--quick`` mode (seconds each) and writes the section as the
real run would, marked as a dry run: it checks the plumbing, it measures nothing worth keeping
(``tests/test_benchmarks.py`` runs it with ``--out`` a temporary page). The compiled kernels (the filter
step, the whole-leg pass, the SVM inference) are CPU-only; on the GPU the torch code runs.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import common
import torch

BENCH = Path(__file__).resolve().parent
# (script, the section it writes, its GPU arguments): sized to finish together in under 5 minutes
JOBS = (
    (
        "bench_filter",
        "bench_filter",
        ["--batch", "1000", "10000", "100000", "--landmarks", "10", "--dtypes", "float32", "float64"],
    ),
    ("bench_leg_pass", "bench_leg_pass", ["--states", "125", "--repeats", "2", "--thread-counts", "1"]),
    ("bench_classifier", "bench_classifier", ["--rows", "160000"]),
    ("bench_psdp", "bench_psdp", ["--m1", "125", "--horizons", "1", "4", "--world", "default"]),
)
QUICK_SECTIONS = {"bench_psdp": "bench_psdp_quick"}  # the section a --quick run writes instead


def run_script(script: str, args: list[str], timeout: float) -> tuple[int, str]:
    """``python benchmarks/<script>.py <args>`` in its own process: exit status and the tail of its output."""
    try:
        r = subprocess.run(
            [sys.executable, str(BENCH / f"{script}.py"), *args],
            capture_output=True,
            text=True,
            timeout=timeout,
            cwd=BENCH.parent,
            check=False,
        )
    except subprocess.TimeoutExpired:
        return 124, f"timed out after {timeout:.0f} s"
    return r.returncode, (r.stdout + r.stderr)[-3000:]


def _section(text: str, name: str) -> str | None:
    m = re.search(rf"<!-- {name}:start -->\n(.*?)\n<!-- {name}:end -->", text, re.S)
    return None if m is None else m.group(1)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--dry-run", action="store_true", help="the same jobs on the CPU, --quick (seconds)")
    p.add_argument("--device", default="cuda", help="the GPU (default cuda)")
    p.add_argument(
        "--out",
        type=Path,
        help="performance page to update (default docs/performance.md; dry run: a scratch page)",
    )
    p.add_argument("--job-timeout", type=float, default=150.0, help="seconds per job")
    p.add_argument("--only", nargs="+", choices=[j[0] for j in JOBS], help="run only these jobs")
    args = p.parse_args(argv)
    device = "cpu" if args.dry_run else args.device
    out = args.out or (
        Path(tempfile.gettempdir()) / "gpu_rows_dry_run.md" if args.dry_run else common.DEFAULT_OUT
    )
    if not args.dry_run and not (device.startswith("cuda") and torch.cuda.is_available()):
        raise SystemExit(f"error: --device: {device} is not available here (use --dry-run on a CPU machine)")
    gpu = torch.cuda.get_device_name(torch.device(device)) if device.startswith("cuda") else "none (dry run)"
    jobs = [j for j in JOBS if args.only is None or j[0] in args.only]
    parts, failed, t_all = [], [], time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        page = Path(tmp) / "gpu.md"
        for script, section, gpu_args in jobs:
            job_args = ["--quick", "--threads", "1"] if args.dry_run else list(gpu_args)
            job_args += ["--device", device, "--out", str(page)]
            t0 = time.perf_counter()
            rc, tail = run_script(script, job_args, args.job_timeout)
            sec = time.perf_counter() - t0
            name = QUICK_SECTIONS.get(section, section) if args.dry_run else section
            body = _section(page.read_text(), name) if page.exists() else None
            status = "ok" if rc == 0 and body is not None else f"failed (exit {rc})"
            print(f"  {script:18s} {status:18s} {sec:6.1f} s", flush=True)
            cmd = f"python benchmarks/{script}.py {' '.join(job_args[:-2])}"
            if rc != 0 or body is None:
                failed.append(script)
                parts.append(f"### {script}\n\n`{cmd}`: {status}, no rows.\n\n    {tail[-500:]}")
                continue
            body = re.sub(r"^## ", "#### ", body, flags=re.M)  # the job's headings under this section's
            body = re.sub(r"^### ", "##### ", body, flags=re.M)
            parts.append(f"### {script} ({sec:.0f} s)\n\n`{cmd}`\n\n{body}")
    total = time.perf_counter() - t_all
    head = (
        "## GPU\n\n"
        + (
            "**Dry run on the CPU (`--dry-run`): the plumbing only, no GPU row measured.**\n\n"
            if args.dry_run
            else ""
        )
        + f"Produced by `python benchmarks/gpu_rows.py` in {total:.0f} s (GPU: {gpu}; "
        f"{time.strftime('%Y-%m-%d %H:%M %Z')}). The compiled kernels are CPU-only: on the GPU the filter, "
        "the rollout's torch loop and the SVM's torch inference run.\n\n"
    )
    common.write_section(out, "gpu", head + "\n\n".join(parts))
    if failed:
        print(f"failed: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
