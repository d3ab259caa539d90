"""Multirun sweeps that leave one process: the local parallel launcher (joblib) and the SLURM launcher's
local twin (submitit_local), each a two-job sweep whose job directories hold loadable policies."""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

import torchslam

ROOT = Path(__file__).resolve().parents[1]
TINY = ["horizon=1", "psdp.m1=12", "psdp.num_actions=4", "psdp.cv_folds=0", "example_episodes=0"]


def _sweep(launcher: str, sweep_dir: Path) -> list[Path]:
    r = subprocess.run(
        [sys.executable, str(ROOT / "train" / "psdp.py"), "-m", f"hydra/launcher={launcher}"]
        + ["noise.sigma_theta=0.05,0.5", *TINY, f"hydra.sweep.dir={sweep_dir}"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    jobs = sorted(p.parent.parent for p in sweep_dir.glob("*/policy/manifest.json"))
    assert len(jobs) == 2, list(sweep_dir.iterdir())
    sig = sorted(
        json.loads((j / "policy" / "manifest.json").read_text())["config"]["noise"]["sigma_theta"]
        for j in jobs
    )
    assert sig == [0.05, 0.5]
    for j in jobs:
        assert "," not in j.name and "=" not in j.name  # a job directory passes back as checkpoint=<dir>
        assert torchslam.load_policy(j).horizon == 1
    return jobs


@pytest.mark.slow
@pytest.mark.skipif(
    importlib.util.find_spec("hydra_plugins.hydra_joblib_launcher") is None, reason="pip install -e .[sweep]"
)
def test_parallel_sweep_through_joblib(tmp_path):
    _sweep("parallel", tmp_path)


@pytest.mark.slow
@pytest.mark.skipif(
    importlib.util.find_spec("hydra_plugins.hydra_submitit_launcher") is None,
    reason="pip install -e .[sweep]",
)
def test_cluster_sweep_through_submitit_local(tmp_path):
    _sweep("slurm_local", tmp_path)
    assert (tmp_path / ".submitit").is_dir()  # the per-job logs a SLURM sweep keeps
