"""Reliability: resumable and deterministic training, no data loss, clear errors, robust numerics."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from torchslam import MotionModel, RangeBearingSensor, initial_belief
from torchslam.noise import GroupedNoise
from torchslam.policy.svm import SVMClassifier
from torchslam.psdp import PSDP, PSDPSettings
from torchslam.rollout import Simulator
from torchslam.spline import sample_action_set

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "train" / "psdp.py"
RUN = [
    "horizon=3",
    "psdp.m1=40",
    "psdp.num_actions=8",
    "psdp.cv_folds=0",
    "example_episodes=0",
    "num_threads=1",
]


def _cmd(args):
    return [sys.executable, str(SCRIPT), *args]


def _run(args, timeout=300):
    return subprocess.run(_cmd(args), cwd=ROOT, capture_output=True, text=True, timeout=timeout)


def _checksums(run_dir):
    m = json.loads((run_dir / "policy" / "manifest.json").read_text())
    return m, {t: s["sha256"] for t, s in m["steps"].items()}


@pytest.fixture(scope="module")
def reference_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("reference")
    r = _run([*RUN, f"hydra.run.dir={d}"])
    assert r.returncode == 0, r.stderr[-2000:]
    return d


def test_same_command_twice_gives_the_same_policy(reference_run, tmp_path):
    r = _run([*RUN, f"hydra.run.dir={tmp_path}"])
    assert r.returncode == 0, r.stderr[-2000:]
    assert _checksums(tmp_path)[1] == _checksums(reference_run)[1]


def test_sigkill_then_resume_reproduces_the_uninterrupted_run(reference_run, tmp_path):
    proc = subprocess.Popen(
        _cmd([*RUN, f"hydra.run.dir={tmp_path}"]),
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    manifest = tmp_path / "policy" / "manifest.json"
    deadline = time.time() + 240
    try:
        while time.time() < deadline:
            if manifest.exists() and "3" in json.loads(manifest.read_text() or "{}").get("steps", {}):
                break
            if proc.poll() is not None:
                pytest.fail("training finished or died before the first step was saved")
            time.sleep(0.02)
        else:
            pytest.fail("no step saved in time")
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    m, _ = _checksums(tmp_path)
    assert not m["complete"], "the run was not interrupted; make the later steps longer"
    assert not list((tmp_path / "policy").glob("*.tmp")), "no half-written file is left behind"
    r = _run([*RUN, "resume=true", f"hydra.run.dir={tmp_path}"])
    assert r.returncode == 0, r.stderr[-2000:]
    assert "resuming" in r.stdout
    m, sums = _checksums(tmp_path)
    assert m["complete"] and m["resumed"]
    assert sums == _checksums(reference_run)[1]
    # TensorBoard events of both launches are kept
    assert len(list((tmp_path / "tb").glob("events.out.tfevents*"))) >= 2
    # one Hydra snapshot per launch, none overwritten
    assert len(list((tmp_path / ".hydra").glob("*/config.yaml"))) == 2


def test_existing_run_is_never_overwritten(reference_run):
    before = {p: p.read_bytes() for p in (reference_run / "policy").iterdir()}
    r = _run([*RUN, "seed=7", f"hydra.run.dir={reference_run}"])
    assert r.returncode == 2
    assert "already holds a PSDP run" in r.stderr and "resume=true" in r.stderr
    assert "Traceback" not in r.stderr
    assert {p: p.read_bytes() for p in (reference_run / "policy").iterdir()} == before


def test_resume_with_a_different_config_is_refused_naming_the_keys(reference_run):
    r = _run([*RUN, "resume=true", "noise.sigma_theta=0.1", "psdp.m1=41", f"hydra.run.dir={reference_run}"])
    assert r.returncode == 2
    assert "noise.sigma_theta" in r.stderr and "psdp.m1" in r.stderr and "Traceback" not in r.stderr


def test_resume_of_a_complete_run_does_nothing(reference_run):
    r = _run([*RUN, "resume=true", f"hydra.run.dir={reference_run}"])
    assert r.returncode == 0 and "already complete" in r.stdout


@pytest.mark.parametrize(
    "args, needle",
    [
        (["psdp.m2=0"], "psdp.m2: must be an integer >= 1, got 0"),
        (["psdp.num_actions=0"], "psdp.num_actions: must be an integer >= 1, got 0"),
        (["psdp.chunk_size=-3"], "psdp.chunk_size"),
        (["noise.sigma_trans=inf"], "noise.sigma_trans: must be finite, got inf"),
        (["noise.sigma_theta=-0.1"], "noise.sigma_theta: must be >= 0, got -0.1"),
        (["sensor.sigma_range=0"], "sensor.sigma_range: must be > 0"),
        (["world.min_travel=30", "world.max_travel=40"], "cannot fit"),
        (["world.num_landmarks=-1"], "world.num_landmarks"),
        (["controller.max_steps=0"], "controller.max_steps"),
        (["dtype=float16"], "dtype"),
    ],
)
def test_bad_input_fails_fast_with_one_line(tmp_path, args, needle):
    r = _run([*args, f"hydra.run.dir={tmp_path}"], timeout=120)
    assert r.returncode == 2, r.stderr
    lines = [ln for ln in r.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in lines[0], r.stderr
    assert not (tmp_path / "policy").exists()


def test_zero_landmarks_still_trains(tmp_path):
    r = _run(
        [
            "horizon=1",
            "psdp.m1=12",
            "psdp.num_actions=4",
            "psdp.cv_folds=0",
            "example_episodes=1",
            "world.num_landmarks=0",
            "num_threads=1",
            f"hydra.run.dir={tmp_path}",
        ]
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert _checksums(tmp_path)[0]["complete"]


# numerics ---------------------------------------------------------------------------------------------
F64 = torch.float64


@pytest.mark.parametrize("hand", [False, True])
def test_degenerate_geometry_gives_finite_results(hand):
    sim = Simulator(MotionModel(), RangeBearingSensor())
    pose = torch.tensor([[5.0, 5.0, 0.0], [5.0, 5.0, 0.0], [5.0, 5.0, 0.3]], dtype=F64)
    goal = torch.tensor([[5.0, 5.0], [-3.0, 5.0], [12.0, 7.0]], dtype=F64)  # zero-length, behind, normal
    # robot exactly on top of a landmark, and a landmark on the goal
    lms = torch.tensor([[[5.0, 5.0], [-3.0, 5.0]]] * 3, dtype=F64)
    bel = initial_belief(pose, 1e-3 * torch.eye(3, dtype=F64), 2)
    act = None if hand else torch.tensor([[0.5, 0.0, 0.5]] * 3, dtype=F64)
    res = sim.leg(
        true_pose=pose, belief=bel, landmarks=lms, goal=goal, action=act, noise=GroupedNoise.independent(3, 0)
    )
    for f in ("pose_trace", "pose_det", "map_trace", "map_sse", "path_length", "max_abs_turn"):
        assert torch.isfinite(getattr(res, f)).all(), f
    assert torch.isfinite(res.belief.cov).all() and res.reached.all()
    assert res.steps[0] == 0 and res.path_length[0] == 0  # a zero-length leg is done before it starts


def test_nan_in_a_batch_is_reported_with_its_index():
    sim = Simulator(MotionModel(), RangeBearingSensor())
    s = PSDPSettings(horizon=1, m1=6, num_landmarks=4, seed=1)
    learner = PSDP(
        sim,
        sample_action_set(4),
        s,
        pose_cov=1e-3 * torch.eye(3, dtype=F64),
        make_classifier=lambda t: SVMClassifier(),
        dtype=F64,
    )
    states = learner.start_states(1)
    cov = states.belief.cov.clone()
    cov[4, 0, 0] = float("nan")
    bad = states._replace(belief=states.belief._replace(cov=cov))
    with pytest.raises(FloatingPointError, match="state 4"):
        learner.value_states(1, bad, [])
    assert np.isfinite(learner.value_states(1, states, []).values).all()
