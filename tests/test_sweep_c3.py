"""train/sweep_c3.py (Fig. 1 / C3): the commands it launches, and the collection of a sweep's evaluations."""

import subprocess
import sys
from pathlib import Path

import pytest

from train import sweep_c3

ROOT = Path(__file__).resolve().parents[1]


def test_dry_run_prints_the_two_multiruns(compose_config, tmp_path, capsys):
    sweep_c3.sweep(
        compose_config("sweep_c3", [f"dir={tmp_path}", "dry_run=true", "train_args=['psdp.m1=10']"])
    )
    train, evaluate = capsys.readouterr().out.strip().splitlines()
    assert "train/psdp.py -m experiment=paper_one_step noise.sigma_theta=0.01,0.03,0.1,0.3,1.0" in train
    assert f"hydra.sweep.dir={tmp_path}/train" in train and train.endswith("psdp.m1=10")
    assert "noise.sigma_trans" not in train  # the training world's own translation noise
    sweep_c3.sweep(compose_config("sweep_c3", [f"dir={tmp_path}", "dry_run=true", "sigma_trans='0.01,0.05'"]))
    assert "noise.sigma_theta=0.01,0.03,0.1,0.3,1.0 noise.sigma_trans=0.01,0.05" in capsys.readouterr().out
    assert (
        "train/evaluate.py -m eval_experiment=c3" in evaluate
        and f"hydra.sweep.dir={tmp_path}/eval" in evaluate
    )


def test_collect_sorts_by_noise_and_draws_the_figure(compose_config, tmp_path, capsys):
    from train.evaluate import run

    for i, theta in enumerate((0.3, 0.03)):  # hand vs hand at two noise values, out of order
        ov = [
            "checkpoint=hand",
            "eval.trials=3",
            "eval.waypoints=1",
            "plot.enabled=false",
            f"noise.sigma_theta={theta}",
            "noise.sigma_trans=0.05",
        ]
        run(compose_config("evaluate", ov), tmp_path / "eval" / str(i))
    out = tmp_path / "c3.png"
    rows = sweep_c3.collect(sweep_c3.SweepC3Config(dir=str(tmp_path), out=str(out)), tmp_path)
    assert [r["config"]["effective"]["noise"]["sigma_theta"] for r in rows] == [0.03, 0.3]
    text = capsys.readouterr().out
    assert "| 0.03 | 0.05 | 0.6 |" in text and "| 0.3 | 0.05 | 6 |" in text
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    "overrides, needle",
    [(["stage=plot"], "stage: must be one of"), (["stage=evaluate"], "dir: no trained checkpoints")],
)
def test_bad_input_is_one_line(compose_config, tmp_path, overrides, needle):
    with pytest.raises(ValueError, match=f"^{needle}"):
        sweep_c3.sweep(compose_config("sweep_c3", [f"dir={tmp_path}", *overrides]))


def test_script_dry_run(tmp_path):
    # `train_preset=` (not `experiment=`, which Hydra reads as the config group) picks the training world
    r = subprocess.run(
        [
            sys.executable,
            str(ROOT / "train" / "sweep_c3.py"),
            "stage=train",
            f"dir={tmp_path}",
            "dry_run=true",
            "train_preset=short_range_one_step",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert "train/psdp.py -m experiment=short_range_one_step" in r.stdout
