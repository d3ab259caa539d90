"""The issue-15 scripts of benchmarks/ (the comparison table, the gradient-variance table, the corridor
figure, the refinement methods' table, the look-ahead bound) end to end on tiny runs, in-process with their command lines; they write to temporary files."""

from __future__ import annotations

import importlib
import importlib.util
import json
import sys
from pathlib import Path
from unittest import mock

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

PSDP_TINY = ["psdp.m1=12", "psdp.num_actions=6", "psdp.cv_folds=0", "example_episodes=0"]
GRAD_TINY = [
    "gradient.iterations=2",
    "gradient.batch=4",
    "gradient.validation_states=4",
    "gradient.validate_every=2",
    "gradient.hidden=[4]",
    "example_episodes=0",
]


@pytest.fixture(scope="module")
def base_runs(tmp_path_factory, compose_config):
    """The runs the fast test (the look-ahead bound) reads: svm1, grad1, grad4."""
    from train.gradient import train as train_gradient
    from train.psdp import train as train_psdp

    root = tmp_path_factory.mktemp("base_runs")
    train_psdp(compose_config("psdp", ["policy=svm", "horizon=1", *PSDP_TINY]), root / "svm1")
    out = {"svm1": root / "svm1"}
    for h in (1, 4):
        train_gradient(compose_config("gradient", [f"horizon={h}", *GRAD_TINY]), root / f"grad{h}")
        out[f"grad{h}"] = root / f"grad{h}"
    return out


@pytest.fixture(scope="module")
def runs(base_runs, tmp_path_factory, compose_config):
    """Every run the comparison reads: base_runs plus svm4, mlp1, mlp4, the corridor run and PPO's."""
    from train.psdp import train as train_psdp

    root = tmp_path_factory.mktemp("runs")
    out = dict(base_runs)
    for h in (1, 4):
        for name in ("svm", "mlp"):
            if f"{name}{h}" in out:
                continue
            extra = ["policy.epochs=2"] if name == "mlp" else []
            train_psdp(
                compose_config("psdp", [f"policy={name}", f"horizon={h}", *PSDP_TINY, *extra]),
                root / f"{name}{h}",
            )
            out[f"{name}{h}"] = root / f"{name}{h}"
    train_psdp(
        compose_config("psdp", ["horizon=1", *PSDP_TINY, "reward.corridor_width=0.5"]), root / "corridor"
    )
    out["corridor"] = root / "corridor"
    if importlib.util.find_spec("stable_baselines3") is not None:  # the [rl] extra: PPO sides too
        from train.ppo import train as train_ppo

        ppo = ["ppo.total_legs=64", "ppo.n_envs=8", "ppo.batch_size=32", "ppo.n_epochs=1", "ppo.net_arch=[4]"]
        for key, action, h in (("ppo_box1", "box", 1), ("ppo_discrete4", "discrete", 4)):
            extra = ["example_episodes=0", f"env.action={action}", f"horizon={h}"]
            train_ppo(compose_config("ppo", [*ppo, *extra]), root / key)
            out[key] = root / key
    return out


def _main(module: str, argv: list[str]) -> None:
    mod = importlib.import_module(module)
    with mock.patch.object(sys, "argv", [module + ".py", *argv]):
        mod.main()


@pytest.fixture(scope="module")
def seed_runs(base_runs, tmp_path_factory, compose_config):
    """Two training seeds of PSDP-SVM at one leg, one at four legs, beside base_runs (and PPO's box at one
    leg where the [rl] extra is installed)."""
    from train.psdp import train as train_psdp

    root = tmp_path_factory.mktemp("seed_runs")
    out = dict(base_runs)
    for key, h, seed in (("svm1_s1", 1, 1), ("svm4", 4, 0)):
        cfg = compose_config("psdp", ["policy=svm", f"horizon={h}", f"seed={seed}", *PSDP_TINY])
        train_psdp(cfg, root / key)
        out[key] = root / key
    if importlib.util.find_spec("stable_baselines3") is not None:
        from train.ppo import train as train_ppo

        ppo = ["ppo.total_legs=64", "ppo.n_envs=8", "ppo.batch_size=32", "ppo.n_epochs=1", "ppo.net_arch=[4]"]
        train_ppo(compose_config("ppo", [*ppo, "example_episodes=0", "horizon=1"]), root / "ppo_box1")
        out["ppo_box1"] = root / "ppo_box1"
    return out


def test_compare_policies_aggregates_training_seeds(seed_runs, tmp_path):
    r = {k: str(v) for k, v in seed_runs.items()}
    out, js = tmp_path / "comparison.md", tmp_path / "comparison.json"
    # one leg: two seeds of svm; the gradient side's two "seeds" are one run twice (identical per-seed numbers)
    args = ["--side1", "svm", r["svm1"], r["svm1_s1"], "--side1", "gradient", r["grad1"], r["grad1"]]
    if "ppo_box1" in r:
        args += ["--side1", "ppo (box)", r["ppo_box1"]]  # fewer seeds than svm: paired with svm's first
    tail = [
        "--world=default",
        "--trials=3",
        "--note=How the runs were trained: here.",
        f"--out={out}",
        f"--json={js}",
    ]
    no_gradient4 = [*args, "--side4", "svm", r["svm4"], *tail]
    args += ["--side4", "svm", r["svm4"], "--side4", "gradient", r["grad4"], *tail]
    _main("compare_policies", [*args, "--legs", "1"])  # one block per run, as a long comparison is measured
    first = out.read_text()
    assert "## 1 leg" in first and "(The 4-leg block had not been measured" in first
    one_leg = first[first.index("## 1 leg") : first.index("Runs")]
    _main("compare_policies", [*args, "--legs", "4"])
    text = out.read_text()
    command = next(line for line in text.splitlines() if "benchmarks/compare_policies.py" in line)
    assert one_leg in text and "had not been measured" not in text and "--legs" not in command
    assert "--trials=3" in command and "iterated" in text and "## 4 legs" in text
    assert "\n\nHow the runs were trained: here.\n\n" in text
    data = json.loads(js.read_text())
    b1 = data["1"]
    agg, per = b1["aggregate"], b1["per_seed"]
    # a cell is the mean over the seeds of the per-seed means, with the standard error over the seeds
    pose = [per[f"svm#{i}"]["pose_trace"] for i in range(2)]
    assert agg["svm"]["pose_trace"][0] == pytest.approx(sum(pose) / 2)
    assert agg["svm"]["pose_trace"][1] == pytest.approx(abs(pose[0] - pose[1]) / 2)
    g = agg["gradient"]
    assert g["pose_trace"][1] == 0.0 and g["seeds"] == 2
    # seed i is paired with svm's seed i: the pairs' win rates are those of the per-seed comparisons
    wins = [b1["comparisons"][f"gradient#{i}_vs_svm#{i}"]["win_rate"]["pose_trace"] for i in range(2)]
    assert g["vs_svm"]["per_seed_win_rate"] == wins and g["vs_svm"]["win_rate"][0] == pytest.approx(
        sum(wins) / 2
    )
    decided = [
        b1["comparisons"][f"gradient#{i}_vs_svm#{i}"]["decided_win_rate"]["pose_trace"] for i in range(2)
    ]
    assert g["vs_svm"]["decided_win_rate"][0] == pytest.approx(sum(decided) / 2)
    assert g["vs_svm"]["decided_win_rate"][0] <= g["vs_svm"]["win_rate"][0]
    assert "decided win vs svm (near ties)" in text
    if "ppo_box1" in r:
        ppo = agg["ppo (box)"]
        assert ppo["seeds"] == 1 and len(ppo["vs_svm"]["per_seed_win_rate"]) == 1
        assert "ppo (box)#0_vs_svm#0" in b1["comparisons"] and "ppo (box)#1" not in per
    assert data["4"]["aggregate"]["gradient"]["vs_iterated"]["seed_pairs_won"] in (0, 1)
    assert "| gradient (1-step, iterated) | 1 |" in text and "| hand | 1 |" in text
    # `--legs` with no value measures nothing: the page is rewritten from the file, the same numbers
    out.write_text("stale")
    _main("compare_policies", [*args, "--legs"])
    again = out.read_text()
    assert again[again.index("## 1 leg") :] == text[text.index("## 1 leg") :] and "rewritten from" in again
    # a block keeps its own sides and runs: other four-leg sides leave the one-leg block as it was
    _main("compare_policies", [*no_gradient4, "--legs"])
    part = out.read_text()
    assert one_leg in part and "(The 4-leg block had not been measured" in part
    with pytest.raises(SystemExit, match="nothing to measure"):
        _main("compare_policies", [*args[:-1], f"--json={tmp_path / 'none.json'}", "--legs"])
    with pytest.raises(SystemExit, match="more runs than 'svm'"):
        _main(
            "compare_policies", ["--side1", "svm", r["svm1"], "--side1", "gradient", r["grad1"], r["grad1"]]
        )
    with pytest.raises(SystemExit, match="needs a side 'svm'"):
        _main("compare_policies", ["--side1", "gradient", r["grad1"]])


@pytest.mark.slow
def test_corridor_figure_and_variance_table(runs, tmp_path, capsys):
    fig = tmp_path / "corridor.png"
    _main(
        "corridor_figure",
        [
            f"--free={runs['svm1']}",
            f"--corridor={runs['corridor']}",
            "--world=default",
            "--trials=4",
            "--draw=2",
            f"--out={fig}",
        ],
    )
    assert fig.stat().st_size > 5000 and "corridor width 0.5 m" in capsys.readouterr().out
    doc = tmp_path / "d.md"
    doc.write_text("head\n<!-- gradient_variance:start -->\nold\n<!-- gradient_variance:end -->\ntail\n")
    _main("gradient_variance", ["--batches=2", "--batch=2", f"--out={doc}"])
    text = doc.read_text()
    assert text.startswith("head\n") and text.endswith("tail\n") and "old" not in text
    assert text.count("| centre |") == 11 and text.count("| random |") == 11 and "relative spread" in text


@pytest.mark.slow
def test_refine_methods_writes_its_table(runs, tmp_path):
    doc = tmp_path / "d.md"
    doc.write_text("head\n<!-- refine_methods:start -->\nold\n<!-- refine_methods:end -->\ntail\n")
    _main("refine_methods", [f"--checkpoint={runs['svm1']}", "--states=2", f"--out={doc}"])
    text = doc.read_text()
    assert text.startswith("head\n") and text.endswith("tail\n") and "old" not in text
    assert text.count("| linesearch |") == 4 and text.count("| adam |") == 4 and "development seed 7" in text
    bare = tmp_path / "bare.md"
    bare.write_text("no section\n")
    with pytest.raises(SystemExit, match="has no <!-- refine_methods:start --> section"):
        _main("refine_methods", [f"--checkpoint={runs['svm1']}", "--states=2", f"--out={bare}"])


def test_lookahead_bound_writes_its_table(base_runs, tmp_path):
    runs = base_runs
    doc = tmp_path / "d.md"
    doc.write_text("head\n<!-- lookahead_bound:start -->\nold\n<!-- lookahead_bound:end -->\ntail\n")
    args = [f"--grad1={runs['grad1']}", "--grad4", str(runs["grad4"]), "--states=3", "--draws=2"]
    _main("lookahead_bound", [*args, f"--out={doc}"])
    text = doc.read_text()
    assert text.startswith("head\n") and text.endswith("tail\n") and "old" not in text
    assert (
        "| the iterated one-step actor | 0.500 |" in text and f"| first action of `{runs['grad4']}` |" in text
    )
    with pytest.raises(SystemExit, match="1 is the evaluation seed"):
        _main("lookahead_bound", [*args, "--seed=1", f"--out={doc}"])
    with pytest.raises(SystemExit, match="not a gradient-trained run"):
        _main("lookahead_bound", [f"--grad1={runs['svm1']}", "--states=3", "--draws=2", f"--out={doc}"])
