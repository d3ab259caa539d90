"""torchslam.bounds and train/win_bounds.py: the win-rate bounds (one-step and multi-step) on planted data
and on the simulator."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from torchslam.bounds import (
    KernelRule,
    draw_values,
    multistep_bounds,
    multistep_draw_values,
    one_step_rules,
    policy_win,
    win_bounds,
)
from torchslam.config import build
from torchslam.config.sim import GROUPS
from torchslam.labels import smoothed_values
from torchslam.psdp import PSDP, PSDPSettings
from torchslam.world import WorldSettings

ROOT = Path(__file__).resolve().parents[1]


def test_bounds_by_hand():
    # N = 2 states, R = 2 draws (D_1 = draw 0 chooses, D_2 = draw 1 scores), A = 2 actions
    values = np.array(
        [
            [[1.0, 0.0], [0.0, 1.0]],  # state 0: action 0 wins draw 0, action 1 wins draw 1
            [[1.0, 1.0], [1.0, 0.0]],  # state 1: both win draw 0, action 0 wins draw 1
        ]
    )
    hand = np.full((2, 2), 0.5)
    out = win_bounds(values, hand, np.array([[0.0], [1.0]]), grid=(0.1,))
    assert out["per_draw_oracle"] == 1.0
    # state 0 chooses action 0 (draw 0), which loses draw 1; state 1 chooses action 0 (first argmax), wins
    assert out["world_aware"] == 0.5
    # on D_1 action 0 wins both states, action 1 one: action 0 for all, scored on D_2: 0 and 1
    assert out["one_action"] == 0.5
    # leave-one-out: each state takes its neighbour's D_1 choice (state 1's tie -> action 0; state 0's
    # action 0), so both states play action 0
    assert out["features_only_by_h"] == {0.1: 0.5}
    assert out["hand_ties"] == 0.0


def test_bounds_separate_what_the_win_depends_on():
    rng = np.random.default_rng(0)
    N, R, A = 400, 8, 4
    x = rng.uniform(-1, 1, size=(N, 1))
    hand = np.zeros((N, R))
    # the winning action is a function of the feature (x > 0: action 0, else action 1): features suffice
    good = np.where(x[:, 0] > 0, 0, 1)
    values = -np.ones((N, R, A))
    values[np.arange(N), :, good] = 1.0
    out = win_bounds(values, hand, x)
    assert out["per_draw_oracle"] == 1.0 and out["world_aware"] == 1.0
    assert out["features_only"] > 0.97
    assert 0.4 < out["one_action"] < 0.6
    # the winning action depends on a hidden per-state variable (the map): only world_aware finds it
    hidden = rng.integers(0, A, size=N)
    values = -np.ones((N, R, A))
    values[np.arange(N), :, hidden] = 1.0
    out = win_bounds(values, hand, x)
    assert out["world_aware"] == 1.0
    assert out["features_only"] < 0.4
    # every action wins half of the draws at random (noise luck): only the per-draw oracle is high
    values = np.where(rng.random((N, R, A)) < 0.5, 1.0, -1.0)
    out = win_bounds(values, hand, x)
    assert out["per_draw_oracle"] > 0.9
    assert 0.4 < out["world_aware"] < 0.65 and 0.4 < out["features_only"] < 0.65


def test_bounds_reject_bad_shapes():
    with pytest.raises(ValueError, match="want"):
        win_bounds(np.zeros((3, 2, 4)), np.zeros((3, 3)), np.zeros((3, 1)))
    with pytest.raises(ValueError, match="R >= 2"):
        win_bounds(np.zeros((3, 1, 4)), np.zeros((3, 1)), np.zeros((3, 1)))


def _learner(sigma_theta=0.3, sigma_trans=0.05, num_landmarks=5, horizon=1, actions=6):
    groups = {name: cls() for name, cls in GROUPS.items()}
    groups["noise"].sigma_theta, groups["noise"].sigma_trans = sigma_theta, sigma_trans
    acts = build.actions(groups.pop("actions"), actions)
    sim = build.simulator(**{k: groups[k] for k in ("noise", "sensor", "controller", "filter")})
    world = WorldSettings(num_landmarks=num_landmarks)
    settings = PSDPSettings(horizon=horizon, m1=6, world=world, seed=3, chunk_size=64)
    return PSDP(
        sim,
        acts,
        settings,
        pose_cov=build.pose_cov(groups["filter"]),
        make_classifier=None,
        dtype=torch.float64,
    )


def test_draw_values_share_draws_and_repeat():
    learner = _learner()
    states = learner.start_states(1)
    a = draw_values(learner, states, 3, seed=1)
    b = draw_values(learner, states, 3, seed=1)
    assert a.values.shape == (6, 3, 6) and a.hand.shape == (6, 3) and a.features.shape == (6, 2)
    np.testing.assert_array_equal(a.values, b.values)
    np.testing.assert_array_equal(a.hand, b.hand)
    # the draws of a state differ (noise), while every action of a draw sees the same landmarks
    assert np.abs(np.diff(a.hand, axis=1)).max() > 0
    c = draw_values(learner, states, 3, seed=2)
    assert not np.array_equal(a.hand, c.hand)


def test_draw_values_carry_the_all_n_map_trace_of_the_same_rollouts():
    learner = _learner()
    states = learner.start_states(1)
    dv = draw_values(learner, states, 3, seed=1)
    assert dv.map_values.shape == (6, 3, 6) and dv.map_hand.shape == (6, 3)
    # a fresh belief has mapped nothing: every landmark starts at the prior, so the drop is the prior trace
    # of what was mapped minus its posterior trace, >= 0, and positive wherever a landmark was seen
    assert np.isfinite(dv.map_values).all() and (dv.map_values >= 0).all()
    assert (dv.map_values > 0).any()
    # the hand controller's map drop repeats the hand's rollouts: equal draws of the same state give the
    # same pose value exactly when they give the same map value (common random numbers per draw)
    same_pose = np.isclose(dv.hand[:, :, None], dv.hand[:, None, :], rtol=0, atol=0)
    same_map = np.isclose(dv.map_hand[:, :, None], dv.map_hand[:, None, :], rtol=0, atol=0)
    np.testing.assert_array_equal(same_pose, same_map)
    # no landmarks: nothing to map
    empty = _learner(num_landmarks=0)
    np.testing.assert_array_equal(draw_values(empty, empty.start_states(1), 2, seed=0).map_values, 0.0)


def test_draw_values_without_noise_or_landmarks_are_deterministic():
    # no motion noise and no landmarks: every draw of a state is the same, so knowing the draw buys nothing
    learner = _learner(sigma_theta=0.0, sigma_trans=0.0, num_landmarks=0)
    dv = draw_values(learner, learner.start_states(1), 4, seed=0)
    np.testing.assert_allclose(dv.values, dv.values[:, :1].repeat(4, 1), rtol=0, atol=1e-12)
    out = win_bounds(dv.values, dv.hand, dv.features)
    assert out["per_draw_oracle"] == out["world_aware"]


def test_draw_values_refuse_other_horizons_and_single_draws():
    with pytest.raises(ValueError, match="horizon"):
        draw_values(_learner(horizon=2), _learner(horizon=2).start_states(1), 2, seed=0)
    learner = _learner()
    with pytest.raises(ValueError, match="draws"):
        draw_values(learner, learner.start_states(1), 1, seed=0)


def _planted_multistep(second_waypoint_matters: bool, seed: int = 0) -> dict:
    """N = 400 states with 4 features [r1, b1, r2, b2], R = 8 draws, A = 3 actions. On leg 1 alone the
    best action is 1 if b1 > 0 else 0 (value 1.0 against 0.8, action 2 at 0); over all legs the best is
    decided by b2 (``second_waypoint_matters``) or again by b1 (1.5 against 1.0). Noise std 0.1 per draw.
    The iterated one-step choice comes from the cross-fitted rules on the one-leg values."""
    rng = np.random.default_rng(seed)
    N, R, A = 400, 8, 3
    x = rng.uniform(-1, 1, size=(N, 4))
    rows, folds = np.arange(N), np.arange(N) % 2
    best1 = np.where(x[:, 1] > 0, 1, 0)
    one = np.zeros((N, A))
    one[rows, best1], one[rows, 1 - best1] = 1.0, 0.8
    one_leg = one[:, None] + 0.1 * rng.standard_normal((N, R, A))
    best = np.where((x[:, 3] if second_waypoint_matters else x[:, 1]) > 0, 1, 0)
    four = np.zeros((N, A))
    four[rows, best], four[rows, 1 - best] = 1.5, 1.0
    values = four[:, None] + 0.1 * rng.standard_normal((N, R, A))
    rules = one_step_rules(x, one_leg, folds)
    first = np.zeros(N, dtype=np.int64)
    for f in (0, 1):
        first[folds == f] = rules[f].predict(x[folds == f])
    # the one-step rule finds the leg-1 action (the boundary b1 = 0 costs a few states)
    assert (first == best1).mean() > 0.95
    return multistep_bounds(values, first, x, start=np.full(N, 3.0))


def test_multistep_bound_separates_when_the_second_waypoint_decides():
    out = _planted_multistep(second_waypoint_matters=True)
    assert out["iterated_one_step"] == 0.5  # itself, every draw a tie
    # the one-step choice is right over all legs in half of the states (tie) and wrong in the other half,
    # where the look-ahead wins every draw: 0.5 * 0.5 + 0.5 * 1 = 0.75 (measured 0.745; tolerance 0.05)
    assert out["look_ahead"] > 0.70
    assert out["per_draw_oracle"] >= out["look_ahead"] - 0.02
    # ... and ends 0.5 lower in the half where it differs: 0.25 lower on average (measured 0.244)
    assert out["trace_look_ahead"] < out["trace_iterated_one_step"] - 0.2
    assert 0.4 < out["look_ahead_same_first"] < 0.6


def test_multistep_bound_agrees_when_the_first_waypoint_decides():
    out = _planted_multistep(second_waypoint_matters=False)
    # both choose the same action in almost every state: win rate 0.5 and the same trace, up to the
    # states near b1 = 0 (measured 0.497 and +0.002 over seeds 0..4 within 0.009 and 0.007; tolerances
    # 0.03 and 0.02)
    assert abs(out["look_ahead"] - 0.5) <= 0.03
    assert abs(out["trace_look_ahead"] - out["trace_iterated_one_step"]) <= 0.02
    assert out["look_ahead_same_first"] > 0.9
    assert out["one_action"] < 0.4  # one action for all is wrong in half of the states


def test_multistep_bounds_by_hand():
    # N = 2 states, R = 2 draws (draw 0 chooses, draw 1 scores), A = 2; the one-step choice is action 0
    values = np.array([[[1.0, 2.0], [1.0, 0.0]], [[1.0, 2.0], [1.0, 3.0]]])
    out = multistep_bounds(
        values, np.array([0, 0]), np.array([[0.0], [1.0]]), np.array([5.0, 5.0]), grid=(0.1,)
    )
    # state 0: action 1 wins draw 0, loses draw 1; state 1: action 1 wins both
    assert out["per_draw_oracle"] == 0.75  # D_2: state 0 ties at best (action 0), state 1 wins
    assert out["world_aware"] == 0.5 and out["trace_world_aware"] == (5.0 + 2.0) / 2
    assert out["iterated_one_step"] == 0.5 and out["trace_iterated_one_step"] == 4.0
    # leave-one-out: each state takes its neighbour's draw-0 choice, action 1: lose (0) and win (1)
    assert out["look_ahead_by_h"] == {0.1: 0.5} and out["look_ahead_same_first"] == 0.0
    with pytest.raises(ValueError, match="want"):
        multistep_bounds(values, np.array([0]), np.zeros((2, 1)))


def test_kernel_rule_is_the_smoothed_argmax_and_reads_the_first_columns():
    rng = np.random.default_rng(1)
    X, V = rng.standard_normal((50, 2)), rng.standard_normal((50, 5))
    rule = KernelRule(X, V, 0.3)
    np.testing.assert_array_equal(rule.predict(X), smoothed_values(X, V, 0.3).argmax(1))
    wide = np.concatenate([X, rng.standard_normal((50, 6))], 1)  # later waypoints are ignored
    np.testing.assert_array_equal(rule.predict_torch(torch.from_numpy(wide)).numpy(), rule.predict(X))
    assert KernelRule(X, V).bandwidth > 0  # leave-one-out choice
    with pytest.raises(ValueError, match="folds"):
        one_step_rules(X, V[:, None], np.zeros(50, dtype=int))


def test_multistep_draw_values_on_the_simulator():
    learner = _learner(horizon=2, actions=4)
    states = learner.start_states(1)
    a = multistep_draw_values(learner, states, 2, seed=1)
    assert a.values.shape == a.one_leg.shape == (6, 2, 4) and a.features.shape == (6, 4)
    np.testing.assert_array_equal(a.values, multistep_draw_values(learner, states, 2, seed=1).values)
    rules = one_step_rules(a.features, a.one_leg, a.folds)
    for f in (0, 1):
        np.testing.assert_array_equal(a.first[a.folds == f], rules[f].predict(a.features[a.folds == f]))
    # the second leg changes the value; with a single leg the T-leg values are the one-leg values
    assert not np.allclose(a.values, a.one_leg)
    one = _learner(horizon=1, actions=4)
    b = multistep_draw_values(one, one.start_states(1), 2, seed=1)
    np.testing.assert_array_equal(b.values, b.one_leg)
    with pytest.raises(ValueError, match="draws"):
        multistep_draw_values(learner, states, 1, seed=0)


def test_script_in_process(compose_config):
    from train.win_bounds import bounds, table

    cfg = compose_config(
        "win_bounds", ["bounds.states=6", "bounds.draws=2", "psdp.num_actions=4", "world.num_landmarks=3"]
    )
    res = bounds(cfg)
    for k in ("per_draw_oracle", "world_aware", "features_only", "one_action"):
        assert 0.0 <= res[k] <= 1.0
    assert res["states"] == 6 and res["draws"] == 2 and res["seed"] == 2
    assert res["config"]["world"]["num_landmarks"] == 3
    assert "per-draw oracle" in table(res) and "map trace" in table(res)
    for k in ("per_draw_oracle", "world_aware", "features_only", "one_action"):
        assert 0.0 <= res["map"][k] <= 1.0
    json.dumps(res)  # bounds.json


def test_script_multistep_in_process(compose_config):
    from train.win_bounds import bounds, table

    overrides = "bounds.horizon=3 bounds.states=6 bounds.draws=2 psdp.num_actions=3 world.num_landmarks=2"
    cfg = compose_config("win_bounds", overrides.split())
    res = bounds(cfg)
    assert res["horizon"] == 3 and res["states"] == 6 and res["seed"] == 2
    for k in ("per_draw_oracle", "world_aware", "look_ahead", "iterated_one_step", "one_action"):
        assert 0.0 <= res[k] <= 1.0
    assert res["iterated_one_step"] == 0.5 and res["trace_per_draw_oracle"] <= res["trace_iterated_one_step"]
    text = table(res)
    assert "sees the next 3 waypoints against the iterated one-step choice" in text
    json.dumps(res)  # bounds.json


def test_script_end_to_end(tmp_path):
    r = subprocess.run(
        [sys.executable, str(ROOT / "train" / "win_bounds.py"), "bounds.states=4", "bounds.draws=2"]
        + ["psdp.num_actions=3", "world.num_landmarks=2", f"hydra.run.dir={tmp_path}"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert "per-draw oracle" in r.stdout
    assert json.loads((tmp_path / "bounds.json").read_text())["states"] == 4


@pytest.mark.parametrize(
    "args, field",
    [
        (["bounds.states=1"], "bounds.states"),
        (["bounds.draws=1"], "bounds.draws"),
        (["bounds.states=4", "horizon=2"], "horizon"),
        (["bounds.horizon=0"], "bounds.horizon"),
        (["bounds.horizon=4", "bounds.draws=1"], "bounds.draws"),
        (["bounds.horizon=4", "horizon=2"], "horizon"),
        (["bounds.states=4", "noise.sigma_theta=-1"], "noise.sigma_theta"),
    ],
)
def test_script_bad_input(args, field, compose_config):
    from train.win_bounds import bounds

    with pytest.raises(ValueError) as e:
        bounds(compose_config("win_bounds", args))
    assert str(e.value).startswith(field) and "\n" not in str(e.value)


def test_policy_win_is_the_policy_column_of_the_wins():
    rng = np.random.default_rng(0)
    values, hand = rng.normal(size=(5, 3, 4)), rng.normal(size=(5, 3))
    labels = np.array([0, 3, 1, 1, 2])
    want = np.mean([[values[i, r, labels[i]] > hand[i, r] for r in range(3)] for i in range(5)])
    assert policy_win(values, hand, labels) == want
    # the per-draw oracle's choice wins at least as often as any fixed labels
    assert (
        policy_win(values, hand, labels)
        <= win_bounds(values, hand, rng.normal(size=(5, 2)))["per_draw_oracle"]
    )
    with pytest.raises(ValueError, match="values, hand, labels"):
        policy_win(values, hand, labels[:2])


def test_script_reports_a_checkpoints_win_fraction(compose_config, tmp_path):
    from train.psdp import train
    from train.win_bounds import bounds, table

    tiny = ["horizon=1", "psdp.m1=12", "psdp.num_actions=4", "psdp.cv_folds=0", "example_episodes=0"]
    train(compose_config("psdp", [*tiny, "world.num_landmarks=3"]), tmp_path / "run")
    base = ["bounds.states=6", "bounds.draws=2", "psdp.num_actions=4", "world.num_landmarks=3"]
    res = bounds(compose_config("win_bounds", [*base, f"bounds.checkpoint={tmp_path / 'run'}"]))
    assert 0.0 <= res["policy"] <= res["per_draw_oracle"] and 0.0 <= res["map"]["policy"] <= 1.0
    assert "the learned policy of" in table(res)
    # another action set (here: another count) is refused by name
    with pytest.raises(build.ConfigError, match="^bounds.checkpoint: .*action set"):
        bounds(
            compose_config(
                "win_bounds", [*base[:2], "psdp.num_actions=6", f"bounds.checkpoint={tmp_path / 'run'}"]
            )
        )
    with pytest.raises(build.ConfigError, match="^bounds.checkpoint: not a directory"):
        bounds(compose_config("win_bounds", [*base, f"bounds.checkpoint={tmp_path / 'nope'}"]))


def test_actor_multistep_values_share_the_draws_of_a_state():
    """A candidate equal to the actor's own first action has the actor's value (common random numbers,
    to rounding), a different first action gives other values, two draws differ, and the values repeat."""
    from torchslam.bounds import actor_multistep_values

    learner = _learner(horizon=2, actions=4)
    states = learner.start_states(1)
    own = torch.tensor([0.7, 0.2, 0.9], dtype=torch.float64)

    def actor(x):
        return own.expand(x.shape[0], 3)

    acts = torch.cat([learner.actions[:3], own[None]])
    world = learner.settings.world
    kw = {"seed": 4, "world": world, "others": (actor,)}
    v = actor_multistep_values(learner.sim, [actor, actor], acts, states, 2, chunk=10, **kw)
    assert v.values.shape == (6, 2, 6) and v.features.shape == (6, 4) and v.start.shape == (6,)
    # to rounding: the copies sit at other places of the batch (active-set compaction regroups them)
    np.testing.assert_allclose(v.values[:, :, 3], v.values[:, :, 4], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(v.values[:, :, 4], v.values[:, :, 5], rtol=1e-10, atol=1e-12)
    assert not np.allclose(v.values[:, :, 0], v.values[:, :, 4])  # the first action matters
    assert not np.array_equal(v.values[:, 0], v.values[:, 1])  # two draws
    again = actor_multistep_values(learner.sim, [actor, actor], acts, states, 2, chunk=10, **kw)
    np.testing.assert_array_equal(v.values, again.values)  # seeded (the chunk is part of the key, as in PSDP)
    with pytest.raises(ValueError, match="want 1 waypoints"):
        actor_multistep_values(learner.sim, [actor], acts, states, 2, seed=4, world=world)
