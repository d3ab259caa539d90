"""train/evaluate.py and torchslam.evaluation: metrics, common random numbers, iterated policies, figures,
bad input. One tiny policy is trained per module by the real training script (CleanRL style)."""

from __future__ import annotations

import io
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

from torchslam.config import build
from torchslam.config import evaluate as eval_schema
from torchslam.config import sim as sim_schema
from torchslam.evaluation import (
    COMPARED_METRICS,
    MAPPED_METRICS,
    METRICS,
    WIN_METRICS,
    SideResult,
    TrialSettings,
    compare,
    eval_seeds,
    evaluate,
    sample_trials,
    summarize_side,
    verdict,
)
from torchslam.policy import ConstantClassifier, Policy
from torchslam.runs import flatten

ROOT = Path(__file__).resolve().parents[1]
CONF = ROOT / "conf"
TRAIN_SEED = 0
TRAINED_NOISE = 0.2  # [rad/rad] sigma_theta of the tiny checkpoint, not the default: tests inheritance


def _script(name: str, args: list[str], timeout: int = 120) -> subprocess.CompletedProcess:
    env = dict(os.environ, HYDRA_FULL_ERROR="0")
    return subprocess.run(
        [sys.executable, str(ROOT / "train" / name), *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
    )


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory, compose_config) -> Path:
    from train.psdp import train

    run = tmp_path_factory.mktemp("ckpt")
    overrides = ["experiment=smoke", "psdp.m1=16", "psdp.num_actions=6", "horizon=1", "example_episodes=0"]
    overrides += [
        "psdp.cv_folds=0",
        "num_threads=1",
        f"seed={TRAIN_SEED}",
        f"noise.sigma_theta={TRAINED_NOISE}",
    ]
    train(compose_config("psdp", overrides), run)
    return run


def _evaluate(compose_config, run_dir: Path, overrides: list[str]) -> dict:
    from train.evaluate import run

    return run(compose_config("evaluate", overrides), run_dir)


def _sim(num_landmarks: int = 3):
    cfg = eval_schema.effective_sim_config(None, {"world": {"num_landmarks": num_landmarks}})
    return cfg, build.simulator(**{g: cfg[g] for g in ("noise", "sensor", "controller", "filter")})


def _size(cfg) -> float:
    return build.world_settings(cfg["world"]).size


def _trials(cfg, n: int, legs: int, window: int, seed: int = 5):
    s = TrialSettings(n, legs, window, build.world_settings(cfg["world"]))
    return sample_trials(s, pose_cov=build.pose_cov(cfg["filter"]), seed=seed)


def _two_step_policy() -> Policy:
    """pi_1 always takes action 0 (a wide curve), pi_2 always action 1 (almost a point turn)."""
    actions = torch.tensor([[1.2, 0.8, 1.2], [0.05, 0.0, 0.05]], dtype=torch.float64)
    return Policy([ConstantClassifier(0), ConstantClassifier(1)], actions)


# the script, end to end -------------------------------------------------------------------------------
def test_end_to_end_writes_every_key_in_range(checkpoint, tmp_path):
    r = _script(
        "evaluate.py",
        [
            f"checkpoint={checkpoint}",
            "eval.trials=10",
            "eval.waypoints=2",  # > horizon 1: the iterated policy
            "seed=3",
            "world.num_landmarks=4",
            f"hydra.run.dir={tmp_path}",
        ],
    )
    assert r.returncode == 0, r.stderr[-3000:]
    m = json.loads((tmp_path / "metrics.json").read_text())
    flat = flatten(m)
    assert m["trials"] == 10 and m["waypoints"] == 2
    for k in WIN_METRICS:
        assert 0.0 <= flat[f"win_rate.{k}"] <= 1.0
        assert flat[f"win_rate.{k}"] == m["win_rate"][k] == m["comparisons"]["rl_vs_hand"]["win_rate"][k]
    for side in ("rl", "hand"):
        s = m[side]
        for k in ("pose_trace", "map_trace", "map_sse", *MAPPED_METRICS):
            assert s[k] >= 0 and s["std"][k] >= 0 and s["sem"][k] >= 0
            assert len(s["per_leg"][k]) == 2
        assert 0.9 < s["path_length_ratio"] < 3.0  # the goal tolerance lets the hand controller stop short
        ctl = m["config"]["effective"]["controller"]
        assert 0 < s["max_abs_turn_rad"] <= ctl["max_turn_rate"] * ctl["dt"] + 1e-9
        assert s["capped_legs"] >= 0 and len(s["capped_legs_per_leg"]) == 2
    # the checkpoint's training config is the default; the command line overrides single keys
    eff = m["config"]["effective"]
    assert eff["noise"]["sigma_theta"] == TRAINED_NOISE and eff["world"]["num_landmarks"] == 4
    assert m["config"]["training"]["noise"]["sigma_theta"] == TRAINED_NOISE
    assert m["config"]["training"]["world"]["num_landmarks"] == 10
    # the evaluation block shows the values used, not '???', and which keys came from the checkpoint
    ev = m["config"]["evaluation"]
    assert "???" not in json.dumps(ev) and ev["world"] == eff["world"] and ev["noise"] == eff["noise"]
    assert "noise.sigma_theta" in ev["from_checkpoint"] and "world.num_landmarks" not in ev["from_checkpoint"]
    assert m["seeds"]["training"]["checkpoint"] == TRAIN_SEED and m["seeds"]["eval"] == 3
    assert m["sides"]["rl"]["horizon"] == 1
    for f in ("summary.png", "example_trial.png"):
        assert (tmp_path / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert any(p.name.startswith("events.out.tfevents") for p in (tmp_path / "tb").iterdir())
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    ea = EventAccumulator(str(tmp_path / "tb"))
    ea.Reload()  # one number per run goes to the HParams tab; per-leg curves stay curves
    assert "_hparams_/session_start_info" in ea.PluginTagToContent("hparams")
    assert len(ea.Scalars("eval/per_leg/win_rate/pose_trace")) == 2
    with np.load(tmp_path / "trials.npz") as z:
        assert z["rl/pose_trace"].shape == (10,) and z["hand/per_leg/map_sse"].shape == (2, 10)
        np.testing.assert_allclose(z["rl/pose_trace"].mean(), m["rl"]["pose_trace"])
        for k in ("map_trace", "map_sse"):  # an unseen landmark adds its prior term to the all-n value
            assert (z[f"hand/{k}"] >= z[f"hand/{k}_mapped"]).all()


def test_hand_against_itself_gives_zero_win_rates_and_identical_means(tmp_path, compose_config):
    """Common random numbers: the same controller on the same trials and noise gives the same numbers."""
    _evaluate(
        compose_config,
        tmp_path,
        ["checkpoint=hand", "eval.trials=6", "eval.waypoints=2", "plot.enabled=false"],
    )
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert set(m["win_rate"]) == set(COMPARED_METRICS) and set(WIN_METRICS) < set(COMPARED_METRICS)
    assert {"map_trace", "map_sse", "map_trace_mapped", "map_sse_mapped"} <= set(COMPARED_METRICS)
    assert set(METRICS) <= set(m["hand"]) and set(MAPPED_METRICS) <= set(m["hand"]["per_leg"])
    assert all(m["win_rate"][k] == 0.0 for k in COMPARED_METRICS)
    assert all(m["comparisons"]["rl_vs_hand"]["tie_rate"][k] == 1.0 for k in COMPARED_METRICS)
    for k in METRICS:
        assert m["rl"][k] == m["hand"][k]
        assert m["rl"]["per_leg"][k] == m["hand"]["per_leg"][k]


@pytest.mark.parametrize(
    "args, needle",
    [
        ([], "checkpoint: required"),
        (["checkpoint=/nonexistent/run"], "checkpoint: not a directory"),
        (["checkpoint={tmp}"], "checkpoint: "),  # a directory without a policy manifest
        (["checkpoint=hand", "eval.trials=0"], "eval.trials: must be an integer >= 1, got 0"),
        (["checkpoint=hand", "eval.waypoints=0"], "eval.waypoints: must be an integer >= 1, got 0"),
        (["checkpoint={ckpt}", f"seed={TRAIN_SEED}"], f"seed: {TRAIN_SEED} equals the training seed"),
        (["checkpoint=hand", "eval.require_baseline=true"], "baseline: this preset compares two checkpoints"),
        (["checkpoint=hand", "baseline={tmp}"], "baseline: "),
        (
            ["checkpoint={ckpt}", "refine.steps=2", "refine.method=newton"],
            "refine.method: must be 'linesearch'",
        ),
        (
            ["checkpoint={ckpt}", "refine.steps=2", "refine.backtrack=0"],
            "refine.backtrack: must be an integer",
        ),
    ],
)
def test_bad_input_fails_fast_with_one_line(checkpoint, tmp_path, compose_config, args, needle):
    args = [a.format(tmp=tmp_path, ckpt=checkpoint) for a in args]
    out = tmp_path / "run"
    with pytest.raises(ValueError) as e:
        _evaluate(compose_config, out, args)
    err = str(e.value)
    assert err.startswith(needle) and "\n" not in err, err
    assert not (out / "metrics.json").exists()


def test_an_existing_evaluation_is_never_overwritten_without_overwrite_true(tmp_path, compose_config):
    from torchslam.runs import RunExistsError

    args = ["checkpoint=hand", "eval.trials=3", "eval.waypoints=1", "plot.enabled=false"]
    _evaluate(compose_config, tmp_path, args)
    before = (tmp_path / "metrics.json").read_bytes()
    with pytest.raises(RunExistsError, match="already holds an evaluation .metrics.json, trials.npz"):
        _evaluate(compose_config, tmp_path, [*args, "seed=7"])
    assert (tmp_path / "metrics.json").read_bytes() == before
    m = _evaluate(compose_config, tmp_path, [*args, "seed=7", "overwrite=true"])
    assert m["seeds"]["eval"] == 7 and (tmp_path / "metrics.json").read_bytes() != before


def test_script_bad_input_is_one_line_with_status_2(tmp_path, run_script, capsys):
    out = tmp_path / "run"
    status = run_script("train/evaluate.py", ["checkpoint=hand", "eval.trials=0", f"hydra.run.dir={out}"])
    err = capsys.readouterr().err
    assert status == 2, (status, err[-2000:])
    assert err.strip() == "error: eval.trials: must be an integer >= 1, got 0", err
    assert not out.exists(), "a refused launch leaves no (empty) run directory behind"


def test_figure_commands_read_runs_in_process(checkpoint, tmp_path, compose_config, capsys):
    """train/figures.py on real runs: summary, c6 and fig3 read metrics.json; fig4 and timing open the
    checkpoint (torchslam.runs.Checkpoint) and simulate or time it."""
    from train import figures

    def draw(*overrides):
        figures.draw(compose_config("figures", list(overrides)))

    ev = tmp_path / "ev"
    _evaluate(compose_config, ev, [f"checkpoint={checkpoint}", f"baseline={checkpoint}"] + SMALL_EVAL)
    draw("figure=summary", f"run={ev}", f"out={tmp_path / 's.png'}")
    draw("figure=c6", f"run={ev}", f"out={tmp_path / 'c6.png'}")
    sweep = tmp_path / "sweep"
    for i, n in enumerate((3, 6)):
        ov = [f"checkpoint={checkpoint}", f"world.num_landmarks={n}"] + SMALL_EVAL
        _evaluate(compose_config, sweep / str(i), ov)
    draw("figure=fig3", f"sweep={sweep}", f"out={tmp_path / 'f3.png'}")
    draw("figure=fig4", f"checkpoint={checkpoint}", "trials=3", f"out={tmp_path / 'f4.png'}")
    draw("figure=timing", f"runs=[{checkpoint}]")
    out = capsys.readouterr().out
    assert "| rl_vs_baseline |" in out and "paired difference rl - baseline" in out
    assert "| 3 | 4 |" in out and "| 6 | 4 |" in out  # fig3 rows: landmarks, trials
    assert f"| {checkpoint} | 1 | 16 | 6 |" in out  # timing: run, horizon, m1, actions
    for name in ("s.png", "c6.png", "f3.png", "f4.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for overrides, needle in (
        (
            ["figure=fig4", f"checkpoint={checkpoint}", f"seed={TRAIN_SEED}", f"out={tmp_path / 'x.png'}"],
            "seed: 0 equals",
        ),
        (["figure=fig5", f"run={ev}"], "figure: must be one of"),
        (["figure=summary", f"out={tmp_path / 'x.png'}"], "run: required for figure=summary"),
        (
            ["figure=c6", f"run={sweep / '0'}", f"out={tmp_path / 'x.png'}"],
            "run: .* was not evaluated with baseline",
        ),
    ):
        with pytest.raises(ValueError, match=f"^{needle}"):
            draw(*overrides)


SMALL_EVAL = ["eval.trials=4", "eval.waypoints=1", "seed=3", "plot.enabled=false", "plot.example_trial=0"]


# the numerical core -------------------------------------------------------------------------------
def test_iterated_policy_receding_and_restart():
    """Horizon 2 on 4 legs: legs 1-3 use pi_1, pi_2, pi_1 in both modes (identical numbers under common
    random numbers); leg 4 uses pi_1 (receding) or pi_2 (restart)."""
    cfg, sim = _sim()
    pol = _two_step_policy()
    trials = _trials(cfg, 4, 4, window=2)
    seed = eval_seeds(5)["noise"]
    res = {
        mode: evaluate(
            sim,
            {"rl": pol, "hand": None},
            trials,
            num_legs=4,
            noise_seed=seed,
            world_size=_size(cfg),
            iterate=mode,
        )[0]
        for mode in ("receding", "restart")
    }
    a, b = res["receding"]["rl"], res["restart"]["rl"]
    np.testing.assert_array_equal(a.per_leg["pose_trace"][:3], b.per_leg["pose_trace"][:3])
    assert not np.array_equal(a.per_leg["pose_trace"][3], b.per_leg["pose_trace"][3])
    np.testing.assert_array_equal(
        res["receding"]["hand"].per_trial["map_sse"], res["restart"]["hand"].per_trial["map_sse"]
    )
    with pytest.raises(ValueError, match="needs 5 waypoints"):
        evaluate(
            sim, {"rl": pol}, _trials(cfg, 2, 4, window=1), num_legs=4, noise_seed=seed, world_size=_size(cfg)
        )


def test_trials_do_not_depend_on_the_policy_horizon():
    cfg, _ = _sim()
    a, b = _trials(cfg, 3, 2, window=1), _trials(cfg, 3, 2, window=4)
    assert b.waypoints.shape == (3, 5, 2)
    torch.testing.assert_close(a.waypoints, b.waypoints[:, :2])
    torch.testing.assert_close(a.landmarks, b.landmarks)
    torch.testing.assert_close(a.true_pose, b.true_pose)
    assert not torch.equal(_trials(cfg, 3, 2, window=1, seed=6).landmarks, a.landmarks)


def test_two_policies_on_the_same_trials_and_the_win_rate_definition():
    cfg, sim = _sim()
    pol = _two_step_policy()
    trials = _trials(cfg, 3, 2, window=2)
    _, s = evaluate(
        sim,
        {"rl": pol, "baseline": pol, "hand": None},
        trials,
        num_legs=2,
        noise_seed=1,
        world_size=_size(cfg),
        pairs=(("rl", "hand"), ("rl", "baseline"), ("baseline", "hand")),
    )
    c = s["comparisons"]
    assert set(c) == {"rl_vs_hand", "rl_vs_baseline", "baseline_vs_hand"}
    assert all(c["rl_vs_baseline"]["win_rate"][k] == 0.0 for k in WIN_METRICS)
    assert c["rl_vs_hand"]["win_rate"] == c["baseline_vs_hand"]["win_rate"] == s["win_rate"]

    def side(x):
        x = np.asarray(x, dtype=float)
        return SideResult(
            [], {k: x for k in METRICS}, {k: x[None] for k in METRICS}, np.ones((1, len(x)), bool)
        )

    w = compare(side([1.0, 2.0, 3.0, 4.0]), side([2.0, 2.0, 1.0, 6.0]))
    assert w["win_rate"]["pose_trace"] == 0.5 and w["tie_rate"]["pose_trace"] == 0.25  # strictly lower wins
    assert w["difference_mean"]["map_sse"] == pytest.approx(-0.25)
    # near ties: a policy within a rounding of the other "wins" every trial, but decides none
    base = np.linspace(1.0, 3.0, 40)
    near = compare(side(base * (1 - 1e-6)), side(base))
    assert near["win_rate"]["pose_trace"] == 1.0 and near["sign_test_p"]["pose_trace"] < 1e-10
    assert near["near_tie_rate"]["pose_trace"] == 1.0 and near["decided_win_rate"]["pose_trace"] == 0.0
    assert near["decided_sign_test_p"]["pose_trace"] == 1.0
    mixed = compare(side(np.r_[base[:30] * (1 - 1e-6), base[30:] * 0.9]), side(base))
    assert mixed["near_tie_rate"]["pose_trace"] == 0.75 and mixed["decided_win_rate"]["pose_trace"] == 0.25
    assert mixed["decided_sign_test_p"]["pose_trace"] == pytest.approx(2 * 0.5**10)


def test_verdict_shows_median_paired_win_and_says_why_a_mean_can_disagree():
    """A learner lower on 4 of 5 trials, one trial much worse: higher mean, win rate 0.8. The console shows
    both medians, the paired win with its sign test beside the mean difference, labels the standard
    error, and says why the two disagree; a consistent comparison gets no such note."""

    def side(x):
        x = np.asarray(x, dtype=float)
        return SideResult(
            [], {k: x for k in METRICS}, {k: x[None] for k in METRICS}, np.ones((1, len(x)), bool)
        )

    rl, hand = side([1.0, 1.0, 1.0, 1.0, 30.0]), side([2.0, 2.0, 2.0, 2.0, 2.0])
    summary = {
        "rl": summarize_side(rl),
        "hand": summarize_side(hand),
        "comparisons": {"rl_vs_hand": compare(rl, hand)},
    }
    assert summary["rl"]["median"]["pose_trace"] == 1.0 and summary["rl"]["pose_trace"] == pytest.approx(6.8)
    lines = verdict(summary, ["rl", "hand"])
    assert "pose trace mean 6.8000 (s.e. " in lines[0] and "median 1.0000" in lines[0]
    assert (
        "paired win rate rl_vs_hand" in lines[2]
        and "pose_trace 0.800 (p 0.38, mean difference +4.8000)" in lines[2]
    )
    assert lines[-1].startswith("note: a side can win most paired trials")
    fair = {**summary, "comparisons": {"rl_vs_hand": compare(side([1.0] * 5), hand)}}
    assert not verdict(fair, ["rl", "hand"])[-1].startswith("note:")


def test_plots_render_to_png_without_a_display():
    from torchslam.plotting.evaluation import episode_pair, plot_noise_sweep, plot_summary, plot_sweep
    from torchslam.plotting.trajectories import plot_episode_pairs

    cfg, sim = _sim()
    trials = _trials(cfg, 2, 2, window=2)
    results, s = evaluate(
        sim,
        {"rl": _two_step_policy(), "hand": None},
        trials,
        num_legs=2,
        noise_seed=1,
        world_size=_size(cfg),
        record=True,
    )
    s["config"] = {"effective": eval_schema.as_plain(cfg)}
    ep = episode_pair(trials, results, 1, landmark_ellipses=True)
    assert ep["learned"]["landmark_cov"].shape == (3, 2, 2) and ep["hand"]["true"].shape[1] == 3
    figs = [
        plot_summary(s),
        plot_sweep([5, 10], [s, s], xlabel="landmarks"),
        plot_noise_sweep([s]),
        plot_episode_pairs([ep], size=35.0, ellipse_every=4),
    ]
    for fig in figs:
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=40)
        assert buf.getvalue()[:8] == b"\x89PNG\r\n\x1a\n"


def test_recorded_trajectories_keep_every_step():
    """Fig. 4 draws the pose ellipses of the recorded legs: the recorded covariances must be those of each
    step (not views of a covariance the filter later updates in place)."""
    cfg, sim = _sim()
    trials = _trials(cfg, 2, 1, window=1)
    results, _ = evaluate(
        sim, {"rl": None, "hand": None}, trials, num_legs=1, noise_seed=1, world_size=_size(cfg), record=True
    )
    tr = results["hand"].legs[0].trajectory
    trace = tr.pose_cov.diagonal(dim1=-2, dim2=-1).sum(-1)  # (T + 1, B)
    torch.testing.assert_close(trace[0], build.pose_cov(cfg["filter"]).trace().expand(2))
    assert (trace[1:] != trace[:-1]).any(), "recorded pose covariances alias one tensor"
    torch.testing.assert_close(tr.est_pose[0], trials.belief.pose)


# config ------------------------------------------------------------------------------------------
def test_config_composes_and_the_checkpoint_is_the_default():
    eval_schema.register()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        d = compose(config_name="evaluate", overrides=["checkpoint=hand"])
        assert OmegaConf.is_missing(d.noise, "sigma_theta") and eval_schema.set_keys(d.world) == {}
        for preset in ("fig3", "fig4", "fig5a", "fig5b", "c3", "c6"):
            c = compose(config_name="evaluate", overrides=["checkpoint=hand", f"eval_experiment={preset}"])
            assert c.eval.trials == 300
        assert compose(config_name="evaluate", overrides=["eval_experiment=fig5a"]).eval.waypoints == 6
        assert compose(config_name="evaluate", overrides=["eval_experiment=c6"]).eval.require_baseline
        f3 = compose(config_name="evaluate", overrides=["eval_experiment=fig3", "world.max_travel=12"])
        assert eval_schema.set_keys(f3.world) == {"min_travel": 7.0, "max_travel": 12.0}
        full = compose(config_name="evaluate", overrides=["world=default"])  # the repository defaults
        assert eval_schema.set_keys(full.world)["num_landmarks"] == 10
        with pytest.raises(Exception, match="sigma_thetta"):
            compose(config_name="evaluate", overrides=["noise.sigma_thetta=0.1"])
        with pytest.raises(Exception, match="sigma_theta"):
            compose(config_name="evaluate", overrides=["noise.sigma_theta=abc"])
    training = {"noise": {"sigma_theta": 0.9, "sigma_trans": 0.01}, "world": {"num_landmarks": 7}}
    eff = eval_schema.effective_sim_config(training, {"world": f3.world})
    assert (eff["noise"].sigma_theta, eff["noise"].sigma_trans) == (0.9, 0.01)
    assert (eff["world"].num_landmarks, eff["world"].min_travel, eff["world"].max_travel) == (7, 7.0, 12.0)
    assert eff["sensor"] == sim_schema.SensorConfig()  # absent from training and not set: the default
    with pytest.raises(ValueError, match="checkpoint: training config group 'noise'"):
        eval_schema.effective_sim_config({"noise": {"sigma_thetaa": 1.0}}, {})


def test_turn_per_metre_of_a_point_turn_then_straight():
    """The hand controller's total commanded turn per metre is its point turn over the leg's length."""
    from torchslam.config import build as b
    from torchslam.config.sim import ControllerConfig, FilterConfig, NoiseConfig, SensorConfig
    from torchslam.evaluation import side_metrics
    from torchslam.mdp import StartStates
    from torchslam.types import Belief

    noise = NoiseConfig()
    noise.sigma_trans = noise.sigma_theta = 0.0
    sim = b.simulator(
        noise=noise, sensor=SensorConfig(), controller=ControllerConfig(), filter=FilterConfig()
    )
    B = 3
    pose = torch.tensor([[5.0, 5.0, 0.0]] * B, dtype=torch.float64)
    phi = torch.tensor([0.5, -1.0, 2.0], dtype=torch.float64)
    D = 8.0
    goal = pose[:, :2] + D * torch.stack([phi.cos(), phi.sin()], -1)
    cov = torch.zeros(B, 3, 3, dtype=torch.float64)
    belief = Belief(pose.clone(), cov, torch.zeros(B, 0, dtype=torch.bool))
    lms = torch.zeros(B, 0, 2, dtype=torch.float64)
    from torchslam.noise import GroupedNoise

    g = torch.Generator().manual_seed(0)
    res = sim.leg(true_pose=pose, belief=belief, landmarks=lms, goal=goal, action=None,
                  noise=GroupedNoise(torch.arange(B), g, B))  # fmt: skip
    trials = StartStates(pose, belief, lms, goal[:, None])
    m = side_metrics([res], trials, world_size=35.0).per_trial
    # the turn is commanded in steps of at most max_turn_rate * dt, then the heading holds: the total is |phi|
    torch.testing.assert_close(res.total_abs_turn, phi.abs(), atol=1e-6, rtol=0)
    np.testing.assert_allclose(m["turn_per_m"], phi.abs().numpy() / res.path_length.numpy(), rtol=1e-9)
    assert np.all(np.abs(res.path_length.numpy() - D) < 0.4)  # stops within the goal tolerance
