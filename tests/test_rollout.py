import torch

from torchslam import MotionModel, RangeBearingSensor, initial_belief
from torchslam.noise import FixedNoise, GroupedNoise
from torchslam.rollout import Simulator
from torchslam.spline import sample_action_set
from torchslam.world import sample_landmarks, sample_next_waypoint, sample_poses, sample_waypoints

F64 = torch.float64
FIELDS = ("pose_trace", "pose_det", "map_trace", "map_sse", "path_length", "max_abs_turn", "steps", "reached")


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
    torch.testing.assert_close(res.map_sse[0::2], res.map_sse[1::2], rtol=0, atol=0)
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
    torch.testing.assert_close(res.map_trace, torch.diagonal(P[:, 3:, 3:], dim1=1, dim2=2).sum(-1))
    init = res.belief.initialized
    sse = ((res.belief.landmarks - lms).square().sum(-1) * init).sum(-1)
    torch.testing.assert_close(res.map_sse, sse)
    assert (res.pose_det > 0).all() and (res.map_trace >= 0).all()


def test_multi_leg_with_policy_and_tensor_actions_agree():
    B, L, N = 4, 6, 3
    g = torch.Generator().manual_seed(5)
    pose = sample_poses(B, 20.0, margin=2.0, generator=g)
    goals = sample_waypoints(pose[:, :2], N, 3.0, 6.0, 20.0, generator=g)
    lms = sample_landmarks(B, L, 20.0, generator=g)
    acts = sample_action_set(B * N, seed=1).reshape(B, N, 3)
    bel = initial_belief(pose, 1e-3 * torch.eye(3, dtype=F64), L)
    sim = _sim()
    seen = []

    def policy(n, belief, remaining):
        seen.append(remaining.shape[1])
        return acts[:, n]

    r1 = sim.legs(
        true_pose=pose,
        belief=bel,
        landmarks=lms,
        goals=goals,
        actions=acts,
        noise=GroupedNoise.independent(B, 0),
    )
    r2 = sim.legs(
        true_pose=pose,
        belief=bel,
        landmarks=lms,
        goals=goals,
        actions=policy,
        noise=GroupedNoise.independent(B, 0),
    )
    assert seen == [3, 2, 1]
    assert len(r1) == N
    for a, b in zip(r1, r2):
        torch.testing.assert_close(a.pose_trace, b.pose_trace, rtol=0, atol=0)
    # each leg starts where the previous ended: the later legs started near the previous goal
    for n in range(N - 1):
        assert ((r1[n].belief.pose[:, :2] - goals[:, n]).norm(dim=-1) < sim.params.goal_tolerance).all()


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
    assert res.reached.all() and (res.map_trace == 0).all() and (res.pose_trace > 3e-3).all()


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
