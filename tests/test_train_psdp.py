"""End-to-end tests of train/psdp.py in a subprocess with tiny budgets (CleanRL style)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from torchslam.config import psdp as schema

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


@pytest.mark.parametrize("policy", ["svm", "mlp"])
def test_end_to_end_training_writes_a_loadable_policy(tmp_path, policy):
    extra = ["policy.epochs=5", "policy.hidden=[16]"] if policy == "mlp" else []
    r = _run([f"policy={policy}", *TINY, *extra, f"hydra.run.dir={tmp_path}"])
    assert r.returncode == 0, r.stderr[-3000:]
    assert str(tmp_path) in r.stdout and "tensorboard --logdir" in r.stdout
    manifest = json.loads((tmp_path / "policy" / "manifest.json").read_text())
    assert manifest["complete"] and manifest["horizon"] == 2 and manifest["policy"] == policy
    for t in ("1", "2"):
        st = manifest["steps"][t]
        assert sum(st["label_histogram"]) == 24 and len(st["label_histogram"]) == 8
        assert 0 <= st["train_accuracy"] <= 1 and 0 <= st["cv_accuracy"] <= 1
        assert set(st["seconds"]) == {"simulation", "inference", "fit", "cross_validation"}
        assert st["value_best_mean"] >= st["value_policy_mean"] - 1e-12
        assert st["labels"] == "argmax" and st["label_bandwidth"] is None
        with np.load(tmp_path / "policy" / st["data"]["file"], allow_pickle=False) as d:
            assert d["values"].shape == (24, 8) and d["features"].shape == (24, 4)
            assert (d["labels"] == d["values"].argmax(1)).all() and d["hand_values"].shape == (24,)
    assert manifest["config"]["psdp"]["m1"] == 24
    assert 50 < manifest["peak_rss_mib"] < 16384
    assert any(p.name.startswith("events.out.tfevents") for p in (tmp_path / "tb").iterdir())
    assert (tmp_path / "examples.png").stat().st_size > 1000
    assert (tmp_path / "config.yaml").is_file()  # the run's resolved config, written once
    assert len(list((tmp_path / ".hydra").glob("*/config.yaml"))) == 1  # Hydra's snapshot of this launch
    from torchslam.policy.io import load_policy

    pol = load_policy(tmp_path)
    a = pol.act(1, torch.zeros(3, 3), torch.rand(3, 2, 2) * 10)
    assert a.shape == (3, 3)


def test_multirun_sweep(tmp_path):
    r = _run(
        [
            "-m",
            "noise.sigma_theta=0.05,0.5",
            "horizon=1",
            "psdp.m1=12",
            "psdp.num_actions=4",
            "psdp.cv_folds=0",
            "example_episodes=0",
            "num_threads=1",
            f"hydra.sweep.dir={tmp_path}",
        ]
    )
    assert r.returncode == 0, r.stderr[-3000:]
    manifests = sorted(tmp_path.glob("*/policy/manifest.json"))
    assert len(manifests) == 2
    sig = sorted(json.loads(m.read_text())["config"]["noise"]["sigma_theta"] for m in manifests)
    assert sig == [0.05, 0.5]


@pytest.mark.parametrize(
    "args, needle",
    [
        (["psdp.m11=3"], "m11"),
        (["psdp.m1=-5"], "psdp.m1"),
        (["policy=forest"], "forest"),
        (["horizon=0"], "horizon"),
        (["noise.sigma_theta=nan"], "noise.sigma_theta"),
        (["reward.metric=max"], "reward.metric"),
        (["psdp.warmup=policy"], "psdp.warmup: must be one of"),
        (["psdp.warmup_extra=-2"], "psdp.warmup_extra"),
        (["world.min_travel=40"], "world.max_travel: must be finite, > 0 and >= world.min_travel=40.0"),
    ],
)
def test_bad_config_fails_fast_with_a_clear_message(tmp_path, args, needle):
    r = _run([*args, f"hydra.run.dir={tmp_path}"], timeout=120)
    assert r.returncode != 0
    err = r.stderr.strip()
    assert needle in err, err
    assert "Traceback" not in err
    assert not (tmp_path / "policy").exists(), "no work may start on a bad config"


@pytest.mark.skipif(torch.cuda.is_available(), reason="machine has CUDA")
def test_cuda_without_cuda_is_refused(tmp_path):
    r = _run(["device=cuda", f"hydra.run.dir={tmp_path}"], timeout=120)
    assert r.returncode == 2 and "device: cuda requested but CUDA is not available" in r.stderr


def test_every_config_group_composes():
    schema.register()
    overrides = [
        [],
        ["policy=mlp"],
        ["experiment=paper_one_step"],
        ["experiment=paper_four_step"],
        ["experiment=smoke", "policy=mlp"],
        ["experiment=full_range_one_step"],
        ["experiment=full_range_four_step"],
    ]
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        for ov in overrides:
            cfg = compose(config_name="psdp", overrides=ov)
            OmegaConf.resolve(cfg) if "hydra" not in cfg else None
            assert cfg.psdp.m1 >= 1 and cfg.policy.name in ("svm", "mlp")
        d = compose(config_name="psdp")
        # the defaults reproduce the paper's scale
        assert (d.psdp.m1, d.psdp.m2, d.psdp.num_actions, d.world.size) == (1000, 1, 160, 35.0)
        assert (d.policy.C, d.policy.gamma) == (5.0, 0.2)
        assert compose(config_name="psdp", overrides=["experiment=paper_four_step"]).horizon == 4
        # the full-range variants: the paper's scale with every landmark in range; the command line wins
        for name, horizon in (("full_range_one_step", 1), ("full_range_four_step", 4)):
            v = compose(config_name="psdp", overrides=[f"experiment={name}", "noise.sigma_theta=0.2"])
            assert (v.horizon, v.psdp.m1, v.psdp.num_actions) == (horizon, 1000, 160)
            assert v.sensor.max_range > d.world.size * 2**0.5 and v.noise.sigma_theta == 0.2


def test_smoothed_labels_and_the_refit_tool(tmp_path):
    run = tmp_path / "run"
    r = _run([*TINY, "horizon=1", "psdp.m1=40", "psdp.labels=smoothed", f"hydra.run.dir={run}"])
    assert r.returncode == 0, r.stderr[-3000:]
    st = json.loads((run / "policy" / "manifest.json").read_text())["steps"]["1"]
    assert st["labels"] == "smoothed" and st["label_bandwidth"] > 0
    assert st["value_label_mean"] <= st["value_best_mean"] + 1e-12
    assert 0 <= st["cv_policy_beats_hand_fraction"] <= 1
    out = subprocess.run(
        [
            sys.executable,
            str(ROOT / "train" / "refit.py"),
            str(run),
            "--json",
            str(tmp_path / "r.json"),
            "--win-bound",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    rows = json.loads((tmp_path / "r.json").read_text())
    assert {(r["labels"], r["classifier"]) for r in rows} == {
        (lab, c) for lab in ("argmax", "smoothed") for c in ("svm", "svm_std (gamma=0.2)")
    }
    assert (
        "| t | labels |" in out.stdout
        and "| t | bandwidth | loo_win_fraction | oracle_win_fraction |" in out.stdout
    )
    bad = subprocess.run(
        [sys.executable, str(ROOT / "train" / "refit.py"), str(tmp_path)], capture_output=True, text=True
    )
    assert bad.returncode == 2 and "psdp.save_data" in bad.stderr


def test_bad_label_mode_is_one_line(tmp_path):
    r = _run([*TINY, "psdp.labels=best", f"hydra.run.dir={tmp_path}"])
    assert r.returncode == 2 and "psdp.labels" in r.stderr and "best" in r.stderr
