import math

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


def test_controller_params_validation():
    import pytest

    for field, value in (("speed", 0.0), ("dt", -1.0), ("lookahead", float("nan")), ("kp", -1.0)):
        with pytest.raises(ValueError, match=field):
            ControllerParams(**{field: value})
