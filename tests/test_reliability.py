"""Reliability: resumable and deterministic training, no data loss, clear errors, robust numerics."""

import json
import os
import shutil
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
from torchslam.runs import RunError
from torchslam.spline import sample_action_set
from torchslam.world import WorldSettings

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


def _train(compose_config, run_dir, overrides=()):
    from train.psdp import train

    return train(compose_config("psdp", [*RUN, *overrides]), Path(run_dir))


def _checksums(run_dir):
    m = json.loads((run_dir / "policy" / "manifest.json").read_text())
    return m, {t: s["sha256"] for t, s in m["steps"].items()}


@pytest.fixture(scope="module")
def reference_run(tmp_path_factory, compose_config):
    d = tmp_path_factory.mktemp("reference")
    _train(compose_config, d)
    return d


def test_same_command_twice_gives_the_same_policy(reference_run, tmp_path, compose_config):
    _train(compose_config, tmp_path)
    assert _checksums(tmp_path)[1] == _checksums(reference_run)[1]
    for name in ("step_1.npz", "step_2.npz", "step_3.npz", "data_3.npz"):
        assert (tmp_path / "policy" / name).read_bytes() == (reference_run / "policy" / name).read_bytes()


def test_sigkill_then_resume_reproduces_the_uninterrupted_run(reference_run, tmp_path, run_script, capsys):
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
    # the resume in-process (the kill needed the process): the saved config, no override retyped
    status = run_script("train/psdp.py", ["resume=true", f"hydra.run.dir={tmp_path}"])
    r = capsys.readouterr()
    assert status == 0, r.err[-2000:]
    assert "resuming" in r.out
    m, sums = _checksums(tmp_path)
    assert m["complete"] and m["resumed"]
    assert sums == _checksums(reference_run)[1]
    # TensorBoard events of both launches are kept
    assert len(list((tmp_path / "tb").glob("events.out.tfevents*"))) >= 2
    # one Hydra snapshot per launch, none overwritten
    assert len(list((tmp_path / ".hydra").glob("*/config.yaml"))) == 2


def test_ctrl_c_is_one_line_naming_the_resume_command(tmp_path):
    # more states than RUN's (step 3 about 1 s, steps 2 and 1 several): the interrupt arrives mid-run even on a
    # loaded machine, where with RUN's 40 states the run could finish first and the test skip itself
    proc = subprocess.Popen(
        _cmd([*RUN, "psdp.m1=1000", f"hydra.run.dir={tmp_path}"]),
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    manifest = tmp_path / "policy" / "manifest.json"
    deadline = time.time() + 240
    while time.time() < deadline and proc.poll() is None:
        if manifest.exists() and "3" in json.loads(manifest.read_text() or "{}").get("steps", {}):
            break
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    if proc.returncode == 0:
        pytest.skip("the run finished before the interrupt arrived")
    assert proc.returncode == 130, err
    assert (
        err.strip()
        == f"interrupted: the finished steps are saved; continue with resume=true hydra.run.dir={tmp_path}"
    )
    assert (
        not json.loads(manifest.read_text())["complete"] and "3" in json.loads(manifest.read_text())["steps"]
    )


def test_existing_run_is_never_overwritten(reference_run, run_script, capsys):
    before = {p: p.read_bytes() for p in (reference_run / "policy").iterdir()}
    assert run_script("train/psdp.py", [*RUN, "seed=7", f"hydra.run.dir={reference_run}"]) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "already holds a PSDP run" in lines[0] and "resume=true" in lines[0], err
    assert {p: p.read_bytes() for p in (reference_run / "policy").iterdir()} == before


def test_discard_unused_removes_only_what_hydra_wrote(tmp_path):
    from torchslam.runs import discard_unused

    launch = tmp_path / "launch"
    (launch / ".hydra" / "2026_1").mkdir(parents=True)
    (launch / ".hydra" / "2026_1" / "config.yaml").write_text("a: 1\n")
    (launch / "psdp.log").write_text("")
    assert discard_unused(launch) and not launch.exists()
    for extra in ("policy/manifest.json", "metrics.json", "notes.txt"):
        keep = tmp_path / extra.replace("/", "_")
        (keep / ".hydra").mkdir(parents=True)
        (keep / extra).parent.mkdir(parents=True, exist_ok=True)
        (keep / extra).write_text("{}")
        assert not discard_unused(keep) and (keep / extra).is_file() and (keep / ".hydra").is_dir()
    assert not discard_unused(tmp_path / "absent")


def _partial_copy(reference_run, dst, keep=("3",)):
    """A copy of the reference run as if killed after steps ``keep`` (the later steps' files removed)."""
    shutil.copytree(reference_run / "policy", dst / "policy")
    m = json.loads((dst / "policy" / "manifest.json").read_text())
    m["steps"] = {t: e for t, e in m["steps"].items() if t in keep}
    m["complete"] = False
    for k in ("wall_seconds", "peak_rss_mib"):
        m.pop(k, None)
    (dst / "policy" / "manifest.json").write_text(json.dumps(m))
    return m


def test_resume_from_the_saved_config_alone(reference_run, tmp_path, compose_config):
    from train.psdp import train

    _partial_copy(reference_run, tmp_path)
    # the defaults differ from the saved run (horizon, m1, actions, ...); only resume=true is given
    run = train(compose_config("psdp", ["resume=true"]), tmp_path, given=["resume"])
    assert run.complete and run.resumed and run.manifest["config"]["psdp"]["m1"] == 40
    assert _checksums(tmp_path)[1] == _checksums(reference_run)[1]


def test_resume_refuses_a_given_key_that_differs(reference_run, tmp_path, compose_config):
    from train.psdp import train

    m = _partial_copy(reference_run, tmp_path)
    with pytest.raises(RunError) as e:
        train(compose_config("psdp", ["resume=true", "psdp.m1=41"]), tmp_path, given=["resume", "psdp.m1"])
    assert "in 1 key(s): psdp.m1 (saved 40, now 41)" in str(e.value)
    assert json.loads((tmp_path / "policy" / "manifest.json").read_text()) == m  # untouched


def test_resume_of_a_run_that_predates_a_key_needs_the_key_given(reference_run, tmp_path, compose_config):
    """A key added to the schema after a run was saved: its default need not be what that run did, so a
    resume is refused, naming the key, until the command line states it; then the run finishes as before."""
    from train.psdp import train

    m = _partial_copy(reference_run, tmp_path)
    del m["config"]["psdp"]["m2"]  # as if saved before psdp.m2 existed
    (tmp_path / "policy" / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(RunError) as e:
        train(compose_config("psdp", ["resume=true"]), tmp_path, given=["resume"])
    assert "psdp.m2 (absent from the saved run, which predates it" in str(e.value)
    assert json.loads((tmp_path / "policy" / "manifest.json").read_text()) == m  # untouched
    m2 = compose_config("psdp", RUN).psdp.m2
    run = train(
        compose_config("psdp", ["resume=true", f"psdp.m2={m2}"]), tmp_path, given=["resume", "psdp.m2"]
    )
    assert run.complete and _checksums(tmp_path)[1] == _checksums(reference_run)[1]


def test_resume_with_a_different_config_is_refused_naming_the_keys(reference_run, compose_config):
    before = {p: p.read_bytes() for p in (reference_run / "policy").iterdir()}
    with pytest.raises(RunError) as e:
        _train(compose_config, reference_run, ["resume=true", "noise.sigma_theta=0.1", "psdp.m1=41"])
    msg = str(e.value)
    assert (
        "2 key(s)" in msg
        and "noise.sigma_theta (saved 0.3, now 0.1)" in msg
        and "psdp.m1 (saved 40, now 41)" in msg
    )
    assert {p: p.read_bytes() for p in (reference_run / "policy").iterdir()} == before


def test_resume_of_a_complete_run_does_nothing(reference_run, compose_config, caplog):
    before = {p: p.read_bytes() for p in (reference_run / "policy").iterdir()}
    with caplog.at_level("INFO"):
        run = _train(compose_config, reference_run, ["resume=true", "num_threads=0"])  # a resume-free key
    assert run.complete and "already complete" in caplog.text
    assert {p: p.read_bytes() for p in (reference_run / "policy").iterdir()} == before


def test_zero_landmarks_still_trains(tmp_path, compose_config):
    from train.psdp import train

    cfg = compose_config(
        "psdp",
        ["horizon=1", "psdp.m1=12", "psdp.num_actions=4", "psdp.cv_folds=0"]
        + ["example_episodes=1", "world.num_landmarks=0", "num_threads=1"],
    )
    train(cfg, tmp_path)
    assert _checksums(tmp_path)[0]["complete"] and (tmp_path / "examples.png").is_file()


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
    for f in ("pose_trace", "pose_det", "map_trace_mapped", "map_sse_mapped", "path_length", "max_abs_turn"):
        assert torch.isfinite(getattr(res, f)).all(), f
    assert torch.isfinite(res.belief.cov).all() and res.reached.all()
    assert res.steps[0] == 0 and res.path_length[0] == 0  # a zero-length leg is done before it starts


def test_nan_in_a_batch_is_reported_with_its_index():
    sim = Simulator(MotionModel(), RangeBearingSensor())
    s = PSDPSettings(horizon=1, m1=6, world=WorldSettings(num_landmarks=4), seed=1)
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
