"""The whole-leg compiled forward pass of :meth:`torchslam.rollout.Simulator.leg`.

One C++ loop per filter over the control steps of its leg (``torchslam/csrc/leg_pass.cpp``), filters in
parallel: the controller's command from the estimate, the noisy true motion, the readings and their
visibility, the filter's prediction and sequential update (the kernels of ``ekf_update.cpp``) and the
per-step metrics, in the arithmetic order of the torch loop, so that both give the same leg on the same
draws to rounding (the C library's ``sin``/``cos``, angles wrapped by range reduction and float
bearings by a correctly rounded series, against torch's vectorised ``atan2(sin, cos)`` and ``atan2``,
each within an ulp: float64 agrees to ~1e-12, float32 to ~1e-4 relative; tested in
``tests/test_leg_pass.py``). The filter runs on a compact working copy of each filter's active block
(``ekf_update.cpp``, ``filter_update``, compact layout: the same operations, the same bits). The torch
loop stays the differentiable reference and the fallback.

Noise: the pass takes the draws of ``K`` steps at a time, drawn exactly as the torch loop draws them (one
``draw`` per step for the whole batch: :class:`~torchslam.noise.GroupedNoise` one ``randn`` of
``(num_groups, 2 + 2L)`` per step from its generator, :class:`~torchslam.noise.FixedNoise` its next
step). The torch loop draws once per loop iteration, i.e. as many steps as the longest leg; after the pass
a :class:`GroupedNoise` generator is set back to its state after that many draws (and a
:class:`FixedNoise` to that step), so the stream a caller continues with is the torch loop's.

:func:`applies` says whether a call can take the pass (CPU, float32/float64, no autograd, ``record``
off, the stock models, controllers and noise sources, the filter's compiled sequential additive update);
everything else runs the torch loop.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from . import csrc
from .controller import HandController, SplineTracker, TrackerState
from .ekf import EKFSLAM
from .geometry import sqrt_bound
from .motion import MotionModel
from .noise import FixedNoise, GroupedNoise
from .sensor import _EPS_SQ, RangeBearingSensor
from .spline import spline_coefficients
from .types import Belief

_DTYPES = (torch.float32, torch.float64)
_BLOCK_ELEMENTS = 1 << 22  # [-] normals per block of draws (32 MiB in float64); at least one step
_MAX_BLOCK = 64  # [steps] most steps per block


def _stock(obj: object, cls: type, methods: tuple[str, ...]) -> bool:
    """``obj`` is a ``cls`` whose ``methods`` are ``cls``'s own (the pass hard-codes them)."""
    return isinstance(obj, cls) and all(getattr(type(obj), m) is getattr(cls, m) for m in methods)


def applies(sim, tensors: tuple[Tensor, ...], noise: object, action: Tensor | None, record: bool) -> bool:
    """Whether :meth:`Simulator.leg` with these arguments can run the compiled pass (module docstring).

    Args:
        sim: the :class:`~torchslam.rollout.Simulator`.
        tensors: the call's tensors (true pose, belief mean / covariance, landmarks, goal, action).
        noise: the call's noise source.
        action: ``(B, 3)`` or ``None`` (hand controller).
        record: the call records the trajectory (the pass does not).
    """
    if record or not getattr(sim, "whole_leg", False) or csrc.disabled():
        return False
    ref = tensors[0]
    if ref.device.type != "cpu" or ref.dtype not in _DTYPES:
        return False
    if any(t.dtype != ref.dtype or t.device != ref.device for t in tensors):
        return False
    motion, sensor, ekf = sim.motion, sim.sensor, sim.ekf
    params = (
        motion.sigma_trans, motion.sigma_theta, motion.floor_trans, motion.floor_theta,
        sensor.sigma_range, sensor.sigma_bearing,
    )  # fmt: skip
    if torch.is_grad_enabled() and any(t.requires_grad for t in (*tensors, *params)):
        return False
    if not isinstance(ekf, EKFSLAM) or type(ekf).step is not EKFSLAM.step or ekf.motion is not motion:
        return False
    if ekf.backend == "torch" or ekf.update_mode != "sequential" or ekf.joseph != "expanded":
        return False
    if ekf.error != "additive" or ekf.sensor is not sensor:
        return False
    if not _stock(motion, MotionModel, ("forward", "jacobians", "noise_std", "control_cov", "sample")):
        return False
    sensor_methods = (
        "forward",
        "jacobians",
        "visible",
        "sample",
        "inverse",
        "inverse_jacobians",
        "noise_cov",
    )
    if not _stock(sensor, RangeBearingSensor, sensor_methods + ("unit_cov",)):
        return False
    if any(p.numel() != 1 for p in params):
        return False
    if action is None:
        if not _stock(sim.hand, HandController, ("start", "step", "done", "_geometry")):
            return False
    else:
        tracker = sim.tracker
        if not _stock(tracker, SplineTracker, ("start", "step", "done", "target")):
            return False
        if tracker.smooth_saturation:
            return False
    if isinstance(noise, GroupedNoise):
        if noise.generator.device.type != "cpu":
            return False
    elif type(noise) is not FixedNoise:
        return False
    return csrc.leg_extension() is not None


def _params(sim, c, dtype: torch.dtype) -> tuple[list[float], dict[str, object]]:
    """The kernel's parameter vector (``leg_pass.cpp``, ``Param``) and its flags; ``c`` the controller's
    :class:`~torchslam.controller.ControllerParams`."""
    s = sim.sensor
    m = sim.motion
    full = s.fov >= 2 * math.pi
    eps = float(torch.tensor(_EPS_SQ, dtype=dtype))
    c_hi = sqrt_bound(s.max_range, dtype, upper=True)
    c_lo = sqrt_bound(s.min_range, dtype, upper=False)
    params = [
        c.speed, c.dt, c.max_turn_rate, c.lookahead, c.kp, c.kd, c.goal_tolerance**2, c.min_speed_fraction,
        sqrt_bound(c.lookahead, dtype, upper=False), float(torch.tensor(1e-18, dtype=dtype)),
        c.hand_turn_step, c.step_length,
        float(m.sigma_trans), float(m.sigma_theta), float(m.floor_trans), float(m.floor_theta),
        float(s.sigma_range), float(s.sigma_bearing), s.max_range, s.min_range, 0.5 * s.fov, c_hi, c_lo,
        sim.ekf.gate_threshold,
    ]  # fmt: skip
    flags = {
        "window": int(c.carrot_window),
        "proportional": bool(s.proportional),
        "full_fov": full,
        "none_visible": eps > c_hi,
        "skip_lo": eps >= c_lo,
    }
    return params, flags


class _Draws:
    """Blocks of the noise source's per-step draws as ``(K, G, 2 + 2L)`` plus ``(B,)`` groups, and the
    rewind to the state after a given number of steps (module docstring)."""

    def __init__(self, noise: GroupedNoise | FixedNoise, B: int, L: int, dtype: torch.dtype) -> None:
        self.noise, self.L, self.dtype = noise, L, dtype
        self.taken = 0  # steps drawn so far
        if isinstance(noise, GroupedNoise):
            self.groups = noise.groups.to("cpu").contiguous()
            self.G = noise.num_groups
            self.k0 = 0
        else:
            self.groups = torch.arange(B)
            self.G = B
            self.k0 = noise.k
        self.states: list[Tensor] = []  # generator state after each draw of the last block
        self.block_start = 0

    def block(self, steps: int) -> Tensor | None:
        """The draws of the next ``<= steps`` steps (``None``: a fixed source is exhausted)."""
        E = 2 + 2 * self.L
        k = max(1, min(steps, _MAX_BLOCK, _BLOCK_ELEMENTS // max(1, self.G * E)))
        self.block_start = self.taken
        if isinstance(self.noise, GroupedNoise):
            gen, out, self.states = self.noise.generator, [], []
            for _ in range(k):
                out.append(torch.randn(self.G, E, generator=gen, dtype=self.dtype, device=gen.device))
                self.states.append(gen.get_state())
            self.taken += k
            return torch.stack(out)
        start = self.k0 + self.taken
        k = min(k, self.noise.motion.shape[0] - start)
        if k <= 0:
            return None
        m = self.noise.motion[start : start + k].to(self.dtype)
        s = self.noise.sensor[start : start + k].to(self.dtype)
        self.taken += k
        return torch.cat((m, s.reshape(k, m.shape[1], 2 * self.L)), dim=2).contiguous()

    def rewind(self, used: int) -> None:
        """Leave the source as the torch loop would after ``used`` draws (``<= taken``)."""
        if isinstance(self.noise, GroupedNoise):
            if used < self.taken:
                if used > self.block_start:
                    self.noise.generator.set_state(self.states[used - self.block_start - 1])
                else:  # not reached: every block is used but for the overdraw of the last one
                    raise AssertionError("leg pass: rewind before the last block")
        else:
            self.noise.k = self.k0 + used


def run(
    sim,
    *,
    true_pose: Tensor,
    belief: Belief,
    landmarks: Tensor,
    goal: Tensor,
    action: Tensor | None,
    noise: GroupedNoise | FixedNoise,
) -> tuple[Tensor, Belief, Tensor, Tensor, Tensor, Tensor, Tensor, Tensor]:
    """The leg loop of :meth:`Simulator.leg` in the compiled pass (call only where :func:`applies`).

    The spline tracker's path is not sampled here: the kernel evaluates the leg's spline (its
    coefficients, ``spline_coefficients``) at the tracker's sample parameters where the carrot search
    reads a sample, with the operations of ``spline_eval``.

    Returns:
        true pose ``(B, 3)``, belief, and ``(B,)`` path length, max and total turn, steps (long), max line
        distance, reached (bool).
    """
    ext = csrc.leg_extension()
    B, L = belief.initialized.shape
    dtype = true_pose.dtype
    hand = action is None
    ctrl = sim.hand if hand else sim.tracker
    pose = true_pose.clone().contiguous()
    # the output belief; the kernel's first block copies the caller's into it filter by filter (one pass
    # over the covariances instead of a clone and then the pass)
    mean_src, cov_src = belief.mean.contiguous(), belief.cov.contiguous()
    mean, cov = torch.empty_like(mean_src), torch.empty_like(cov_src)
    init = belief.initialized.clone().contiguous()
    est = mean_src[:, :3]
    zeros = pose.new_zeros(B)
    ti, prev = torch.zeros(B, dtype=torch.long), zeros.clone()
    if hand:
        state = ctrl.start(est, goal, action)
        coef, ts = pose.new_zeros(0), pose.new_zeros(0)
        turning = state.turning.clone().contiguous()
    else:
        # SplineTracker.start without its (B, N, 2) samples (the kernel evaluates the spline where it
        # reads a sample): carrot index 0, no previous error, first step
        coef = spline_coefficients(start=est[:, :2], heading=est[:, 2], goal=goal, action=action).contiguous()
        ts = torch.linspace(0.0, 1.0, ctrl.params.path_samples, dtype=dtype)
        state = TrackerState(coef.new_zeros(B, 0, 2), ti, prev, torch.ones(B, dtype=torch.bool), goal)
        turning = torch.zeros(B, dtype=torch.bool)
    active = (~ctrl.done(state, est)).contiguous()
    first = active.clone() if hand else state.first
    path_len, max_turn, total_turn, max_line = (zeros.clone() for _ in range(4))
    steps = torch.zeros(B, dtype=torch.long)
    goal_c = goal.contiguous()
    line_start = pose[:, :2].clone()
    lms = landmarks.contiguous()
    R = sim.sensor.unit_cov(mean_src)
    params, flags = _params(sim, ctrl.params, dtype)
    draws = _Draws(noise, B, L, dtype)
    iters = 0
    with torch.no_grad():
        src = (mean_src, cov_src)
        if not (iters < sim.max_steps and bool(active.any())):
            mean.copy_(mean_src)  # no block runs: the leg leaves the belief as it is
            cov.copy_(cov_src)
        while iters < sim.max_steps and bool(active.any()):
            eps = draws.block(sim.max_steps - iters)
            if eps is None:
                raise RuntimeError(f"FixedNoise: exhausted after {draws.k0 + draws.taken} steps")
            ext.leg_run(
                params, flags["window"], hand, flags["proportional"], flags["full_fov"],
                flags["none_visible"], flags["skip_lo"], pose, mean, cov, *src, init, lms, goal_c, line_start,
                coef, ts, ti, prev, first, turning, active, path_len, max_turn, total_turn, steps, max_line,
                eps, draws.groups, R,
            )  # fmt: skip
            iters += eps.shape[0]
            src = (mean, cov)
    draws.rewind(int(steps.max()) if B else 0)
    out = Belief(mean, cov, init)
    if hand:
        state = state._replace(turning=turning)
    reached = ctrl.done(state, out.pose)
    return pose, out, path_len, max_turn, total_turn, steps, max_line, reached
