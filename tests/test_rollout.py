import pytest
import torch

from torchslam import MotionModel, RangeBearingSensor, initial_belief
from torchslam.episodes import run_episodes
from torchslam.mdp import waypoint_features
from torchslam.noise import FixedNoise, GroupedNoise, derive_seed
from torchslam.policy import Policy
from torchslam.rollout import Simulator
from torchslam.spline import sample_action_set
from torchslam.world import sample_landmarks, sample_next_waypoint, sample_poses, sample_waypoints

F64 = torch.float64
FIELDS = (
    "pose_trace",
    "pose_det",
    "map_trace_mapped",
    "map_sse_mapped",
    "path_length",
    "max_abs_turn",
    "steps",
    "reached",
)


def _mixed_batch(B=6, L=8, seed=0):
    g = torch.Generator().manual_seed(seed)
    pose = sample_poses(B, 20.0, margin=2.0, generator=g)
    goal = sample_next_waypoint(pose[:, :2], 3.0, 6.0, 20.0, generator=g)
    lms = sample_landmarks(B, L, 20.0, generator=g)
    actions = sample_action_set(B, seed=seed)
    pose_cov = torch.diag(torch.tensor([1e-3, 2e-3, 1e-4], dtype=F64))
    return pose, goal, lms, actions, initial_belief(pose, pose_cov, L)


def _sim(max_steps=120):
    return Simulator(MotionModel(0.05, 0.3), RangeBearingSensor(max_range=6.0), max_steps=max_steps)


def _slice_belief(bel, i):
    return type(bel)(*(x[i : i + 1] for x in bel))


def test_batched_equals_per_element_loop():
    B, L, K = 6, 8, 120
    pose, goal, lms, actions, bel = _mixed_batch(B, L)
    noise = FixedNoise.sample(K, B, L, seed=1)
    sim = _sim(K)
    for act in (actions, None):
        res = sim.leg(true_pose=pose, belief=bel, landmarks=lms, goal=goal, action=act, noise=noise.reset())
        assert res.steps.unique().numel() > 1, "the batch should finish at different times"
        for i in range(B):
            one = FixedNoise(noise.motion[:, i : i + 1], noise.sensor[:, i : i + 1])
            r1 = sim.leg(
                true_pose=pose[i : i + 1],
                belief=_slice_belief(bel, i),
                landmarks=lms[i : i + 1],
                goal=goal[i : i + 1],
                action=None if act is None else act[i : i + 1],
                noise=one,
            )
            for f in FIELDS:
                torch.testing.assert_close(getattr(res, f)[i : i + 1], getattr(r1, f), rtol=1e-10, atol=1e-12)
            torch.testing.assert_close(res.belief.mean[i : i + 1], r1.belief.mean, rtol=1e-10, atol=1e-12)
            torch.testing.assert_close(res.belief.cov[i : i + 1], r1.belief.cov, rtol=1e-10, atol=1e-12)
            torch.testing.assert_close(res.true_pose[i : i + 1], r1.true_pose, rtol=1e-10, atol=1e-12)


def test_common_random_numbers_within_groups():
    B, L = 4, 8
    pose, goal, lms, actions, bel = _mixed_batch(B, L, seed=2)
    # duplicate every state: two copies of one state with the same action and group are identical
    rep = lambda x: x.repeat_interleave(2, 0)  # noqa: E731
    groups = torch.arange(B).repeat_interleave(2)
    sim = _sim()
    res = sim.leg(
        true_pose=rep(pose),
        belief=type(bel)(*(rep(x) for x in bel)),
        landmarks=rep(lms),
        goal=rep(goal),
        action=rep(actions),
        noise=GroupedNoise(groups, torch.Generator().manual_seed(0), B),
    )
    torch.testing.assert_close(res.pose_trace[0::2], res.pose_trace[1::2], rtol=0, atol=0)
    torch.testing.assert_close(res.map_sse_mapped[0::2], res.map_sse_mapped[1::2], rtol=0, atol=0)
    # different groups see different noise
    res2 = sim.leg(
        true_pose=rep(pose),
        belief=type(bel)(*(rep(x) for x in bel)),
        landmarks=rep(lms),
        goal=rep(goal),
        action=rep(actions),
        noise=GroupedNoise.independent(2 * B, 0),
    )
    assert not torch.equal(res2.true_pose[0::2], res2.true_pose[1::2])


def test_step_cap_is_reported():
    pose, goal, lms, actions, bel = _mixed_batch()
    sim = _sim(max_steps=3)
    res = sim.leg(
        true_pose=pose,
        belief=bel,
        landmarks=lms,
        goal=goal,
        action=actions,
        noise=GroupedNoise.independent(pose.shape[0], 0),
    )
    assert not res.reached.any()
    assert (res.steps == 3).all()


def test_metrics_are_consistent():
    pose, goal, lms, actions, bel = _mixed_batch(B=8, seed=4)
    res = _sim().leg(
        true_pose=pose,
        belief=bel,
        landmarks=lms,
        goal=goal,
        action=actions,
        noise=GroupedNoise.independent(8, 1),
    )
    P = res.belief.cov
    torch.testing.assert_close(res.pose_trace, torch.diagonal(P[:, :3, :3], dim1=1, dim2=2).sum(-1))
    torch.testing.assert_close(res.pose_det, torch.linalg.det(P[:, :3, :3]))
    torch.testing.assert_close(res.map_trace_mapped, torch.diagonal(P[:, 3:, 3:], dim1=1, dim2=2).sum(-1))
    init = res.belief.initialized
    sse = ((res.belief.landmarks - lms).square().sum(-1) * init).sum(-1)
    torch.testing.assert_close(res.map_sse_mapped, sse)
    assert (res.pose_det > 0).all() and (res.map_trace_mapped >= 0).all()


class _FixedLabels:
    """A per-step classifier that returns fixed labels and records the features it was shown."""

    kind = "fixed"

    def __init__(self, labels, seen):
        self.labels, self.seen = labels, seen

    def predict_torch(self, X):
        self.seen.append(X.clone())
        return self.labels


def test_multi_leg_policy_equals_chained_legs():
    """run_episodes (the multi-leg loop evaluation uses) with a policy is the chain of single legs with the
    actions the policy picks: bitwise equal, pi_{n+1} sees the window of waypoints n..n+K-1 from the belief
    leg n starts with, and each leg starts where the previous one ended."""
    B, L, N, K = 4, 6, 3, 2
    g = torch.Generator().manual_seed(5)
    pose = sample_poses(B, 20.0, margin=2.0, generator=g)
    wps = sample_waypoints(pose[:, :2], N + K - 1, 3.0, 6.0, 20.0, generator=g)
    lms = sample_landmarks(B, L, 20.0, generator=g)
    flat = sample_action_set(B * N, seed=1)
    acts = flat.reshape(B, N, 3)  # acts[i, n] = flat[i * N + n]
    bel = initial_belief(pose, 1e-3 * torch.eye(3, dtype=F64), L)
    sim = _sim()
    seen = []
    policy = Policy([_FixedLabels(torch.arange(B) * N + n, seen) for n in range(N)], flat, window=K)

    r1 = run_episodes(
        sim,
        policy,
        true_pose=pose,
        belief=bel,
        landmarks=lms,
        waypoints=wps,
        num_legs=N,
        window=K,
        noise_seed=0,
    )
    r2, starts = [], []
    true, b = pose, bel
    for n in range(N):
        starts.append(b)
        res = sim.leg(
            true_pose=true,
            belief=b,
            landmarks=lms,
            goal=wps[:, n],
            action=acts[:, n],
            noise=GroupedNoise.independent(B, derive_seed(0, "leg", n)),
        )
        r2.append(res)
        true, b = res.true_pose, res.belief
    assert len(r1) == N and len(seen) == N
    for n in range(N):
        assert torch.equal(seen[n], waypoint_features(starts[n].pose, wps[:, n : n + K]))
    for x, y in zip(r1, r2):
        for f in FIELDS:
            torch.testing.assert_close(getattr(x, f), getattr(y, f), rtol=0, atol=0)
        torch.testing.assert_close(x.belief.cov, y.belief.cov, rtol=0, atol=0)
    # each leg starts where the previous ended: the later legs started near the previous goal
    for n in range(N - 1):
        assert ((r1[n].belief.pose[:, :2] - wps[:, n]).norm(dim=-1) < sim.params.goal_tolerance).all()


def test_no_landmarks_runs():
    pose, goal, _, actions, _ = _mixed_batch(B=3)
    bel = initial_belief(pose, 1e-3 * torch.eye(3, dtype=F64), 0)
    res = _sim().leg(
        true_pose=pose,
        belief=bel,
        landmarks=pose.new_zeros(3, 0, 2),
        goal=goal,
        action=actions,
        noise=GroupedNoise.independent(3, 0),
    )
    assert res.reached.all() and (res.map_trace_mapped == 0).all() and (res.pose_trace > 3e-3).all()


def test_float32_runs_and_tracks_float64():
    pose, goal, lms, actions, bel = _mixed_batch(B=4, seed=6)
    sim = _sim()
    noise = FixedNoise.sample(sim.max_steps, 4, lms.shape[1], seed=3)  # the same draws in both dtypes
    r64 = sim.leg(true_pose=pose, belief=bel, landmarks=lms, goal=goal, action=actions, noise=noise)
    f = lambda x: x.float() if x.is_floating_point() else x  # noqa: E731
    bel32 = type(bel)(*(f(x) for x in bel))
    r32 = sim.leg(
        true_pose=f(pose),
        belief=bel32,
        landmarks=f(lms),
        goal=f(goal),
        action=f(actions),
        noise=noise.reset(),
    )
    assert r32.pose_trace.dtype == torch.float32
    same = r32.steps == r64.steps
    assert same.float().mean() >= 0.5
    torch.testing.assert_close(r32.pose_trace[same].double(), r64.pose_trace[same], rtol=1e-3, atol=1e-5)


# --- active-set compaction (Simulator.compact_below) ----------------------------------------------------


def _count_write_backs(monkeypatch):
    """Count the working-set write-backs of ``Simulator.leg`` (every compaction and the final one)."""
    import torchslam.rollout as rollout

    calls = []
    orig = rollout._write_back

    def counted(out, rows, work, in_place):
        calls.append(0 if rows is None else int(rows.numel()))
        return orig(out, rows, work, in_place)

    monkeypatch.setattr(rollout, "_write_back", counted)
    return calls


def _leg_pair(B, L, seed, act, make_noise, compact_below, update="sequential", **leg_kw):
    pose, goal, lms, actions, bel = _mixed_batch(B, L, seed=seed)
    runs = []
    for c in (0.0, compact_below):
        sim = Simulator(
            MotionModel(0.05, 0.3),
            RangeBearingSensor(max_range=6.0),
            max_steps=150,
            compact_below=c,
            update=update,
            whole_leg=False,  # compaction is the torch loop's
        )
        runs.append(
            sim.leg(
                true_pose=pose,
                belief=bel,
                landmarks=lms,
                goal=goal,
                action=None if act == "hand" else actions,
                noise=make_noise(),
                **leg_kw,
            )
        )
    return runs, pose


NOISES = {
    "grouped": lambda B, L: lambda: GroupedNoise(torch.arange(B) // 4, torch.Generator().manual_seed(3)),
    "independent": lambda B, L: lambda: GroupedNoise.independent(B, 4),
    "fixed": lambda B, L: lambda: FixedNoise.sample(150, B, L, seed=5),
}


@pytest.mark.parametrize("act", ["spline", "hand"])
@pytest.mark.parametrize("noise_kind", list(NOISES))
@pytest.mark.parametrize(
    "compact_below, update", [(0.75, "sequential"), (1.0, "sequential"), (0.75, "joint")]
)
def test_compaction_equals_uncompacted_loop(monkeypatch, act, noise_kind, compact_below, update):
    """Compacted and uncompacted legs agree: steps, reached exactly; floats to 1e-10 relative (float64).

    Bitwise equality is not guaranteed: a row at another position of a smaller batch can take the scalar
    instead of the vectorised path of ``atan2`` (1 ulp)."""
    B, L = 24, 8
    calls = _count_write_backs(monkeypatch)
    (off, on), pose = _leg_pair(B, L, 7, act, NOISES[noise_kind](B, L), compact_below, update)
    assert off.steps.unique().numel() > 2, "the batch should finish at different times"
    assert len(calls) >= 3 and min(calls[1:]) < B, f"compaction did not shrink the working set: {calls}"
    assert torch.equal(on.steps, off.steps) and torch.equal(on.reached, off.reached)
    for f in FIELDS[:-2]:
        torch.testing.assert_close(getattr(on, f), getattr(off, f), rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(on.true_pose, off.true_pose, rtol=1e-10, atol=1e-12)
    for a, b in zip(on.belief, off.belief):
        torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-12)
    assert on.true_pose.shape == (B, 3) and on.belief.cov.shape == off.belief.cov.shape


def test_compaction_float32_and_inputs_untouched():
    """float32 under no_grad (PSDP's setting, in-place write-backs): the caller's tensors are not written;
    results agree to the float32 filter's precision (1-ulp differences grow to ~1e-4 relative over a leg;
    the tolerance of ``test_float32_runs_and_tracks_float64``)."""
    B, L = 32, 8
    pose, goal, lms, actions, bel = _mixed_batch(B, L, seed=8)
    f = lambda x: x.float() if x.is_floating_point() else x  # noqa: E731
    pose, goal, lms, actions, bel = f(pose), f(goal), f(lms), f(actions), type(bel)(*(f(x) for x in bel))
    before = [x.clone() for x in (pose, *bel, lms, goal, actions)]
    res = []
    with torch.no_grad():
        for c in (0.0, 0.9):
            sim = Simulator(
                MotionModel(0.05, 0.3), RangeBearingSensor(max_range=6.0), compact_below=c, whole_leg=False
            )
            noise = GroupedNoise(torch.arange(B) // 8, torch.Generator().manual_seed(1))
            res.append(
                sim.leg(true_pose=pose, belief=bel, landmarks=lms, goal=goal, action=actions, noise=noise)
            )
    for x, y in zip(before, (pose, *bel, lms, goal, actions)):
        assert torch.equal(x, y)
    off, on = res
    assert torch.equal(on.steps, off.steps)
    for fld in FIELDS[:-2]:
        torch.testing.assert_close(getattr(on, fld), getattr(off, fld), rtol=1e-3, atol=1e-5)


def test_record_disables_compaction_and_keeps_full_batch_trajectory(monkeypatch):
    B, L = 12, 6
    calls = _count_write_backs(monkeypatch)
    (off, on), _ = _leg_pair(B, L, 9, "spline", NOISES["independent"](B, L), 0.75, record=True)
    assert calls == [], "record=True must not compact"
    T = int(off.steps.max())
    assert on.trajectory.true_pose.shape == (T + 1, B, 3) and on.trajectory.active.shape == (T, B)
    for a, b in zip(on.trajectory, off.trajectory):
        assert torch.equal(a, b)
    for f in FIELDS:
        assert torch.equal(getattr(on, f), getattr(off, f))


def test_compaction_keeps_gradients():
    """Gradients through the gathers and (out-of-place) write-backs equal the uncompacted loop's."""
    B, L, K = 6, 6, 120
    pose, goal, lms, actions, bel = _mixed_batch(B, L, seed=10)
    noise = FixedNoise.sample(K, B, L, seed=2)
    grads, steps = [], []
    for c in (0.0, 1.0):
        a = actions.clone().requires_grad_(True)
        s_th = torch.tensor(0.3, dtype=F64, requires_grad=True)
        sim = Simulator(
            MotionModel(0.05, s_th),
            RangeBearingSensor(max_range=6.0),
            max_steps=K,
            compact_below=c,
            whole_leg=False,
        )
        res = sim.leg(true_pose=pose, belief=bel, landmarks=lms, goal=goal, action=a, noise=noise.reset())
        (res.pose_trace.sum() + res.map_trace_mapped.sum()).backward()
        grads.append((a.grad, s_th.grad))
        steps.append(res.steps)
    assert steps[0].unique().numel() > 1 and torch.equal(steps[0], steps[1])
    for g_off, g_on in zip(*grads):
        assert g_on is not None and torch.isfinite(g_on).all()
        torch.testing.assert_close(g_on, g_off, rtol=1e-8, atol=1e-12)


def test_compact_below_validation():
    with pytest.raises(ValueError, match="compact_below"):
        Simulator(MotionModel(), RangeBearingSensor(), compact_below=1.5)
