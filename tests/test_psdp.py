import numpy as np
import pytest
import torch

from torchslam import MotionModel, RangeBearingSensor
from torchslam.episodes import policy_step, run_episodes
from torchslam.mdp import sample_start_states, uncertainty, waypoint_features
from torchslam.policy import Policy
from torchslam.policy.svm import SVMClassifier
from torchslam.psdp import PSDP, PSDPSettings
from torchslam.rollout import Simulator
from torchslam.spline import sample_action_set
from torchslam.world import WorldSettings

P0 = torch.diag(torch.tensor([0.01, 0.01, 0.0025], dtype=torch.float64))


def _sim():
    return Simulator(MotionModel(0.05, 0.3), RangeBearingSensor(max_range=6.0))


def test_features_are_robot_frame_polar():
    pose = torch.tensor([[1.0, 2.0, 0.5 * np.pi]], dtype=torch.float64)
    wps = torch.tensor([[[1.0, 5.0], [4.0, 2.0]]], dtype=torch.float64)
    f = waypoint_features(pose, wps)
    torch.testing.assert_close(f, torch.tensor([[3.0, 0.0, 3.0, -0.5 * np.pi]], dtype=torch.float64))


def test_start_states_to_casts_floats_and_keeps_the_mask():
    st = sample_start_states(
        5,
        num_waypoints=2,
        world=WorldSettings(size=20.0, num_landmarks=3, min_travel=3.0, max_travel=6.0),
        pose_cov=P0,
        generator=torch.Generator().manual_seed(0),
    )
    st32 = st.to(dtype=torch.float32)
    flat = [st.true_pose, *st.belief, st.landmarks, st.waypoints]
    flat32 = [st32.true_pose, *st32.belief, st32.landmarks, st32.waypoints]
    for x, y in zip(flat, flat32, strict=True):
        if x.is_floating_point():
            assert y.dtype == torch.float32 and torch.equal(y, x.float())
        else:
            assert y.dtype == x.dtype == torch.bool and torch.equal(y, x)
    same = st.to(device="cpu")
    assert all(
        torch.equal(x, y) and x.dtype == y.dtype
        for x, y in zip(flat, [same.true_pose, *same.belief, same.landmarks, same.waypoints])
    )


def test_common_random_numbers_make_identical_actions_identical():
    """Two copies of the same action in the set must get exactly the same value from every state."""
    acts = sample_action_set(6, seed=1)
    acts = torch.cat((acts, acts[2:3]))  # action 6 == action 2
    s = PSDPSettings(horizon=2, m1=8, m2=2, world=WorldSettings(num_landmarks=6), seed=3)
    learner = PSDP(
        _sim(), acts, s, pose_cov=P0, make_classifier=lambda t: SVMClassifier(), dtype=torch.float64
    )
    data = learner.value_states(2, learner.start_states(2), [])
    np.testing.assert_array_equal(data.values[:, 6], data.values[:, 2])
    assert data.values.std(1).min() > 0, "different actions should have different values"


def test_learned_one_step_policy_beats_random_and_hand_on_held_out_states():
    A = 16
    s = PSDPSettings(horizon=1, m1=300, m2=1, world=WorldSettings(num_landmarks=10), seed=0)
    learner = PSDP(_sim(), sample_action_set(A), s, pose_cov=P0, make_classifier=lambda t: SVMClassifier())
    policy = learner.train()
    policy = Policy(policy.classifiers, policy.actions.double())
    # held-out states and noise: seeds differ from training
    g = torch.Generator().manual_seed(12345)
    st = sample_start_states(
        300,
        num_waypoints=1,
        world=WorldSettings(num_landmarks=10),
        pose_cov=P0,
        generator=g,
    )

    def reward(pol):
        res = run_episodes(
            _sim(),
            pol,
            true_pose=st.true_pose,
            belief=st.belief,
            landmarks=st.landmarks,
            waypoints=st.waypoints,
            num_legs=1,
            window=1,
            noise_seed=777,
        )
        return (uncertainty(st.belief, "trace") - res[-1].pose_trace).numpy()

    class Random:
        def predict_torch(self, X):
            return torch.randint(0, A, (X.shape[0],), generator=torch.Generator().manual_seed(5))

    learned, hand, rand = reward(policy), reward(None), reward(Policy([Random()], policy.actions))
    for other, name in ((hand, "hand"), (rand, "random")):
        d = learned - other  # paired by common random numbers
        se = d.std(ddof=1) / np.sqrt(len(d))
        assert d.mean() > 3 * se and d.mean() > 0.1, (
            f"learned vs {name}: mean gain {d.mean():.3f} (se {se:.3f})"
        )


def test_policy_step_schedule():
    assert [policy_step(n, 4) for n in range(6)] == [1, 2, 3, 4, 1, 1]
    assert [policy_step(n, 2, "restart") for n in range(5)] == [1, 2, 1, 2, 1]
    with pytest.raises(ValueError, match="iterate"):
        policy_step(3, 2, "bogus")


def test_settings_validation():
    with pytest.raises(ValueError, match="^m1: must be an integer >= 1"):
        PSDPSettings(m1=-1)
    with pytest.raises(ValueError, match="horizon"):
        PSDPSettings(horizon=0)
    with pytest.raises(ValueError, match="^metric: must be"):
        PSDPSettings(metric="max")
    with pytest.raises(ValueError, match="^warmup: must be one of"):
        PSDPSettings(warmup="policy")
    with pytest.raises(ValueError, match="^warmup_extra: must be"):
        PSDPSettings(warmup_extra=-1)


def test_warmup_legs_schedule():
    assert [PSDPSettings(horizon=4).warmup_legs(t) for t in (1, 2, 4)] == [0, 0, 0]
    assert [PSDPSettings(horizon=4, warmup="hand").warmup_legs(t) for t in (1, 2, 4)] == [0, 1, 3]
    assert [PSDPSettings(horizon=1, warmup_extra=2).warmup_legs(t) for t in (1,)] == [2]


def test_hand_warmup_starts_where_the_hand_controller_arrives():
    acts = sample_action_set(4, seed=1)
    kw = dict(horizon=3, m1=16, world=WorldSettings(num_landmarks=8), seed=5)

    def learner(**extra):
        return PSDP(
            _sim(), acts, PSDPSettings(**kw, **extra), pose_cov=P0, make_classifier=None, dtype=torch.float64
        )

    fresh, warm = learner().start_states(3), learner(warmup="hand").start_states(3)
    # step 1 is never warmed up, so it samples exactly the paper's fresh states
    for a, b in zip(learner().start_states(1), learner(warmup="hand").start_states(1), strict=True):
        for x, y in zip(
            a if isinstance(a, tuple) else (a,), b if isinstance(b, tuple) else (b,), strict=True
        ):
            torch.testing.assert_close(x, y, rtol=0, atol=0)
    # two hand legs later: the list has shifted twice, the robot stands at the old second waypoint
    torch.testing.assert_close(warm.waypoints[:, 0], fresh.waypoints[:, 2], rtol=0, atol=0)
    torch.testing.assert_close(warm.landmarks, fresh.landmarks, rtol=0, atol=0)
    # without motion noise and landmarks the hand's estimate ends within controller.goal_tolerance (0.3 m)
    # of each goal (otherwise a landmark update mid-leg can move the estimate off its straight line)
    quiet = PSDP(
        Simulator(MotionModel(0.0, 0.0), RangeBearingSensor(max_range=6.0)),
        acts,
        PSDPSettings(**{**kw, "world": WorldSettings(num_landmarks=0)}, warmup="hand"),
        pose_cov=P0,
        make_classifier=None,
        dtype=torch.float64,
    ).start_states(3)
    assert (quiet.belief.pose[:, :2] - fresh.waypoints[:, 1]).norm(dim=-1).max() <= 0.3 + 1e-9
    # the belief carries what the legs did: a grown pose covariance and mapped landmarks
    assert bool((uncertainty(warm.belief, "trace") > uncertainty(fresh.belief, "trace")).all())
    assert int(warm.belief.initialized.sum()) > 0 == int(fresh.belief.initialized.sum())
    # reproducible, and the extra legs add to the schedule
    again = learner(warmup="hand").start_states(3)
    torch.testing.assert_close(again.belief.cov, warm.belief.cov, rtol=0, atol=0)
    more = learner(warmup="hand", warmup_extra=1).start_states(3)
    torch.testing.assert_close(more.waypoints[:, 0], warm.waypoints[:, 1], rtol=0, atol=0)


def test_progress_eta_counts_the_inference_of_later_steps(monkeypatch):
    """A state of step t costs (T - t + 1) a + (T - t) b; the ETA fits a and b to the steps seen."""
    import torchslam.psdp.progress as psdp_mod
    from torchslam.psdp import Progress

    clock = [0.0]
    monkeypatch.setattr(psdp_mod.time, "perf_counter", lambda: clock[0])
    T, m1, a, b = 3, 10, 1.0, 2.0
    lines = []
    p = Progress(T, T, m1, 0.0, lambda msg, *args: lines.append((msg % args, args)))

    def tau(t):
        return (T - t + 1) * a + (T - t) * b

    def exact(t, done):
        return (m1 - done) * tau(t) + sum(m1 * tau(k) for k in range(1, t))

    for t in (3, 2, 1):
        p(t, 0, m1)
        if t == 3:  # the first line: nothing timed yet, so no number (not "at least 0 s")
            assert lines[-1][0].endswith("ETA after the first states")
        for d in range(1, m1 + 1):
            clock[0] += tau(t)
            p(t, d, m1)
            eta, lower = p.eta(t, d, m1)
            if t == 3:  # b unseen: a lower bound (simulation only), and said so
                assert lower and eta <= exact(t, d) + 1e-9 and "ETA at least" in lines[-1][0]
            else:
                assert not lower and eta == pytest.approx(exact(t, d), rel=1e-9)
    assert lines[-1][1][:4] == (1, 3, 10, 10) and lines[-1][1][-1] == pytest.approx(0.0, abs=1e-9)
