"""Issue 28: PSDP by the paper's procedure: the per-step (C, gamma) search scored by cross-validated policy
value, the scaler in the step files, the state of step t = the waypoints still to come, the constant-action
fallback, the paper-exact preset against files of the code before issue 28, and the keyed stream of new
waypoints."""

from pathlib import Path

import numpy as np
import pytest
import torch

import torchslam.psdp.algorithm as psdp_mod
from torchslam import MotionModel, RangeBearingSensor
from torchslam.policy import Policy
from torchslam.policy.base import ConstantClassifier
from torchslam.policy.io import load_classifier, save_step
from torchslam.policy.svm import SVMClassifier
from torchslam.psdp import PSDP, PSDPSettings, param_grid, select_step
from torchslam.rollout import Simulator
from torchslam.spline import sample_action_set
from torchslam.world import WorldSettings

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT / "tests" / "data" / "paper_exact_reference"
P0 = torch.diag(torch.tensor([0.01, 0.01, 0.0025], dtype=torch.float64))


def _make(t, C=5.0, gamma=0.2):
    return SVMClassifier(C=C, gamma=gamma, standardize=True)


def _ring(n, seed):
    """Two actions; action 1 is worth 1 inside the unit disc, action 0 outside (a learnable problem)."""
    rng = np.random.default_rng(seed)
    X = rng.uniform(-2.0, 2.0, size=(n, 2)) * np.array([1.0, 10.0])  # unequal units: standardising matters
    inside = (X[:, 0] ** 2 + (X[:, 1] / 10.0) ** 2) < 1.5
    values = np.stack((~inside, inside), 1).astype(float) + 0.05 * rng.standard_normal((n, 2))
    return X, values


def test_param_grid_order_and_empty_keys():
    assert param_grid({"C": [1, 2], "gamma": [0.1, 0.3]}) == [
        {"C": 1, "gamma": 0.1},
        {"C": 1, "gamma": 0.3},
        {"C": 2, "gamma": 0.1},
        {"C": 2, "gamma": 0.3},
    ]
    assert param_grid({"C": [], "gamma": [0.5]}) == [{"gamma": 0.5}]
    assert param_grid({"C": [], "gamma": []}) == []


def test_search_recovers_the_known_best_point():
    """Too small a C or gamma cannot draw the disc, too large a gamma memorises: the middle point wins, by
    cross-validated policy value."""
    X, values = _ring(300, 0)
    grid = param_grid({"C": [1e-3, 1.0], "gamma": [1e-4, 1.0, 1e4]})
    sel = select_step(_make, 1, X, values, grid=grid, folds=3, seed=0, fallback=True)
    assert sel["params"] == {"C": 1.0, "gamma": 1.0}
    scores = {(r["params"]["C"], r["params"]["gamma"]): r["cv_value"] for r in sel["grid"]}
    assert scores[(1.0, 1.0)] > 0.9 > max(v for k, v in scores.items() if k != (1.0, 1.0))
    assert not sel["fallback"] and sel["cv_value"] > sel["constant_cv_value"] + 0.2


def test_search_in_threads_equals_one_thread():
    """The (grid point, fold) fits run in ``workers`` threads with the same scores and choice as in one."""
    X, values = _ring(300, 4)
    grid = param_grid({"C": [1e-3, 1.0], "gamma": [1e-4, 1.0, 1e4]})
    one = select_step(_make, 1, X, values, grid=grid, folds=3, seed=0, fallback=True)
    two = select_step(_make, 1, X, values, grid=grid, folds=3, seed=0, fallback=True, workers=2)
    one.pop("seconds"), two.pop("seconds")
    assert two == one


def test_fallback_triggers_on_pure_noise_labels_not_on_learnable_ones():
    rng = np.random.default_rng(1)
    X = rng.standard_normal((240, 4))
    noise = rng.standard_normal((240, 12))
    noise[:, 3] += 0.3  # one action is better on average, nothing about it depends on the state
    grid = param_grid({"C": [1.0, 8.0], "gamma": [0.3, 1.0]})
    sel = select_step(_make, 2, X, noise, grid=grid, folds=3, seed=0, fallback=True)
    assert sel["fallback"] and sel["constant_action"] == 3 and sel["constant_cv_value"] > sel["cv_value"]
    X, values = _ring(240, 2)
    sel = select_step(_make, 2, X, values, grid=grid, folds=3, seed=0, fallback=True)
    assert not sel["fallback"]
    off = select_step(_make, 2, X, noise[:, :2], grid=[], folds=3, seed=0, fallback=False)
    assert off["params"] is None and not off["fallback"]  # without the fallback the classifier stays


def test_repeated_splits_and_the_fallback_margin():
    """r splits average the held-out values (the first split is the one-split search's); a classifier
    whose lead over the constant is within the margin's standard errors gives way to the constant."""
    X, values = _ring(240, 5)
    grid = param_grid({"C": [1.0], "gamma": [1.0]})
    one = select_step(_make, 1, X, values, grid=grid, folds=3, seed=0, fallback=True)
    assert "repeats" not in one  # the record of a plain search is unchanged
    rep = select_step(_make, 1, X, values, grid=grid, folds=3, seed=0, fallback=True, repeats=4)
    assert rep["repeats"] == 4 and rep["cv_value"] != pytest.approx(one["cv_value"], abs=1e-12)
    assert abs(rep["cv_value"] - one["cv_value"]) < 0.05  # another estimate of the same value
    # a weak, learnable state dependence: the classifier leads by a little, not by many standard errors
    rng = np.random.default_rng(6)
    Xw = rng.uniform(-1, 1, (300, 2))
    weak = rng.standard_normal((300, 2))
    weak[:, 1] += 0.25 * (Xw[:, 0] > 0)
    weak[:, 0] += 0.25 * (Xw[:, 0] <= 0)
    sel0 = select_step(_make, 1, Xw, weak, grid=grid, folds=3, seed=0, fallback=True)
    lead = sel0["cv_value"] - sel0["constant_cv_value"]
    assert lead > 0 and not sel0["fallback"]
    sel = select_step(_make, 1, Xw, weak, grid=grid, folds=3, seed=0, fallback=True, margin_se=50.0)
    assert sel["fallback"] and sel["difference_se"] > 0 and lead <= 50.0 * sel["difference_se"]
    assert (
        select_step(_make, 1, X, values, grid=grid, folds=3, seed=0, fallback=True, margin_se=1.0)["fallback"]
        is False
    )  # the ring's classifier leads by far more than one SE
    with pytest.raises(ValueError, match="repeats: must be an integer >= 1, got 0"):
        select_step(_make, 1, X, values, grid=grid, folds=3, seed=0, fallback=True, repeats=0)
    with pytest.raises(ValueError, match="fallback_margin_se: must be >= 0, got -1"):
        PSDPSettings(fallback_margin_se=-1)


def test_scaler_round_trips_and_torch_equals_scikit_learn_on_held_out_rows(tmp_path):
    X, values = _ring(200, 3)
    clf = SVMClassifier(C=2.0, gamma=0.5, standardize=True).fit(X[:150], values[:150].argmax(1))
    entry = save_step(tmp_path, 1, clf)
    back = load_classifier(tmp_path, entry)
    np.testing.assert_array_equal(back.mean, X[:150].mean(0))
    np.testing.assert_array_equal(back.scale, X[:150].std(0))
    held = X[150:]
    want = clf._svc.predict((held - clf.mean) / clf.scale)
    for c in (clf, back):
        got = c.predict_torch(torch.as_tensor(held), backend="torch").numpy()
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(c.predict_torch(torch.as_tensor(held)).numpy(), want)


def _sim():
    return Simulator(MotionModel(0.05, 0.3), RangeBearingSensor(max_range=6.0))


def test_feature_width_follows_the_remaining_waypoints(tmp_path):
    acts = sample_action_set(4, seed=1)
    s = PSDPSettings(horizon=3, m1=10, world=WorldSettings(num_landmarks=4), seed=2, features="remaining")
    learner = PSDP(_sim(), acts, s, pose_cov=P0, make_classifier=_make, dtype=torch.float64)
    seen = {}
    pol = learner.train(lambda d, clf, f: seen.__setitem__(d.t, (d.features.shape, clf)))
    assert {t: seen[t][0] for t in seen} == {3: (10, 2), 2: (10, 4), 1: (10, 6)}
    assert [c.input_width for c in pol.classifiers] == [6, 4, 2]
    # saved and loaded, every step reads its own leading columns of the full (B, 2T) features
    entry = save_step(tmp_path, 2, pol.classifiers[1])
    assert entry["classifier"]["input_width"] == 4 and load_classifier(tmp_path, entry).input_width == 4
    st = learner.start_states(1)
    for t in (1, 2, 3):
        a = pol.act(t, st.belief.pose, st.waypoints)
        assert a.shape == (10, 3)
    old = PSDPSettings(horizon=3, m1=10, world=WorldSettings(num_landmarks=4), seed=2)
    assert [old.feature_width(t) for t in (1, 2, 3)] == [6, 6, 6]  # the fixed-length option


def test_hand_baseline_and_actions_of_a_state_share_their_new_waypoints(monkeypatch):
    """Item 6: the actions' batch runs longer legs than the hand's; the new waypoints must not depend on it."""
    acts = sample_action_set(6, seed=4)
    recorded = []
    original = psdp_mod.shift_waypoints

    def spy(waypoints, groups, reps, **kw):
        out = original(waypoints, groups, reps, **kw)
        recorded.append(out[reps, -1].clone())
        return out

    monkeypatch.setattr(psdp_mod, "shift_waypoints", spy)
    got = {}
    for stream in ("keyed", "leg"):
        recorded.clear()
        s = PSDPSettings(
            horizon=2, m1=6, m2=2, world=WorldSettings(num_landmarks=5), seed=1, waypoint_stream=stream
        )
        learner = PSDP(_sim(), acts, s, pose_cov=P0, make_classifier=_make, dtype=torch.float64)
        learner.value_draws(1, learner.start_states(1), [ConstantClassifier(0)], 2, key=(1, "noise", 1))
        actions_new, hand_new = recorded  # one chunk: the actions' batch, then the hand's
        got[stream] = torch.equal(actions_new, hand_new)
    assert got["keyed"]
    assert not got["leg"]  # the old draw (the leg's generator) gave the hand other waypoints


def _tiny_paper_exact(compose_config, extra):
    return compose_config(
        "psdp",
        [
            "experiment=paper_exact_four_step",
            "psdp.m1=24",
            "psdp.num_actions=8",
            "horizon=2",
            "psdp.cv_folds=2",
            "example_episodes=0",
            "num_threads=1",
            "seed=5",
            *extra,
        ],
    )


def _reference_for_this_cpu():
    """The reference files written on this CPU's ATen capability, or a skip that names it: ATen's float32
    kernels differ in the last bits between its AVX2 and AVX512 paths, so bit for bit holds only on the
    capability a file was written with (tests/data/paper_exact_reference/README.md)."""
    capability = torch.backends.cpu.get_cpu_capability().lower()
    ref = REFERENCE / capability
    if not ref.is_dir():
        pytest.skip(f"no paper-exact reference files for ATen capability {capability!r} in {REFERENCE}")
    return ref


def test_paper_exact_preset_reproduces_the_step_files_of_the_code_before(tmp_path, compose_config):
    from train.psdp import train

    ref = _reference_for_this_cpu()
    names = ("step_1.npz", "step_2.npz", "data_1.npz", "data_2.npz")
    train(_tiny_paper_exact(compose_config, ["psdp.waypoint_stream=leg"]), tmp_path / "legacy")
    for name in names:
        assert (tmp_path / "legacy" / "policy" / name).read_bytes() == (ref / name).read_bytes(), name
    # with today's keyed waypoint stream only step 1 (the one followed by a new waypoint) may differ
    train(_tiny_paper_exact(compose_config, []), tmp_path / "keyed")
    for name in ("step_2.npz", "data_2.npz"):
        assert (tmp_path / "keyed" / "policy" / name).read_bytes() == (ref / name).read_bytes(), name


def test_procedure_run_records_the_search_in_manifest_and_log(tmp_path, compose_config, caplog):
    import json

    from train.psdp import train

    cfg = compose_config(
        "psdp",
        [
            "psdp.m1=24",
            "psdp.num_actions=8",
            "horizon=2",
            "psdp.cv_folds=2",
            "example_episodes=0",
            "psdp.features=remaining",
            "psdp.constant_fallback=true",
            "policy.standardize=true",
            "policy.search.C=[1.0,8.0]",
            "policy.search.gamma=[0.3]",
        ],
    )
    with caplog.at_level("INFO", logger="psdp"):
        train(cfg, tmp_path)
    steps = json.loads((tmp_path / "policy" / "manifest.json").read_text())["steps"]
    for t, width in (("1", 4), ("2", 2)):
        sel = steps[t]["selection"]
        assert len(sel["grid"]) == 2 and sel["params"]["gamma"] == 0.3 and sel["params"]["C"] in (1.0, 8.0)
        assert steps[t]["feature_width"] == width and isinstance(sel["fallback"], bool)
        if not sel["fallback"]:
            assert steps[t]["classifier"]["C"] == sel["params"]["C"]
            assert steps[t]["classifier"]["input_width"] == width
    assert "search: C=" in caplog.text
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    ea = EventAccumulator(str(tmp_path / "tb"))
    ea.Reload()
    tags = set(ea.Tags()["scalars"])
    assert {
        "search/C",
        "search/gamma",
        "search/cv_value",
        "search/constant_cv_value",
        "search/fallback",
    } <= tags
    assert [round(e.value, 6) for e in ea.Scalars("search/gamma")] == [0.3, 0.3]  # float32 events
    pol = Policy  # the run loads and acts (widths from the step files)
    from torchslam.runs import load_policy

    loaded = load_policy(tmp_path)
    assert isinstance(loaded, pol) and loaded.horizon == 2
