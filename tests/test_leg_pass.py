"""The whole-leg compiled pass (torchslam.leg_pass) against the torch loop of Simulator.leg on the same
draws: every sensor model and documented option, both controllers, capped and held legs, B = 1 and
B = 10,000, float32 and float64; the noise stream is left where the torch loop leaves it; every case the
pass does not support falls back to torch."""

import math

import pytest
import torch

from torchslam import MotionModel, RangeBearingSensor, csrc, initial_belief, leg_pass
from torchslam.controller import ControllerParams, SplineTracker
from torchslam.noise import FixedNoise, GroupedNoise
from torchslam.rollout import Simulator
from torchslam.spline import sample_action_set
from torchslam.world import sample_landmarks, sample_next_waypoint, sample_poses

pytestmark = pytest.mark.skipif(
    csrc.leg_extension() is None, reason=f"compiled leg pass unavailable: {csrc.leg_extension_error()}"
)

FIELDS = (
    "true_pose",
    "pose_trace",
    "pose_det",
    "map_trace_mapped",
    "map_sse_mapped",
    "path_length",
    "max_abs_turn",
    "total_abs_turn",
    "max_line_distance",
)
TOL = {torch.float64: dict(rtol=1e-9, atol=1e-10), torch.float32: dict(rtol=2e-3, atol=2e-4)}


def _batch(B, L, seed, dtype, size=20.0):
    g = torch.Generator().manual_seed(seed)
    pose = sample_poses(B, size, margin=2.0, generator=g)
    goal = sample_next_waypoint(pose[:, :2], 3.0, 7.0, size, generator=g)
    lms = sample_landmarks(B, L, size, generator=g)
    actions = sample_action_set(B, seed=seed)
    pose_cov = torch.diag(torch.tensor([1e-3, 2e-3, 1e-4], dtype=torch.float64))
    bel = initial_belief(pose, pose_cov, L)
    cast = lambda x: x.to(dtype)  # noqa: E731
    return (
        cast(pose),
        cast(goal),
        cast(lms),
        cast(actions),
        type(bel)(cast(bel.mean), cast(bel.cov), bel.initialized),
    )


def _sim(whole_leg, *, sensor=None, motion=None, params=ControllerParams(), max_steps=150, **kw):
    sensor = RangeBearingSensor(max_range=6.0) if sensor is None else sensor
    motion = MotionModel(0.05, 0.3) if motion is None else motion
    return Simulator(motion, sensor, params, max_steps=max_steps, whole_leg=whole_leg, **kw)


def _both(make_sim, pose, goal, lms, act, bel, noise_of):
    """Torch loop and compiled pass on the same draws; checks the pass ran; returns both results and the
    next draw of each noise source (the stream after the leg)."""
    out = []
    for whole in (False, True):
        sim = make_sim(whole)
        noise = noise_of()
        calls = []
        saved = leg_pass.run
        leg_pass.run = lambda *a, calls=calls, orig=saved, **k: calls.append(1) or orig(*a, **k)
        try:
            with torch.no_grad():
                res = sim.leg(true_pose=pose, belief=bel, landmarks=lms, goal=goal, action=act, noise=noise)
        finally:
            leg_pass.run = saved
        assert bool(calls) == whole, "the pass should run exactly when whole_leg is on"
        nxt = noise.draw(lms.shape[1], dtype=pose.dtype, device=pose.device)
        out.append((res, nxt))
    return out


def _assert_same(a, b, dtype):
    (ra, na), (rb, nb) = a, b
    assert torch.equal(ra.steps, rb.steps)
    assert torch.equal(ra.reached, rb.reached)
    assert torch.equal(ra.belief.initialized, rb.belief.initialized)
    for f in FIELDS:
        torch.testing.assert_close(getattr(rb, f), getattr(ra, f), **TOL[dtype], msg=f)
    torch.testing.assert_close(rb.belief.mean, ra.belief.mean, **TOL[dtype])
    torch.testing.assert_close(rb.belief.cov, ra.belief.cov, **TOL[dtype])
    assert torch.equal(na[0], nb[0]) and torch.equal(na[1], nb[1]), "the noise stream must continue alike"


SENSORS = {
    "constant": lambda: RangeBearingSensor(max_range=6.0),
    "proportional": lambda: RangeBearingSensor(sigma_range=0.02, max_range=6.0, noise_model="proportional"),
    "fov": lambda: RangeBearingSensor(max_range=5.0, fov=math.radians(180.0), min_range=0.5),
    "min_range": lambda: RangeBearingSensor(max_range=8.0, min_range=1.0),
}


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
@pytest.mark.parametrize("sensor", sorted(SENSORS))
@pytest.mark.parametrize("controller", ["spline", "hand"])
def test_pass_equals_torch_loop(dtype, sensor, controller):
    B, L = 48, 10
    pose, goal, lms, actions, bel = _batch(B, L, seed=3, dtype=dtype)
    act = actions if controller == "spline" else None
    groups = torch.arange(B) // 4  # common random numbers within groups of four

    def make(whole):
        return _sim(whole, sensor=SENSORS[sensor]())

    a, b = _both(
        make, pose, goal, lms, act, bel, lambda: GroupedNoise(groups, torch.Generator().manual_seed(5))
    )
    assert a[0].steps.unique().numel() > 1, "legs should end at different times (held legs)"
    _assert_same(a, b, dtype)


@pytest.mark.parametrize(
    "option",
    ["gate", "motion_floor", "hand_single", "capped", "window", "fixed_noise", "b1", "own_tracker"],
)
def test_pass_options(option):
    dtype, B, L = torch.float64, 32, 8
    pose, goal, lms, actions, bel = _batch(B, L, seed=7, dtype=dtype)
    act, kw, params, motion = actions, {}, ControllerParams(), None
    noise_of = lambda: GroupedNoise.independent(B, 11)  # noqa: E731
    max_steps = 150
    if option == "gate":
        kw["gate_prob"] = 0.9  # tight enough that some readings are gated
    elif option == "motion_floor":
        motion = MotionModel(0.05, 0.3, floor_trans=0.01, floor_theta=0.02)
    elif option == "hand_single":
        act, params = None, ControllerParams(hand_turn="single")
    elif option == "capped":
        max_steps = 9
    elif option == "window":
        params = ControllerParams(carrot_window=4, path_samples=31, lookahead=0.6)
    elif option == "fixed_noise":
        fixed = FixedNoise.sample(200, B, L, seed=2)
        noise_of = fixed.reset
    elif option == "b1":
        pose, goal, lms, act, bel = pose[:1], goal[:1], lms[:1], act[:1], type(bel)(*(x[:1] for x in bel))
        noise_of = lambda: GroupedNoise.independent(1, 11)  # noqa: E731

    def make(whole):
        sim = _sim(whole, motion=motion, params=params, max_steps=max_steps, **kw)
        if option == "own_tracker":  # the tracker's own parameters, not the simulator's, steer the leg
            sim.tracker = SplineTracker(ControllerParams(kp=2.5, kd=0.3, lookahead=1.4))
        return sim

    a, b = _both(make, pose, goal, lms, act, bel, noise_of)
    if option == "capped":
        assert not bool(a[0].reached.any()) and int(a[0].steps.max()) == max_steps
    _assert_same(a, b, dtype)


def test_pass_large_batch():
    """B = 10,000 in float32 (PSDP's dtype), few landmarks and a short cap: cheap."""
    B, L, dtype = 10_000, 4, torch.float32
    pose, goal, lms, _, bel = _batch(B, L, seed=1, dtype=dtype)
    actions = sample_action_set(B, seed=4).to(dtype)
    groups = torch.arange(B) // 100

    def make(whole):
        return _sim(whole, max_steps=12)

    a, b = _both(
        make, pose, goal, lms, actions, bel, lambda: GroupedNoise(groups, torch.Generator().manual_seed(0))
    )
    # float32: a leg may end one step earlier or later where the goal test sits at a rounding; rare
    same = a[0].steps == b[0].steps
    assert float(same.float().mean()) > 0.999
    for f in ("pose_trace", "path_length", "max_line_distance"):
        torch.testing.assert_close(getattr(b[0], f)[same], getattr(a[0], f)[same], rtol=2e-3, atol=2e-4)
    assert torch.equal(a[1][0], b[1][0])


def test_fixed_noise_exhausted_raises_like_torch():
    pose, goal, lms, actions, bel = _batch(4, 6, seed=0, dtype=torch.float64)
    for whole in (False, True):
        noise = FixedNoise.sample(3, 4, 6, seed=0)
        with pytest.raises(RuntimeError, match="FixedNoise: exhausted after 3 steps"), torch.no_grad():
            _sim(whole).leg(true_pose=pose, belief=bel, landmarks=lms, goal=goal, action=actions, noise=noise)


class _Slower(MotionModel):
    def forward(self, pose, control):
        return super().forward(pose, 0.5 * control)


class _OwnNoise:
    def __init__(self, B, L):
        self.inner = GroupedNoise.independent(B, 0)

    def draw(self, num_landmarks, *, dtype, device):
        return self.inner.draw(num_landmarks, dtype=dtype, device=device)


@pytest.mark.parametrize(
    "case", ["record", "grad", "no_ext", "torch_filter", "joint", "motion_subclass", "smooth", "own_noise"]
)
def test_unsupported_falls_back_to_torch(case, monkeypatch):
    B, L = 6, 5
    pose, goal, lms, actions, bel = _batch(B, L, seed=2, dtype=torch.float64)
    kw, motion, noise, record = {}, None, GroupedNoise.independent(B, 3), False
    if case == "record":
        record = True
    elif case == "grad":
        actions = actions.clone().requires_grad_()
    elif case == "no_ext":
        monkeypatch.setenv("TORCHSLAM_NO_EXT", "1")
    elif case == "torch_filter":
        kw["backend"] = "torch"
    elif case == "joint":
        kw["update"] = "joint"
    elif case == "motion_subclass":
        motion = _Slower(0.05, 0.3)
    elif case == "own_noise":
        noise = _OwnNoise(B, L)
    sim = _sim(True, motion=motion, **kw)
    if case == "smooth":
        sim.tracker = SplineTracker(sim.params, smooth_saturation=True)
    called = []
    monkeypatch.setattr(leg_pass, "run", lambda *a, **k: called.append(1))
    res = sim.leg(
        true_pose=pose, belief=bel, landmarks=lms, goal=goal, action=actions, noise=noise, record=record
    )
    assert not called and res.steps.numel() == B
    if case == "grad":
        res.pose_trace.sum().backward()
        assert actions.grad is not None


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_tiny_psdp_run_same_labels_and_step_files(dtype, tmp_path, compose_config):
    """train/psdp.py with the pass (the default) and with the torch loop (``filter.whole_leg=false``):
    the same labels and, to rounding, the same step files (features, action values, hand values).
    float32 (PSDP's default dtype): values agree to ~1e-3 of their scale but for the rare rollout a 1-ulp
    flip of a discrete event sends elsewhere; labels are equal on this seed (two actions whose values lie
    within that could swap)."""
    import json

    import numpy as np

    from train.psdp import train

    tiny = ["psdp.m1=16", "psdp.num_actions=6", "horizon=2", "psdp.cv_folds=2", "example_episodes=0"]
    runs = {}
    for whole in ("true", "false"):
        run = tmp_path / whole
        train(compose_config("psdp", [*tiny, f"dtype={dtype}", f"filter.whole_leg={whole}"]), run)
        runs[whole] = run / "policy"
    steps = json.loads((runs["true"] / "manifest.json").read_text())["steps"]
    other = json.loads((runs["false"] / "manifest.json").read_text())["steps"]
    tol = TOL[getattr(torch, dtype)]
    for t, st in steps.items():
        assert st["label_histogram"] == other[t]["label_histogram"]
        with (
            np.load(runs["true"] / st["data"]["file"]) as a,
            np.load(runs["false"] / st["data"]["file"]) as b,
        ):
            assert sorted(a.files) == sorted(b.files)
            np.testing.assert_array_equal(a["labels"], b["labels"])
            for key in ("features", "values", "hand_values"):
                # float32: a value is a difference of traces after two legs, whose 1-ulp differences the
                # float32 filter grows to ~1e-4 of the traces: absolute tolerance on the values' scale
                atol = tol["atol"] * (1.0 if dtype == "float64" else 10.0 * float(np.abs(b[key]).max()))
                if dtype == "float64":
                    np.testing.assert_allclose(a[key], b[key], rtol=tol["rtol"], atol=atol, err_msg=key)
                    continue
                # float32 only: a 1-ulp difference can flip a discrete event of a leg (a reading at the gate,
                # the arrival test), after which that rollout takes other steps and its value moves by
                # units (observed: 1 of 96 values, -2.54 vs -4.03, with the defaults of 2026-12-22 on an
                # AVX512 and an AVX2 ATen path). The float64 case above checks the algorithms are the same;
                # here the labels must agree and at most 1 in 32 values may leave the round-off band.
                close = np.isclose(a[key], b[key], rtol=tol["rtol"], atol=atol)
                assert close.mean() >= 1 - 1 / 32, (key, int((~close).sum()), close.size)
