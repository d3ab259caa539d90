"""Shared helpers of the benchmark scripts (docs/performance.md): options, the simulated world, machine description,
tables, timing, peak memory in a child process, and the named sections of ``docs/performance.md``.

Every script prints its table(s) and rewrites only its own section of the performance page, the text
between ``<!-- <name>:start -->`` and ``<!-- <name>:end -->``; the shared targets table
(``<!-- targets:start -->``) is merged row by row, keyed by the target's name, so each script updates
only the rows it measures. ``--out`` points the scripts at another file (the tests use a temporary one,
so CI never rewrites the page).

The scripts run as ``python benchmarks/<script>.py`` (this directory is then first on ``sys.path``).
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as _dt
import fcntl
import json
import os
import platform
import resource
import shlex
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUT = ROOT / "docs" / "performance.md"
GIB = 1024**3
MIB = 1024**2
CHILD_TAG = "BENCH_CHILD_RESULT "  # prefix of the JSON line a child process prints

PAGE_HEADER = """# Performance

Measured by the scripts in `benchmarks/`. Each script rewrites only its own section of this
page (between `<!-- name:start -->` / `<!-- name:end -->` markers) and its rows of the targets table,
and records the machine, torch version, thread count, command and date it ran with. The development
machine is a shared 2-core VM: absolute timings are noisy (other jobs load the CPU), so compare the
ratios that were measured side by side in the same run.
"""

TARGETS_HEADER = ["target", "goal", "measured", "status", "source"]

# The worlds a script can simulate: the option name of the Hydra groups conf/<group>/<name>.yaml. The
# scripts default to the calibrated default world (docs/calibration.md), the one training runs in, and say
# which world they ran; "short_range" (the pre-calibration world) reproduces the older tables.
WORLDS = ("short_range", "default")
WORLD_GROUPS = ("noise", "sensor", "controller", "actions")
WORLD_NAMES = {  # as the pages in docs/ say it (the link is relative to docs/)
    "short_range": "the pre-calibration world (`short_range` groups: 6 m sensor, constant range noise, "
    "0.5 s control step; [calibration.md](calibration.md))",
    "default": "the calibrated default world (`conf/*/default.yaml`: 10 m sensor, range-proportional "
    "noise, 1 s control step; [calibration.md](calibration.md))",
}


# options ------------------------------------------------------------------------------------------------
def parser(description: str) -> argparse.ArgumentParser:
    """An argument parser with the options every benchmark shares."""
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--threads", type=int, default=1, help="torch intra-op (and BLAS) threads (default 1)")
    p.add_argument("--quick", action="store_true", help="CI-sized smoke run (seconds)")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help="performance page to update")
    p.add_argument("--no-write", action="store_true", help="print only, do not touch --out")
    p.add_argument("--device", default="cpu", help="torch device (cpu, cuda)")
    return p


def add_world_option(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """``--world {short_range,default}`` (default ``default``, the calibrated world training runs in)."""
    p.add_argument(
        "--world",
        choices=WORLDS,
        default="default",
        help="simulated world: the Hydra groups noise/sensor/controller/actions=<world> "
        "(default: the calibrated default world; short_range: the pre-calibration one; docs/calibration.md)",
    )
    return p


def world(name: str) -> dict[str, Any]:
    """``{"noise": NoiseConfig, "sensor": SensorConfig, "controller": ControllerConfig, "actions":
    ActionConfig}`` of the world ``name`` (:data:`WORLDS`), read from ``conf/<group>/<name>.yaml`` (the files
    the Hydra groups select, so a script runs exactly the world ``<group>=<name>`` composes); the world and
    filter groups have one option each and are the schema defaults."""
    from omegaconf import OmegaConf

    from torchslam.config.sim import ActionConfig, ControllerConfig, NoiseConfig, SensorConfig

    if name not in WORLDS:
        raise SystemExit(f"error: --world: must be one of {', '.join(WORLDS)}, got {name}")
    schemas = {
        "noise": NoiseConfig,
        "sensor": SensorConfig,
        "controller": ControllerConfig,
        "actions": ActionConfig,
    }
    out = {}
    for group in WORLD_GROUPS:
        values = OmegaConf.load(ROOT / "conf" / group / f"{name}.yaml")
        values.pop("defaults", None)
        out[group] = OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(schemas[group]), values))
    return out


def simulator(w: dict[str, Any], flt: Any = None) -> Any:
    """The :class:`~torchslam.rollout.Simulator` of a world of :func:`world` (``flt``: a
    ``FilterConfig``; default the schema's)."""
    from torchslam.config import build
    from torchslam.config.sim import FilterConfig

    flt = FilterConfig() if flt is None else flt
    return build.simulator(noise=w["noise"], sensor=w["sensor"], controller=w["controller"], filter=flt)


def set_threads(n: int) -> None:
    """``n`` torch intra-op threads and ``n`` BLAS/OpenMP threads for numpy and scikit-learn."""
    import torch

    if n < 1:
        raise SystemExit(f"error: --threads: must be >= 1, got {n}")
    torch.set_num_threads(n)
    try:
        from threadpoolctl import threadpool_limits

        threadpool_limits(n)
    except ImportError:  # pragma: no cover - threadpoolctl ships with scikit-learn
        pass


def command_line() -> str:
    """The command that is running, as a user would type it from the repository root."""
    script = Path(sys.argv[0]).resolve()
    with contextlib.suppress(ValueError):
        script = script.relative_to(ROOT)
    return " ".join([".venv/bin/python", shlex.quote(str(script)), *map(shlex.quote, sys.argv[1:])])


# machine ------------------------------------------------------------------------------------------------
def cpu_model() -> str:
    """The ``Model name`` line of ``lscpu`` (``platform.processor()`` where lscpu is missing)."""
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=10).stdout
        for line in out.splitlines():
            if line.strip().startswith("Model name"):
                return line.split(":", 1)[1].strip()
    except (OSError, subprocess.SubprocessError):
        pass
    return platform.processor() or "unknown"


def machine_info(threads: int, device: str = "cpu", world_name: str | None = None) -> dict[str, str]:
    """The machine, versions, load, date and command; with ``world_name``, also the simulated world."""
    import numpy as np
    import torch

    info = {
        "CPU (lscpu Model name)": cpu_model(),
        "logical CPUs": str(os.cpu_count()),
        "torch": torch.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
        "threads": str(threads),
        "device": device,
        "load average at start": " ".join(f"{x:.2f}" for x in os.getloadavg()),
        "date": _dt.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z"),
        "command": f"`{command_line()}`",
    }
    if world_name is not None:
        info["world"] = f"`{world_name}`: {WORLD_NAMES[world_name]}"
    if device.startswith("cuda") and torch.cuda.is_available():
        info["GPU"] = torch.cuda.get_device_name(torch.device(device))
    return info


def info_block(info: dict[str, str]) -> str:
    return "\n".join(f"* {k}: {v}" for k, v in info.items())


# tables -------------------------------------------------------------------------------------------------
def fmt(x: Any, digits: int = 3) -> str:
    """Numbers with ``digits`` significant digits (thousands separators for large ones)."""
    if x is None:
        return "-"
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return str(x)
    if isinstance(x, int):
        return f"{x:,}"
    if x != x:  # nan
        return "nan"
    if abs(x) >= 10 ** (digits - 1):
        return f"{x:,.0f}"
    return f"{x:.{digits}g}"


def table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A GitHub-markdown table (cells formatted by :func:`fmt`)."""
    cells = [[fmt(c) for c in r] for r in rows]
    lines = ["| " + " | ".join(headers) + " |", "| " + " | ".join("---" for _ in headers) + " |"]
    lines += ["| " + " | ".join(r) + " |" for r in cells]
    return "\n".join(lines)


def print_table(title: str, headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """Print ``title`` and the table to stdout; return the markdown."""
    md = table(headers, rows)
    print(f"\n{title}\n{md}", flush=True)
    return md


# timing and memory --------------------------------------------------------------------------------------
def timed(fn: Callable[[], Any], *, min_time: float = 0.2, min_repeats: int = 3, max_repeats: int = 1000):
    """Median wall seconds of one call of ``fn`` (repeated until ``min_time`` and ``min_repeats``).

    Returns ``(median_seconds, best_seconds, repeats)``.
    """
    times: list[float] = []
    t_start = time.perf_counter()
    while len(times) < max_repeats and (len(times) < min_repeats or time.perf_counter() - t_start < min_time):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    times.sort()
    return times[len(times) // 2], times[0], len(times)


def peak_rss_bytes() -> int:
    """Peak resident set size of this process so far (``ru_maxrss``, KiB on Linux)."""
    r = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return int(r) * (1 if sys.platform == "darwin" else 1024)


def current_rss_bytes() -> int:
    """Resident set size now (``/proc/self/statm``; the peak where that is missing)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except OSError:
        return peak_rss_bytes()


def child_result(result: dict[str, Any]) -> None:
    """In a child process: print ``result`` plus its peak RSS as the tagged JSON line the parent reads."""
    result = dict(result, peak_rss_bytes=peak_rss_bytes())
    print(CHILD_TAG + json.dumps(result), flush=True)


def run_child(
    args: Sequence[str], *, timeout: float = 900.0, env: dict[str, str] | None = None
) -> dict[str, Any]:
    """Run ``python <args>`` in a fresh process (one configuration, so ``ru_maxrss`` is its own), with
    ``env`` added to the environment, and return the JSON it reported with :func:`child_result`."""
    r = subprocess.run(
        [sys.executable, *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
        check=False,
        env=None if env is None else {**os.environ, **env},
    )
    for line in reversed(r.stdout.splitlines()):
        if line.startswith(CHILD_TAG):
            return json.loads(line[len(CHILD_TAG) :])
    raise RuntimeError(f"child {' '.join(args)} failed (exit {r.returncode}):\n{r.stderr[-3000:]}")


# the performance page -----------------------------------------------------------------------------------
@contextlib.contextmanager
def _locked(path: Path) -> Iterator[None]:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(str(path) + ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
    with contextlib.suppress(OSError):
        os.unlink(str(path) + ".lock")


def _atomic_write(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def _markers(name: str) -> tuple[str, str]:
    return f"<!-- {name}:start -->", f"<!-- {name}:end -->"


def _replace_section(text: str, name: str, body: str) -> str:
    start, end = _markers(name)
    block = f"{start}\n{body.strip()}\n{end}"
    i, j = text.find(start), text.find(end)
    if i >= 0 and j > i:
        return text[:i] + block + text[j + len(end) :]
    return text.rstrip() + "\n\n" + block + "\n"


def _read_page(path: Path) -> str:
    if path.exists():
        return path.read_text()
    return PAGE_HEADER + "\n" + "\n".join(f"{a}\n{b}" for a, b in (_markers("targets"),)) + "\n"


def write_section(path: Path, name: str, body: str) -> None:
    """Replace (or append) the section ``name`` of the page at ``path``, leaving the rest untouched."""
    with _locked(path):
        _atomic_write(path, _replace_section(_read_page(path), name, body))
    print(f"\nwrote section '{name}' of {path}", flush=True)


def require_section(path: Path, name: str) -> None:
    """Refuse, before any work, a page that has no section ``name`` (the scripts that rewrite a section of
    a docs page other than the performance page, which :func:`write_section` would otherwise append to)."""
    start, _ = _markers(name)
    if start not in path.read_text():
        raise SystemExit(f"error: --out: {path} has no {start} section")


def _section_body(text: str, name: str) -> str | None:
    start, end = _markers(name)
    i, j = text.find(start), text.find(end)
    return text[i + len(start) : j] if i >= 0 and j > i else None


def update_targets(path: Path, rows: Sequence[Sequence[str]]) -> None:
    """Merge ``rows`` (``TARGETS_HEADER`` columns) into the targets table, keyed by the first column.

    A row whose status starts with "not measured" (e.g. an extrapolation from a smaller run) does not
    replace a row that holds a measurement ("met" or "missed")."""
    with _locked(path):
        text = _read_page(path)
        old = _section_body(text, "targets") or ""
        merged: dict[str, list[str]] = {}
        for line in old.splitlines():
            cols = [c.strip() for c in line.strip().strip("|").split("|")]
            if line.startswith("|") and len(cols) == len(TARGETS_HEADER) and cols[0] not in ("target", "---"):
                merged[cols[0]] = cols
        status_col = TARGETS_HEADER.index("status")
        for r in rows:
            r = [str(c) for c in r]
            kept = merged.get(r[0])
            measured = kept is not None and not kept[status_col].startswith("not measured")
            if measured and r[status_col].startswith("not measured"):
                continue
            merged[r[0]] = r
        body = (
            "## Targets\n\nMeasured against the project targets; each row names the script (and section) "
            'that measured it. "not measured" means what it says.\n\n'
            + "\n".join(
                [
                    "| " + " | ".join(TARGETS_HEADER) + " |",
                    "| " + " | ".join("---" for _ in TARGETS_HEADER) + " |",
                ]
                + ["| " + " | ".join(r) + " |" for r in merged.values()]
            )
        )
        _atomic_write(path, _replace_section(text, "targets", body))


def status(value: float | None, goal: float, *, higher_is_better: bool) -> str:
    if value is None:
        return "not measured"
    ok = value >= goal if higher_is_better else value <= goal
    return "met" if ok else "missed"
