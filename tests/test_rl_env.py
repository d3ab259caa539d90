"""The Gymnasium environment (torchslam.rl): the single view passes Gymnasium's checker, the vector env's
batch is Simulator.leg on the same draws, reset and NEXT_STEP autoreset semantics, seeding, config errors."""

from __future__ import annotations

import numpy as np
import pytest
import torch

gym = pytest.importorskip("gymnasium", reason="the [rl] extra (gymnasium) is not installed")

from gymnasium.utils.env_checker import check_env  # noqa: E402

from torchslam.config import build  # noqa: E402
from torchslam.config.sim import ActionConfig  # noqa: E402
from torchslam.mdp import uncertainty, waypoint_features  # noqa: E402
from torchslam.noise import GroupedNoise, derive_seed  # noqa: E402
from torchslam.rl import ENV_ID, ExplorationVectorEnv  # noqa: E402
from torchslam.rl.env import box_action  # noqa: E402

SMALL = {"world": {"num_landmarks": 4}}  # a smaller world: the same code path, faster legs


@pytest.mark.parametrize(
    "action,observation", [("box", "waypoints"), ("discrete", "waypoints"), ("box", "belief")]
)
def test_single_view_passes_the_gymnasium_checker(action, observation):
    env = gym.make(ENV_ID, horizon=2, action=action, observation=observation, **SMALL)
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=5)
    assert env.observation_space.contains(obs)
    n = 0
    while True:
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        n += 1
        assert env.observation_space.contains(obs) and np.isfinite(r) and not trunc
        assert set(info) >= {"reached", "pose_trace", "penalty", "leg"} and info["leg"] == n
        if term:
            break
    assert n == 2  # terminated at leg T
    assert isinstance(env.action_space, gym.spaces.Discrete if action == "discrete" else gym.spaces.Box)
    if action == "discrete":
        assert env.action_space.n == 160


def test_make_vec_gives_the_native_vector_env():
    vec = gym.make_vec(ENV_ID, num_envs=5, horizon=3, **SMALL)
    assert type(vec) is ExplorationVectorEnv and vec.num_envs == 5
    assert vec.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    assert vec.observation_space.shape == (5, 2 * 3 + 1) and vec.action_space.shape == (5, 3)
    obs, _ = vec.reset(seed=0)
    assert obs.shape == (5, 7) and obs.dtype == np.float32 and (obs[:, -1] == 0).all()


def test_vector_batch_equals_simulator_leg_on_the_same_draws():
    """A step of the vector env is one Simulator.leg of the whole batch on the documented streams: the
    reward is the drop of the pose trace, the next observation the features of the shifted waypoints."""
    vec = gym.make_vec(ENV_ID, num_envs=6, horizon=2, dtype="float64", **SMALL)
    vec.reset(seed=11)
    st = vec.states
    x = np.random.default_rng(0).uniform(-1, 1, (6, 3))
    obs, reward, term, _, info = vec.step(x)
    ref = vec.sim.leg(
        true_pose=st.true_pose,
        belief=st.belief,
        landmarks=st.landmarks,
        goal=st.waypoints[:, 0],
        action=box_action(torch.as_tensor(x), vec.lo, vec.hi),
        noise=GroupedNoise(torch.arange(6), torch.Generator().manual_seed(derive_seed(11, "leg", 0)), 6),
    )
    drop = uncertainty(st.belief, "trace") - uncertainty(ref.belief, "trace")
    np.testing.assert_allclose(reward, drop.numpy(), rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(info["reached"], ref.reached.numpy())
    np.testing.assert_allclose(info["pose_trace"], ref.pose_trace.numpy(), rtol=1e-12)
    np.testing.assert_array_equal(info["steps"], ref.steps.numpy())
    assert torch.equal(vec.states.belief.mean, ref.belief.mean)
    assert torch.equal(vec.states.waypoints[:, 0], st.waypoints[:, 1])  # the list shifted by one
    f = waypoint_features(ref.belief.pose, vec.states.waypoints)
    np.testing.assert_allclose(obs[:, 0], (f[:, 0] / 15.0).numpy(), rtol=1e-6)  # r_1 / max_travel
    assert (obs[:, -1] == 0.5).all() and not term.any()  # leg 1 of T = 2 done: index 1 / 2


def test_discrete_actions_index_psdp_action_set():
    vec = gym.make_vec(ENV_ID, num_envs=3, horizon=1, action="discrete", **SMALL)
    ref = build.actions(ActionConfig(), 160).to(torch.float32)
    a = np.array([0, 17, 159])
    assert torch.equal(vec.spline_actions(a), ref[a])
    with pytest.raises(ValueError, match=r"actions: indices must be in \[0, 160\)"):
        vec.spline_actions(np.array([0, 1, 160]))


def test_reset_and_next_step_autoreset():
    """Copies offset by a masked reset: one that terminated is reset by the next step (reward 0, no leg,
    leg index 0, masked infos) while the others run their leg."""
    vec = gym.make_vec(ENV_ID, num_envs=3, horizon=2, **SMALL)
    obs, _ = vec.reset(seed=2)
    a = np.zeros((3, 3), dtype=np.float32)
    vec.step(a)
    assert vec.legs == 3 and vec.leg.tolist() == [1, 1, 1]
    kept = vec.states.belief.mean[1:].clone()
    obs, _ = vec.reset(options={"reset_mask": np.array([True, False, False])})
    assert vec.leg.tolist() == [0, 1, 1] and torch.equal(vec.states.belief.mean[1:], kept)
    assert obs[0, -1] == 0 and (obs[1:, -1] == 0.5).all()
    _, r, term, trunc, info = vec.step(a)
    assert term.tolist() == [False, True, True] and not trunc.any() and vec.legs == 6
    before = vec.states.waypoints[0].clone()
    obs, r, term, _, info = vec.step(a)  # copies 1, 2 autoreset; copy 0 runs its second leg
    assert term.tolist() == [True, False, False] and vec.legs == 7
    assert r[1] == 0 and r[2] == 0 and r[0] != 0
    assert info["_reached"].tolist() == [True, False, False] and info["leg"][0] == 2
    assert (obs[1:, -1] == 0).all() and vec.leg.tolist() == [2, 0, 0]
    assert torch.equal(vec.states.waypoints[0, 0], before[1])
    obs, r, term, _, _ = vec.step(a)  # copy 0 autoresets, 1 and 2 run leg 1 of their new episodes
    assert vec.leg.tolist() == [0, 1, 1] and r[0] == 0 and vec.legs == 9 and not term.any()
    with pytest.raises(ValueError, match=r"reset_mask: want \(3,\)"):
        vec.reset(options={"reset_mask": np.array([True])})


def _episode(seed: int, actions: np.ndarray):
    vec = gym.make_vec(ENV_ID, num_envs=4, horizon=2, **SMALL)
    out = [vec.reset(seed=seed)[0]]
    for a in actions:
        o, r, term, _, info = vec.step(a)
        out += [o, r, term, info["pose_trace"]]
    return out


def test_seeding_is_reproducible():
    acts = np.random.default_rng(3).uniform(-1, 1, (5, 4, 3)).astype(np.float32)
    a, b, c = _episode(7, acts), _episode(7, acts), _episode(8, acts)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[0], c[0])
    env = gym.make(ENV_ID, **SMALL)
    o1, _ = env.reset(seed=4)
    env.step(env.action_space.sample())
    o2, _ = env.reset(seed=4)
    o3, _ = env.reset()  # the next episode of the same streams: another start
    np.testing.assert_array_equal(o1, o2)
    assert not np.array_equal(o2, o3)


@pytest.mark.parametrize(
    "kwargs,needle",
    [
        ({"horizon": 0}, "horizon: must be an integer >= 1, got 0"),
        ({"action": "grid"}, "action: must be one of ['box', 'discrete'], got 'grid'"),
        ({"reward": {"corridor_width": -1.0}}, "reward.corridor_width: must be > 0"),
        ({"noise": {"sigma_thta": 0.1}}, "noise.sigma_thta: no such key"),
        ({"world": {"size": -1.0}}, "world.size: must be finite and > 0"),
    ],
)
def test_bad_values_name_their_key(kwargs, needle):
    with pytest.raises(build.ConfigError) as e:
        gym.make_vec(ENV_ID, num_envs=2, **kwargs)
    assert needle in str(e.value) and "\n" not in str(e.value)


def test_benchmark_quick_mode_writes_its_section(tmp_path, monkeypatch, capsys):
    """benchmarks/bench_env.py --quick: the table (raw leg, vector env, SB3 adapter) into its section."""
    pytest.importorskip("stable_baselines3", reason="the [rl] extra (stable-baselines3) is not installed")
    import importlib
    import sys
    from pathlib import Path

    bench = Path(__file__).resolve().parents[1] / "benchmarks"
    monkeypatch.syspath_prepend(str(bench))
    page = tmp_path / "rl.md"
    page.write_text("# page\n\n<!-- bench_env:start -->\n<!-- bench_env:end -->\n")
    monkeypatch.setattr(sys, "argv", ["bench_env.py", "--quick", "--out", str(page)])
    importlib.import_module("bench_env").main()
    text = page.read_text()
    assert "| 8 | raw Simulator.leg |" in text and "| 8 | SB3 adapter |" in text and "--quick" in text
