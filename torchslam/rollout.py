"""Rollout engine: execute legs for a whole batch at once.

Every batch element has its own landmarks, true pose, EKF belief, goal and action. One control step
for all elements is (time-index convention of :mod:`torchslam.ekf`):

1. the controller computes ``u_k`` from the *estimated* pose ``mu_{k-1|k-1}``;
2. the true robot moves with the noisy control (eqs. 5-9) using the source's motion draws;
3. every landmark in range of the *true* pose is measured with the source's sensor draws;
4. the filter predicts with ``u_k`` and fuses ``z_k``.

Legs end at different times: a finished element is masked (its command, true pose and belief are held)
while the rest continue. The loop stops when every element is done or after ``max_steps`` control
steps; elements stopped by the cap are reported in :attr:`LegResult.reached`, never silently.

Metrics per leg (all ``(B,)``): pose-covariance trace and determinant at the end of the leg, map
covariance trace and map sum-squared error over the *initialised* landmarks (``*_mapped``,
:mod:`torchslam.map_metrics`; a leg does not know the world, so the paper's all-``n`` versions with the
world's prior are computed by :func:`torchslam.evaluation.side_metrics`), path length (true, realised
translation), the largest commanded heading change of a single control step and the sum of their
absolute values over the leg (``total_abs_turn`` [rad]), steps taken, and the
largest distance of the true position from the straight segment between the leg's true start position
and its goal (``max_line_distance`` [m], what the corridor of :func:`torchslam.mdp.corridor_penalty`
is tested against; Kollar & Roy Sec. IV-D).
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor, nn

from . import leg_pass
from .controller import ControllerParams, HandController, SplineTracker
from .ekf import EKFSLAM
from .geometry import segment_distance
from .map_metrics import map_sse_mapped, map_trace_mapped
from .mdp import uncertainty
from .motion import MotionModel
from .noise import NoiseSource
from .sensor import RangeBearingSensor
from .types import Belief, Landmarks, Pose


class Trajectory(NamedTuple):
    """Recorded leg(s), time first.

    Attributes:
        true_pose: ``(T + 1, B, 3)``.
        est_pose: ``(T + 1, B, 3)``.
        pose_cov: ``(T + 1, B, 3, 3)``.
        control: ``(T, B, 2)`` commanded odometry (zero where inactive).
        active: ``(T, B)`` bool, the element moved at that step.
    """

    true_pose: Tensor
    est_pose: Tensor
    pose_cov: Tensor
    control: Tensor
    active: Tensor


class LegResult(NamedTuple):
    """Outcome of one leg for a batch (see the module docstring for the metrics)."""

    true_pose: Pose
    belief: Belief
    pose_trace: Tensor
    pose_det: Tensor
    map_trace_mapped: Tensor
    map_sse_mapped: Tensor
    path_length: Tensor
    max_abs_turn: Tensor
    steps: Tensor
    reached: Tensor
    trajectory: Trajectory | None = None
    max_line_distance: Tensor | None = None
    total_abs_turn: Tensor | None = None


def _write_back(
    out: list[Tensor] | None, rows: Tensor | None, work: list[Tensor], in_place: bool
) -> list[Tensor]:
    """Full-batch tensors with the rows ``rows (b,)`` replaced by the working set ``work`` (``(b, ...)``
    each). ``out is None``: the working set is the whole batch and is returned as it is. ``in_place``
    writes into ``out`` (autograd off), otherwise out-of-place ``index_copy`` keeps the graph."""
    if out is None:
        return list(work)
    assert rows is not None
    if in_place:
        return [o.index_copy_(0, rows, w) for o, w in zip(out, work)]
    return [o.index_copy(0, rows, w) for o, w in zip(out, work)]


class Simulator(nn.Module):
    """Batched, differentiable simulator of EKF-SLAM while following spline (or hand) legs.

    Args:
        motion: true and filter motion model (the filter knows the true noise model).
        sensor: true and filter sensor model.
        controller: tracking parameters shared by the spline tracker and the hand controller.
        max_steps: control-step cap per leg.
        gate_prob: optional chi-square gate of the filter.
        update: the filter's measurement update, ``"sequential"`` or ``"joint"`` (see :class:`EKFSLAM`).
        backend: the filter's implementation, ``"auto"``, ``"torch"`` or ``"cpp"`` (see :class:`EKFSLAM`).
        compact_below: active-set compaction in :meth:`leg`: when fewer than this fraction of the working
            set's legs are still running, the running ones are gathered into a smaller working set (the
            finished ones are written back to the batch). ``0`` disables it. Results equal the
            uncompacted loop up to the last bits of vectorised float kernels (see :meth:`leg`).
        whole_leg: forward-only legs run in the whole-leg compiled pass (:mod:`torchslam.leg_pass`) where
            it applies (CPU, no autograd, ``record`` off, the stock models; ``TORCHSLAM_NO_EXT=1`` or no
            compiler: never); ``False`` always runs the torch loop (the differentiable reference).

    Example:
        >>> import torch
        >>> from torchslam import MotionModel, RangeBearingSensor, initial_belief
        >>> from torchslam.noise import GroupedNoise
        >>> sim = Simulator(MotionModel(), RangeBearingSensor())
        >>> pose = torch.tensor([[0.0, 0.0, 0.0]], dtype=torch.float64)
        >>> bel = initial_belief(pose, 1e-4 * torch.eye(3, dtype=torch.float64), num_landmarks=2)
        >>> lms = torch.tensor([[[3.0, 2.0], [6.0, -1.0]]], dtype=torch.float64)
        >>> res = sim.leg(true_pose=pose, belief=bel, landmarks=lms, goal=torch.tensor([[8.0, 0.0]]).double(),
        ...               action=torch.tensor([[0.5, 0.0, 0.5]]).double(), noise=GroupedNoise.independent(1, 0))
        >>> bool(res.reached[0])
        True
    """

    def __init__(
        self,
        motion: MotionModel,
        sensor: RangeBearingSensor,
        controller: ControllerParams = ControllerParams(),
        max_steps: int = 400,
        gate_prob: float | None = None,
        compact_below: float = 0.75,
        update: str = "sequential",
        backend: str = "auto",
        whole_leg: bool = True,
    ) -> None:
        super().__init__()
        if max_steps < 1:
            raise ValueError(f"max_steps: must be >= 1, got {max_steps}")
        self.motion = motion
        self.sensor = sensor
        self.ekf = EKFSLAM(motion, sensor, gate_prob=gate_prob, update=update, backend=backend)
        self.params = controller
        self.tracker = SplineTracker(controller)
        self.hand = HandController(controller)
        self.max_steps = int(max_steps)
        if not 0.0 <= compact_below <= 1.0:
            raise ValueError(f"compact_below: must be in [0, 1], got {compact_below}")
        self.compact_below = float(compact_below)  # [-] fraction of running legs that triggers compaction
        self.whole_leg = bool(whole_leg)

    def leg(
        self,
        *,
        true_pose: Pose,
        belief: Belief,
        landmarks: Landmarks,
        goal: Tensor,
        action: Tensor | None,
        noise: NoiseSource,
        record: bool = False,
    ) -> LegResult:
        """Run one leg for the batch.

        Args:
            true_pose: ``(B, 3)``.
            belief: filter belief with ``L`` slots.
            landmarks: ``(B, L, 2)`` true landmark positions.
            goal: ``(B, 2)``.
            action: ``(B, 3)`` spline action (s_0, alpha, s_1), or ``None`` for the hand controller.
            noise: per-step draws (see :mod:`torchslam.noise`).
            record: also return the :class:`Trajectory`.

        Active-set compaction (``compact_below > 0`` and ``record`` False): the loop runs on a *working
        set* of batch rows. When fewer than ``compact_below`` of its legs are still running, the working
        set (true pose, belief, controller state, landmarks, metrics) is written back to the full batch
        and only the running rows are kept; everything is written back once more at the end. The noise
        source still draws for the full batch every step and the working set takes its rows, so common
        random numbers are unchanged. Finished legs are held either way, so the results are those of the
        uncompacted loop up to rounding: a row at another position of a smaller batch can take the scalar
        instead of the vectorised ``atan2`` (1 ulp), and a held leg's heading is no longer re-wrapped every
        step. Measured on PSDP's workload: steps and ``reached`` identical, floats within a few 1e-14
        relative in float64 and 1e-4 in float32 (the float32 filter amplifies 1-ulp differences); a leg
        ending one step earlier or later is possible in principle. Gathers and write-backs are
        differentiable (in place only under ``torch.no_grad``).

        Whole-leg pass (``whole_leg`` and :func:`torchslam.leg_pass.applies`): the loop below runs as one
        compiled loop per filter (:mod:`torchslam.leg_pass`), on the same draws and with the same results
        to rounding (a held leg is not re-wrapped either), the noise source left where this loop leaves it.
        """
        tensors = (true_pose, belief.mean, belief.cov, landmarks, goal)
        if leg_pass.applies(self, tensors if action is None else (*tensors, action), noise, action, record):
            pose, bel, path, max_turn, total_turn, steps, max_line, reached = leg_pass.run(
                self, true_pose=true_pose, belief=belief, landmarks=landmarks, goal=goal, action=action,
                noise=noise,
            )  # fmt: skip
            return LegResult(
                pose, bel, uncertainty(bel, "trace"), uncertainty(bel, "det"), map_trace_mapped(bel),
                map_sse_mapped(bel, landmarks), path, max_turn, steps, reached, None, max_line, total_turn,
            )  # fmt: skip
        B, L = belief.initialized.shape
        dtype, device = true_pose.dtype, true_pose.device
        # one copy per leg; the filter then updates its own belief in place every step
        belief = Belief(belief.mean.clone(), belief.cov.clone(), belief.initialized.clone())
        ctrl = self.hand if action is None else self.tracker
        # 1. plan from the estimated pose
        state = ctrl.start(belief.pose, goal, action)
        active = ~ctrl.done(state, belief.pose)
        path = true_pose.new_zeros(B)
        max_turn = true_pose.new_zeros(B)
        total_turn = true_pose.new_zeros(B)
        steps = torch.zeros(B, dtype=torch.long, device=device)
        line_start = true_pose[:, :2]  # the corridor's segment: true start -> goal
        max_line = true_pose.new_zeros(B)
        # working set: batch rows `rows` (None: the whole batch); `out` the full-batch results (None: not
        # compacted yet), written back in place only when autograd is off
        compact = self.compact_below > 0.0 and not record
        rows: Tensor | None = None
        out: list[Tensor] | None = None
        in_place = not torch.is_grad_enabled()
        if compact and in_place:
            true_pose = true_pose.clone()  # written back in place: not the caller's tensor
        lms = landmarks
        # the filter updates its belief in place: record copies, not views
        rec_true, rec_est, rec_cov, rec_u, rec_act = (
            [true_pose],
            [belief.pose.clone()],
            [belief.pose_cov.clone()],
            [],
            [],
        )
        for _ in range(self.max_steps):
            running = int(active.sum())  # the loop's one host sync per step
            if running == 0:
                break
            if compact and running < self.compact_below * active.shape[0]:
                # 1b. compaction: write the working set back, keep its running rows
                work = [
                    true_pose,
                    *belief,
                    path,
                    max_turn,
                    total_turn,
                    steps,
                    max_line,
                    ctrl.done(state, belief.pose),
                ]
                out = _write_back(out, rows, work, in_place)
                keep = active.nonzero()[:, 0]
                rows = keep if rows is None else rows[keep]
                true_pose, mean, cov, init, path, max_turn, total_turn, steps, max_line = (
                    x[keep] for x in work[:-1]
                )
                belief = Belief(mean, cov, init)
                state = type(state)(*(x[keep] for x in state))
                lms, active, line_start = lms[keep], active[keep], line_start[keep]
            # 2. command from the estimate, masked for finished legs
            control, state = ctrl.step(state, belief.pose)
            w = active.to(dtype)
            control = control * w[:, None]
            # 3. true motion and measurements (draws for every element keep the stream aligned)
            eps_m, eps_z = noise.draw(L, dtype=dtype, device=device)
            if rows is not None:
                eps_m, eps_z = eps_m[rows], eps_z[rows]
            moved, realised = self.motion.sample(true_pose, control, eps_m)
            true_pose = torch.where(active[:, None], moved, true_pose)
            z = self.sensor.sample(true_pose, lms, eps_z)
            visible = self.sensor.visible(true_pose, lms) & active[:, None]
            # 4. filter: predict + update in one call (fused into one pass where the compiled kernel
            #    applies); `visible` is already masked by `active`, as step masks it
            belief, _ = self.ekf.step(belief, control, z, visible, active, overwrite=True)
            # 5. bookkeeping
            path = path + realised[:, 0].abs() * w
            max_turn = torch.maximum(max_turn, control[:, 1].abs() * w)
            total_turn = total_turn + control[:, 1].abs() * w
            # a held leg's true pose does not move: its distance is the one already counted
            max_line = torch.maximum(max_line, segment_distance(true_pose[:, :2], line_start, state.goal))
            steps = steps + active.long()
            if record:
                rec_true.append(true_pose)
                rec_est.append(belief.pose.clone())
                rec_cov.append(belief.pose_cov.clone())
                rec_u.append(control)
                rec_act.append(active)
            active = active & ~ctrl.done(state, belief.pose)
        reached = ctrl.done(state, belief.pose)
        if rows is not None:
            true_pose, mean, cov, init, path, max_turn, total_turn, steps, max_line, reached = _write_back(
                out,
                rows,
                [true_pose, *belief, path, max_turn, total_turn, steps, max_line, reached],
                in_place,
            )
            belief = Belief(mean, cov, init)
        trace, det = uncertainty(belief, "trace"), uncertainty(belief, "det")
        sse = map_sse_mapped(belief, landmarks)
        traj = None
        if record:
            if rec_act:
                act, ctl = torch.stack(rec_act), torch.stack(rec_u)
            else:
                act = torch.zeros(0, B, dtype=torch.bool, device=device)
                ctl = true_pose.new_zeros(0, B, 2)
            traj = Trajectory(torch.stack(rec_true), torch.stack(rec_est), torch.stack(rec_cov), ctl, act)
        return LegResult(
            true_pose,
            belief,
            trace,
            det,
            map_trace_mapped(belief),
            sse,
            path,
            max_turn,
            steps,
            reached,
            traj,
            max_line,
            total_turn,
        )
