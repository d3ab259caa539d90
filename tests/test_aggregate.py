"""train/aggregate.py: a multirun's jobs in one table (CSV and plot), training and evaluation sweeps."""

import csv
import shlex
import subprocess
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from torchslam.config.callbacks import SweepSummary, plot_command
from train import aggregate

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def sweeps(tmp_path_factory, compose_config):
    """Two training jobs (noise 0.05, 0.5) and two evaluations of the first (3 and 6 landmarks), laid out
    as Hydra multiruns lay out their job directories."""
    from train.evaluate import run
    from train.psdp import train

    root = tmp_path_factory.mktemp("sweeps")
    tiny = ["horizon=1", "psdp.m1=12", "psdp.num_actions=4", "psdp.cv_folds=2", "example_episodes=0"]
    for i, s in enumerate((0.05, 0.5)):
        train(
            compose_config("psdp", [*tiny, f"noise.sigma_theta={s}"]),
            root / "train" / f"{i}_noise.sigma_theta-{s}",
        )
    ckpt = root / "train" / "0_noise.sigma_theta-0.05"
    for i, n in enumerate((6, 3)):
        ov = [
            f"checkpoint={ckpt}",
            "eval.trials=4",
            "eval.waypoints=1",
            "plot.enabled=false",
            f"world.num_landmarks={n}",
        ]
        run(compose_config("evaluate", ov), root / "eval" / f"{i}_world.num_landmarks-{n}")
    return root


def test_training_and_evaluation_sweeps(sweeps, compose_config):
    tr = aggregate.aggregate(compose_config("aggregate", [f"sweep={sweeps / 'train'}"]))
    assert tr["swept"] == ["noise.sigma_theta"] and tr["x"] == "noise.sigma_theta"
    assert [r["noise.sigma_theta"] for r in tr["rows"]] == [0.05, 0.5]
    assert "step_1.cv_policy_beats_hand_fraction" in tr["metrics"]
    ev = aggregate.aggregate(compose_config("aggregate", [f"sweep={sweeps / 'eval'}"]))
    assert ev["swept"] == ["world.num_landmarks"] and [r["world.num_landmarks"] for r in ev["rows"]] == [6, 3]
    assert ev["metrics"] == list(aggregate.EVAL_METRICS)
    assert all(0 <= r["win_rate.pose_trace"] <= 1 for r in ev["rows"])
    rows = list(csv.DictReader(aggregate.to_csv(ev["rows"]).splitlines()))
    assert rows[1]["world.num_landmarks"] == "3" and "rl.pose_trace" in rows[1]


@pytest.mark.parametrize(
    "overrides, needle",
    [
        (["sweep=/nonexistent"], "sweep: not a directory"),
        (["x=world.size"], "x: 'world.size' is not a key"),
        (["metrics=[nope]"], "metrics: not columns"),
    ],
)
def test_bad_input_is_one_line(sweeps, compose_config, overrides, needle):
    ov = [f"sweep={sweeps / 'eval'}", *overrides] if "sweep=" not in overrides[0] else overrides
    with pytest.raises(ValueError, match=f"^{needle}"):
        aggregate.aggregate(compose_config("aggregate", ov))


def test_script_writes_csv_and_plot(sweeps, tmp_path, capsys):
    """The multirun's closing hint is a command that runs as printed, from another directory too."""
    cfg = OmegaConf.create({"hydra": {"sweep": {"dir": str(sweeps / "eval")}}})
    SweepSummary().on_multirun_end(cfg)
    hint = capsys.readouterr().out.strip().splitlines()[-1]
    assert hint.split("; plot: ")[1] == plot_command(sweeps / "eval")
    r = subprocess.run(
        shlex.split(hint.split("; plot: ")[1]), capture_output=True, text=True, timeout=120, cwd=tmp_path
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert "| job | world.num_landmarks |" in r.stdout
    assert (sweeps / "eval" / "aggregate.csv").is_file()
    assert (sweeps / "eval" / "aggregate.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
