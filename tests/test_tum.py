"""TUM trajectory files: round trip, refusals, and evo's APE against our pose RMSE (evo: optional extra)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from test_replay import sim_ekf, simulate_log

from torchslam.datasets import LogFormatError
from torchslam.datasets.tum import read_tum, write_tum
from torchslam.replay import replay, replay_metrics


def test_tum_round_trip(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    t = 1248444188.949 + np.cumsum(rng.uniform(0.001, 0.2, 500))  # MRCLAM-like absolute times [s]
    poses = np.c_[rng.uniform(-5, 5, (500, 2)), rng.uniform(-np.pi, np.pi, 500)]
    poses[7] = np.nan  # no truth at this step: left out
    write_tum(tmp_path / "traj.txt", t, poses, header="test\nsecond line")
    t2, p2 = read_tum(tmp_path / "traj.txt")
    keep = np.isfinite(poses).all(axis=1)
    np.testing.assert_allclose(t2, t[keep], rtol=0, atol=1e-6)
    np.testing.assert_allclose(p2[:, :2], poses[keep, :2], rtol=0, atol=1e-9)
    dth = np.angle(np.exp(1j * (p2[:, 2] - poses[keep, 2])))
    assert np.abs(dth).max() < 1e-8
    lines = (tmp_path / "traj.txt").read_text().splitlines()
    assert lines[:3] == ["# test", "# second line", "# timestamp x y z qx qy qz qw"]
    z, qx, qy = (np.array([float(r.split()[c]) for r in lines[3:]]) for c in (3, 4, 5))
    assert not z.any() and not qx.any() and not qy.any()  # planar: z = 0, rotation about z only


@pytest.mark.parametrize(
    ("row", "words"),
    [
        ("1.0 0 0 0 0 0 0", "expected 8 columns"),
        ("2.0 0 0 0 0 0 0.5 0.5", "quaternion (qx, qy, qz, qw) must have unit norm, got norm 0.707107"),
        ("0.5 0 0 0 0 0 0 1", "non-monotonic timestamp: 0.5 is not after the previous 1.0"),
    ],
)
def test_tum_refusals(tmp_path: Path, row: str, words: str) -> None:
    path = tmp_path / "bad.txt"
    path.write_text("# timestamp x y z qx qy qz qw\n1.0 0 0 0 0 0 0 1\n" + row + "\n")
    with pytest.raises(LogFormatError) as err:
        read_tum(path)
    assert str(err.value).startswith(f"{path}, line 3: ") and words in str(err.value), str(err.value)


def test_evo_ape_equals_pose_rmse(tmp_path: Path) -> None:
    """evo's APE (translation part, no alignment) is our pose_rmse_m; with SE(3) alignment it is smaller."""
    pytest.importorskip("evo", reason="the evo extra is not installed (pip install -e '.[evo]')")
    from evo.core import metrics, sync
    from evo.tools import file_interface

    log = simulate_log(13, T=200)
    with torch.inference_mode():
        result = replay(log, sim_ekf())
    ours = replay_metrics(log, result)["pose_rmse_m"]
    t = 1000.0 + log.step_times
    write_tum(tmp_path / "groundtruth.txt", t, log.true_poses)
    write_tum(tmp_path / "estimate.txt", t, result.poses.numpy())
    ref = file_interface.read_tum_trajectory_file(str(tmp_path / "groundtruth.txt"))
    est = file_interface.read_tum_trajectory_file(str(tmp_path / "estimate.txt"))
    ref, est = sync.associate_trajectories(ref, est)
    assert ref.num_poses == est.num_poses == log.num_steps + 1  # every step associated, one to one
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    assert ape.get_statistic(metrics.StatisticsType.rmse) == pytest.approx(ours, abs=1e-8)
    est.align(ref)  # Umeyama SE(3) alignment (evo_ape -a): can only lower the error
    ape.process_data((ref, est))
    assert ape.get_statistic(metrics.StatisticsType.rmse) <= ours + 1e-12
    # the command line of the issue, as a user runs it
    exe = Path(sys.executable).parent / "evo_ape"
    if exe.exists():
        proc = subprocess.run(
            [str(exe), "tum", "groundtruth.txt", "estimate.txt"], cwd=tmp_path, capture_output=True, text=True
        )
        assert proc.returncode == 0, proc.stderr
        rmse = float(re.search(r"rmse\s+([0-9.]+)", proc.stdout).group(1))
        assert rmse == pytest.approx(ours, abs=1e-6)
