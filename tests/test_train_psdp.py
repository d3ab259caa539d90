"""train/psdp.py with tiny budgets: one subprocess run (CleanRL style), the rest in-process through
``train(cfg, run_dir)`` (lightning-hydra-template style). Config errors: tests/test_config.py."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

import torchslam

ROOT = Path(__file__).resolve().parents[1]
TINY = [
    "psdp.m1=24",
    "psdp.num_actions=8",
    "horizon=2",
    "psdp.cv_folds=2",
    "example_episodes=1",
    "num_threads=1",
]


def _run(args, timeout=300):
    env = dict(os.environ, HYDRA_FULL_ERROR="0")
    return subprocess.run(
        [sys.executable, str(ROOT / "train" / "psdp.py"), *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
    )


def _check_run(run_dir, policy):
    manifest = json.loads((run_dir / "policy" / "manifest.json").read_text())
    assert manifest["complete"] and manifest["horizon"] == 2 and manifest["policy"] == policy
    for t in ("1", "2"):
        st = manifest["steps"][t]
        assert sum(st["label_histogram"]) == 24 and len(st["label_histogram"]) == 8
        assert 0 <= st["train_accuracy"] <= 1 and 0 <= st["cv_accuracy"] <= 1
        assert set(st["seconds"]) == {"simulation", "inference", "fit", "cross_validation"}
        assert st["value_best_mean"] >= st["value_policy_mean"] - 1e-12
        assert st["labels"] == "argmax" and st["label_bandwidth"] is None
        with np.load(run_dir / "policy" / st["data"]["file"], allow_pickle=False) as d:
            # the state of step t: the waypoints still to come (t..T), 2 features each
            assert d["values"].shape == (24, 8) and d["features"].shape == (24, 2 * (3 - int(t)))
            assert (d["labels"] == d["values"].argmax(1)).all() and d["hand_values"].shape == (24,)
    assert manifest["config"]["psdp"]["m1"] == 24 and manifest["num_actions"] == 8
    assert 50 < manifest["peak_rss_mib"] < 16384
    assert any(p.name.startswith("events.out.tfevents") for p in (run_dir / "tb").iterdir())
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    ea = EventAccumulator(str(run_dir / "tb"))
    ea.Reload()  # the HParams tab: the run's settings and step 1's numbers, comparable across a sweep
    assert "_hparams_/session_start_info" in ea.PluginTagToContent("hparams")
    assert {"hparams/value_policy_mean", "hparams/wall_seconds", "train/train_accuracy"} <= set(
        ea.Tags()["scalars"]
    )
    # the curves' x axis is the policy step t = 1..T (pi_1 left), whatever order PSDP trains them in
    acc = {e.step: e.value for e in ea.Scalars("train/train_accuracy")}
    assert sorted(acc) == [1, 2] and acc[1] == pytest.approx(manifest["steps"]["1"]["train_accuracy"])
    assert (run_dir / "examples.png").stat().st_size > 1000
    assert (run_dir / "config.yaml").is_file()  # the run's resolved config, written once
    pol = torchslam.load_policy(run_dir)
    assert pol.act(1, torch.zeros(3, 3), torch.rand(3, 2, 2) * 10).shape == (3, 3)
    return manifest


def test_script_end_to_end_writes_a_loadable_policy(tmp_path):
    """The one subprocess run of train/psdp.py: Hydra's run directory, logging and exit status."""
    r = _run(["policy=svm", *TINY, f"hydra.run.dir={tmp_path}"])
    assert r.returncode == 0, r.stderr[-3000:]
    assert str(tmp_path) in r.stdout and "tensorboard --logdir" in r.stdout
    assert "torchslam.load_policy" in r.stdout and "pi_1:" in r.stdout
    _check_run(tmp_path, "svm")
    assert len(list((tmp_path / ".hydra").glob("*/config.yaml"))) == 1  # Hydra's snapshot of this launch
    assert (tmp_path / "psdp.log").read_text().strip(), "the log file records what the console showed"


def test_script_bad_value_is_one_line_and_starts_no_run(tmp_path, run_script, capsys):
    """The script's refusals, in-process: its ``__main__`` block with the command line's arguments."""
    assert run_script("train/psdp.py", ["psdp.m1=-5", f"hydra.run.dir={tmp_path}"]) == 2
    lines = [ln for ln in capsys.readouterr().err.strip().splitlines() if ln.strip()]
    assert lines == ["error: psdp.m1: must be an integer >= 1, got -5"], lines
    assert not tmp_path.exists(), "a refused launch leaves no (empty) run directory behind"
    assert run_script("train/psdp.py", ["experiment=smok", f"hydra.run.dir={tmp_path}"]) == 2  # a typo
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: experiment: no option 'smok' (options: ")
    assert len(err.splitlines()) == 1 and not tmp_path.exists()


def test_training_in_process_mlp(tmp_path, compose_config):
    from train.psdp import train

    cfg = compose_config("psdp", ["policy=mlp", *TINY, "policy.epochs=5", "policy.hidden=[16]"])
    run = train(cfg, tmp_path)
    assert run.complete and run.learned == [] and not run.resumed
    _check_run(tmp_path, "mlp")


def test_multirun_sweep(tmp_path, run_script, capsys):
    """A two-job sweep with Hydra's basic launcher, in-process (the launchers that start processes:
    tests/test_sweeps.py)."""
    tiny = ["horizon=1", "psdp.m1=12", "psdp.num_actions=4", "psdp.cv_folds=0", "example_episodes=0"]
    args = ["-m", "noise.sigma_theta=0.05,0.5", *tiny, "num_threads=1", f"hydra.sweep.dir={tmp_path}"]
    status = run_script("train/psdp.py", args)
    r = capsys.readouterr()
    assert status == 0, r.err[-3000:]
    manifests = sorted(tmp_path.glob("*/policy/manifest.json"))
    assert len(manifests) == 2
    sig = sorted(json.loads(m.read_text())["config"]["noise"]["sigma_theta"] for m in manifests)
    assert sig == [0.05, 0.5]
    # the summary across the jobs at the end of the sweep
    assert "sweep of 2 jobs" in r.out and "| job | noise.sigma_theta |" in r.out
    assert (tmp_path / "aggregate.csv").read_text().startswith("job,noise.sigma_theta,")


def test_smoothed_labels_and_the_refit_tool(tmp_path, compose_config):
    from train import refit
    from train.psdp import train

    run = tmp_path / "run"
    train(compose_config("psdp", [*TINY, "horizon=1", "psdp.m1=40", "psdp.labels=smoothed"]), run)
    st = json.loads((run / "policy" / "manifest.json").read_text())["steps"]["1"]
    assert st["labels"] == "smoothed" and st["label_bandwidth"] > 0
    assert st["value_label_mean"] <= st["value_best_mean"] + 1e-12
    assert 0 <= st["cv_policy_beats_hand_fraction"] <= 1
    out_dir = tmp_path / "refit"
    out = subprocess.run(
        [
            sys.executable,
            str(ROOT / "train" / "refit.py"),
            f"run={run}",
            "win_bound=true",
            f"hydra.run.dir={out_dir}",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    res = json.loads((out_dir / "refit.json").read_text())
    assert {(r["labels"], r["classifier"]) for r in res["rows"]} == {
        (lab, c) for lab in ("argmax", "smoothed") for c in ("svm", "svm_std (gamma=0.2)")
    }
    assert all(0 <= r["loo_win_fraction"] <= r["oracle_win_fraction"] + 1e-12 for r in res["win_bound"])
    assert (
        "| t | labels |" in out.stdout
        and "| t | bandwidth | loo_win_fraction | oracle_win_fraction |" in out.stdout
    )

    def refused(overrides):
        with pytest.raises(ValueError) as e:
            refit.refit(compose_config("refit", overrides))
        assert "\n" not in str(e.value)
        return str(e.value)

    assert refused([f"run={tmp_path}"]).startswith("run: ") and "no policy manifest" in refused(
        [f"run={tmp_path}"]
    )
    assert refused([f"run={run}", "folds=1"]) == "folds: must be >= 2, got 1"
    assert refused([f"run={run}", "classifiers=[forest]"]).startswith(
        "classifiers: must be a non-empty list of"
    )
    assert refused([f"run={run}", "steps=[5]"]).startswith("run: no finished step")
    # a data file changed after it was written: refused in one line, by its checksum in the manifest
    data = run / "policy" / "data_1.npz"
    data.write_bytes(data.read_bytes()[:-10])
    assert "data_1.npz: checksum mismatch" in refused([f"run={run}"])
    nodata = tmp_path / "nodata"
    train(compose_config("psdp", [*TINY, "horizon=1", "psdp.save_data=false"]), nodata)
    assert "psdp.save_data=true" in refused([f"run={nodata}"])


PRESETS = sorted(p.stem for p in (ROOT / "conf" / "experiment").glob("*.yaml"))


@pytest.mark.parametrize("preset", PRESETS)
def test_every_experiment_preset_trains_on_a_tiny_budget(preset, tmp_path, compose_config):
    """Each preset named in the docs runs end to end: its world, horizon and policy, with tiny sizes."""
    from train.psdp import train

    tiny = ["psdp.m1=6", "psdp.m2=1", "psdp.num_actions=4", "psdp.cv_folds=0", "example_episodes=0"]
    cfg = compose_config("psdp", [f"experiment={preset}", *tiny])
    run = train(cfg, tmp_path)
    assert run.complete
    manifest = json.loads((tmp_path / "policy" / "manifest.json").read_text())
    assert len(manifest["steps"]) == cfg.horizon
    assert manifest["config"]["sensor"] == OmegaConf.to_container(cfg.sensor, resolve=True)
