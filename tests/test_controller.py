import math

import pytest
import torch

from torchslam import MotionModel, RangeBearingSensor, initial_belief
from torchslam.controller import ControllerParams
from torchslam.noise import GroupedNoise
from torchslam.rollout import Simulator
from torchslam.spline import sample_action_set
from torchslam.world import sample_landmarks, sample_next_waypoint, sample_poses

F64 = torch.float64


def _states(S, seed, min_dist=7.0, max_dist=15.0):
    g = torch.Generator().manual_seed(seed)
    pose = sample_poses(S, 35.0, margin=3.0, generator=g)
    goal = sample_next_waypoint(pose[:, :2], min_dist, max_dist, 35.0, generator=g)
    return pose, goal


def test_every_default_action_reaches_its_goal_noise_free():
    A, S = 160, 6
    pose, goal = _states(S, seed=0)
    # include a goal straight behind the robot
    back = pose[:1].clone()
    back_goal = back[:, :2] - 8.0 * torch.stack((back[:, 2].cos(), back[:, 2].sin()), -1)
    pose, goal = torch.cat((pose, back)), torch.cat((goal, back_goal.clamp(0, 35)))
    S = pose.shape[0]
    pose, goal = pose.repeat_interleave(A, 0), goal.repeat_interleave(A, 0)
    actions = sample_action_set(A).repeat(S, 1)
    sim = Simulator(MotionModel(0.0, 0.0), RangeBearingSensor(), max_steps=400)
    bel = initial_belief(pose, torch.zeros(3, 3, dtype=F64), 0)
    lms = pose.new_zeros(pose.shape[0], 0, 2)
    res = sim.leg(
        true_pose=pose,
        belief=bel,
        landmarks=lms,
        goal=goal,
        action=actions,
        noise=GroupedNoise.independent(pose.shape[0], 0),
    )
    assert bool(res.reached.all()), f"{int((~res.reached).sum())} legs did not reach the goal"
    assert int(res.steps.max()) < 400
    # noise free: the true pose is the estimate and ends within the tolerance
    assert ((res.true_pose[:, :2] - goal).norm(dim=-1) < sim.params.goal_tolerance).all()
    # turn rate is bounded
    assert float(res.max_abs_turn.max()) <= sim.params.max_turn_step + 1e-12
    # path is at least the straight-line distance (minus the tolerance)
    straight = (goal - pose[:, :2]).norm(dim=-1)
    assert (res.path_length >= straight - sim.params.goal_tolerance - 1e-9).all()


def _hand_commands_are_turn_then_straight(ctl, act, max_turn):
    for b in range(ctl.shape[1]):
        u = ctl[act[:, b], b]
        turning = u[:, 0] == 0
        k = int(turning.long().argmin()) if not turning.all() else len(u)
        assert turning[:k].all() and not turning[k:].any(), "a rotation after the straight drive began"
        assert (u[k:, 1] == 0).all(), "the straight segment contains a rotation"
        assert (u[:k, 1].abs() <= max_turn + 1e-12).all()
        # all but the last turn step are at the maximum rate
        if k > 1:
            torch.testing.assert_close(u[: k - 1, 1].abs(), torch.full((k - 1,), max_turn, dtype=F64))
        assert (u[k:, 0] > 0).all()


def test_hand_controller_is_point_turn_then_straight():
    S = 32
    pose, goal = _states(S, seed=1)
    g = torch.Generator().manual_seed(2)
    lms = sample_landmarks(S, 10, 35.0, generator=g)
    for motion in (MotionModel(0.0, 0.0), MotionModel(0.05, 0.3)):
        sim = Simulator(motion, RangeBearingSensor())
        bel = initial_belief(pose, 1e-4 * torch.eye(3, dtype=F64), 10)
        res = sim.leg(
            true_pose=pose,
            belief=bel,
            landmarks=lms,
            goal=goal,
            action=None,
            noise=GroupedNoise.independent(S, 3),
            record=True,
        )
        assert bool(res.reached.all())
        traj = res.trajectory
        _hand_commands_are_turn_then_straight(traj.control, traj.active, sim.params.max_turn_step)
    # noise free: the final heading faces the goal from the start, and the path is the straight line
    sim = Simulator(MotionModel(0.0, 0.0), RangeBearingSensor())
    res = sim.leg(
        true_pose=pose,
        belief=initial_belief(pose, torch.zeros(3, 3, dtype=F64), 10),
        landmarks=lms,
        goal=goal,
        action=None,
        noise=GroupedNoise.independent(S, 3),
    )
    bearing = torch.atan2(goal[:, 1] - pose[:, 1], goal[:, 0] - pose[:, 0])
    torch.testing.assert_close(
        torch.remainder(res.true_pose[:, 2] - bearing + math.pi, 2 * math.pi) - math.pi,
        torch.zeros(S, dtype=F64),
        atol=1e-9,
        rtol=0,
    )
    straight = (goal - pose[:, :2]).norm(dim=-1)
    assert ((res.path_length - straight).abs() <= sim.params.goal_tolerance + 1e-9).all()


def test_hand_single_turn_is_one_rotation_command():
    """``hand_turn="single"``: the whole point turn is one odometry command, then pure translations; the
    straight segment is the same as with the rate-limited turn (noise free, so the headings agree)."""
    S = 16
    pose, goal = _states(S, seed=3)
    lms = pose.new_zeros(S, 0, 2)
    bearing = torch.atan2(goal[:, 1] - pose[:, 1], goal[:, 0] - pose[:, 0])
    phi = torch.remainder(bearing - pose[:, 2] + math.pi, 2 * math.pi) - math.pi
    runs = {}
    for mode in ("rate", "single"):
        sim = Simulator(MotionModel(0.0, 0.0), RangeBearingSensor(), ControllerParams(hand_turn=mode))
        runs[mode] = res = sim.leg(
            true_pose=pose,
            belief=initial_belief(pose, torch.zeros(3, 3, dtype=F64), 0),
            landmarks=lms,
            goal=goal,
            action=None,
            noise=GroupedNoise.independent(S, 3),
            record=True,
        )
        assert bool(res.reached.all())
    traj = runs["single"].trajectory
    for b in range(S):
        u = traj.control[traj.active[:, b], b]
        torch.testing.assert_close(u[0], torch.stack((torch.zeros((), dtype=F64), phi[b])))
        assert (u[1:, 1] == 0).all() and (u[1:, 0] > 0).all()
    torch.testing.assert_close(runs["single"].max_abs_turn, phi.abs())
    # the rate-limited turn needs ceil(|phi| / max_turn_step) commands; the drives are the same
    k = torch.ceil(phi.abs() / ControllerParams().max_turn_step).long()
    torch.testing.assert_close(runs["rate"].steps, runs["single"].steps + (k - 1).clamp_min(0))
    torch.testing.assert_close(runs["rate"].path_length, runs["single"].path_length)


def test_controller_params_validation():
    import pytest

    for field, value in (
        ("speed", 0.0),
        ("dt", -1.0),
        ("lookahead", float("nan")),
        ("kp", -1.0),
        ("hand_turn", "fast"),
    ):
        with pytest.raises(ValueError, match=field):
            ControllerParams(**{field: value})


def _target_reference(params, state, est_pose):
    """The carrot search as first written (gather of the clamped window, sqrt distances): the reference
    that :meth:`SplineTracker.target` must reproduce bit for bit."""
    p = params
    N = state.path.shape[1]
    W = min(N, p.carrot_window)
    pos = est_pose[:, None, :2]
    idx = (state.target_index[:, None] + torch.arange(W)).clamp_max(N - 1)
    pts = state.path.gather(1, idx[..., None].expand(-1, -1, 2))
    dist = (pts - pos).square().sum(-1).clamp_min(1e-18).sqrt()
    far = dist >= p.lookahead
    k = torch.where(far.any(-1), far.to(torch.uint8).argmax(-1), torch.full_like(state.target_index, W - 1))
    hi = idx.gather(1, k[:, None])[:, 0]
    lo = (hi - 1).clamp_min(0)
    p_hi = pts.gather(1, k[:, None, None].expand(-1, 1, 2))[:, 0]
    p_lo = state.path.gather(1, lo[:, None, None].expand(-1, 1, 2))[:, 0]
    d_hi = dist.gather(1, k[:, None])[:, 0]
    d_lo = (p_lo - pos[:, 0]).square().sum(-1).clamp_min(1e-18).sqrt()
    w = ((p.lookahead - d_lo) / (d_hi - d_lo).clamp_min(1e-12)).clamp(0.0, 1.0)
    w = torch.where(hi > lo, w, torch.ones_like(w))[:, None]
    return hi, p_lo + w * (p_hi - p_lo)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("lookahead, window, samples", [(1.0, 32, 101), (0.7, 5, 40), (1.3, 64, 40)])
def test_carrot_search_matches_reference_bitwise(dtype, lookahead, window, samples):
    """Strided-window search == the gather reference, bit for bit, including windows that run past the
    end of the path (clamped), windows longer than the path, no sample far enough, and samples exactly
    ``d`` away."""
    from torchslam.controller import SplineTracker

    params = ControllerParams(lookahead=lookahead, carrot_window=window, path_samples=samples)
    tracker = SplineTracker(params)
    B = 3000
    pose, goal = _states(B, seed=11, min_dist=0.5, max_dist=12.0)
    g = torch.Generator().manual_seed(12)
    state = tracker.start(pose.to(dtype), goal.to(dtype), sample_action_set(B, seed=3).to(dtype))
    ti = torch.randint(0, samples, (B,), generator=g)
    est = pose.to(dtype) + 0.5 * torch.randn(B, 3, generator=g, dtype=dtype)
    # some estimates exactly `lookahead` from a sample of their window: the >= boundary
    k = ti.clamp_max(samples - 1)
    on = torch.arange(B) % 7 == 0
    est[on, :2] = state.path[on, k[on]] - torch.tensor([lookahead, 0.0], dtype=dtype)
    state = state._replace(target_index=ti)
    hi, carrot = tracker.target(state, est)
    hi_ref, carrot_ref = _target_reference(params, state, est)
    assert torch.equal(hi, hi_ref)
    assert torch.equal(carrot, carrot_ref)
