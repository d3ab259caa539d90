"""Decisions made by simulating from the belief: gradient refinement of a policy's action, and the
best-of-the-action-set oracle.

At decision time the robot knows its EKF belief, not the world. A *belief world* is one sample of what
the belief allows: the true pose drawn from the pose marginal ``N(mu_x, P_xx)``, every mapped landmark
at its estimate, every unmapped one uniform over the world (the prior of
:func:`torchslam.world.landmark_prior`). ``R`` belief worlds, each with its own motion and sensor noise,
score an action ``a`` of state ``b`` by the mean end-of-leg pose uncertainty

.. math::

    f_b(a) = \\frac{1}{R} \\sum_{r=1}^{R} u\\big(\\text{leg}(a; w_{br}, \\varepsilon_{br})\\big)
             + \\text{corridor penalty},

with the worlds ``w`` and noise ``eps`` fixed for the whole decision (common random numbers). Two
deciders use it:

* :func:`refine_actions`: from a starting action (the policy's), ``steps`` gradient steps on ``f`` in
  box-normalised coordinates ``y = (a - lo) / (hi - lo)``, projected into ``[0, 1]^3`` (the action stays
  in the box), the best iterate returned, so the result is never worse than the start on these draws.
  Two methods: ``"linesearch"`` (the default), projected steepest descent with a batched backtracking line
  search: from ``y`` with gradient ``g``, the trial points
  ``clip(y - lr 2^{-j} g / |g|_inf, 0, 1)``, ``j = 0..backtrack-1`` (the largest coordinate moves by
  ``lr 2^{-j}``), are scored in one batched simulation and the best is taken if it beats ``f(y)``;
  and ``"adam"``, projected Adam with step ``lr``. ``f`` is piecewise smooth (a leg's step count and a
  landmark's visibility change in jumps the pathwise gradient cannot see), so a fixed step often lands
  past a jump: on 100 development states of the default world (seed 7, not an evaluation seed;
  ``benchmarks/refine_methods.py``, table in ``docs/differentiable.md``) 5 Adam steps of 0.05 improved
  71 % of the starts (75 % with 16 draws), the line search with 7 step sizes 99 %. Cost per step: one leg with a graph and ``backtrack``
  legs without one, per belief world.
* :func:`best_of_set`: ``f`` of every action of a fixed set (the 160 of PSDP), the argmin: the oracle
  "best of the 160 actions simulated at decision time".

:class:`RefinedPolicy` and :class:`OraclePolicy` drive episodes (:func:`torchslam.episodes.run_episodes`
calls ``decide(t, belief, waypoints)``) with new belief worlds at every decision, keyed by
``(seed, decision count)``: never the evaluation's own noise stream.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import torch
from torch import Tensor

from .mdp import corridor_penalty, uncertainty
from .noise import GroupedNoise, derive_seed
from .policy import Policy
from .rollout import Simulator
from .spline import ActionRanges
from .types import Belief, Landmarks, Pose


@dataclass(frozen=True)
class DecisionSettings:
    """How a decision is simulated (plain values)."""

    steps: int = 5  # [-] refinement: gradient steps; 0: no refinement
    lr: float = 0.05  # refinement step size in box units (1 = the whole range of a parameter)
    draws: int = 4  # [-] R belief worlds per decision
    method: str = "linesearch"  # "linesearch" (backtracking steepest descent) or "adam" (module docstring)
    backtrack: int = 7  # [-] line search: trial step sizes lr 2^-j, j < backtrack
    metric: str = "trace"
    world_size: float = 35.0  # [m] the prior of an unmapped landmark
    corridor_width: float | None = None  # [m] (torchslam.mdp.corridor_penalty)
    corridor_penalty: float = 100.0
    corridor_softness: float = 0.02  # [m] of the smooth penalty the refinement's gradient sees
    seed: int = 0

    def __post_init__(self) -> None:
        if not (isinstance(self.steps, int) and self.steps >= 0):
            raise ValueError(f"steps: must be an integer >= 0, got {self.steps!r}")
        if not (isinstance(self.draws, int) and self.draws >= 1):
            raise ValueError(f"draws: must be an integer >= 1, got {self.draws!r}")
        if not (math.isfinite(self.lr) and self.lr > 0):
            raise ValueError(f"lr: must be finite and > 0, got {self.lr}")
        if self.method not in ("linesearch", "adam"):
            raise ValueError(f"method: must be 'linesearch' or 'adam', got {self.method!r}")
        if not (isinstance(self.backtrack, int) and self.backtrack >= 1):
            raise ValueError(f"backtrack: must be an integer >= 1, got {self.backtrack!r}")


def belief_worlds(
    belief: Belief, draws: int, *, world_size: float, generator: torch.Generator
) -> tuple[Pose, Landmarks, Belief]:
    """``R = draws`` belief worlds per state (module docstring); element ``(b, r)`` is row ``b * R + r``.

    Args:
        belief: ``B`` beliefs with ``L`` slots.

    Returns:
        ``(true_pose (B R, 3), landmarks (B R, L, 2), belief repeated (B R))``.
    """
    B, L = belief.initialized.shape
    dtype, device = belief.mean.dtype, belief.mean.device
    idx = torch.arange(B, device=device).repeat_interleave(draws)
    bel = Belief(belief.mean[idx], belief.cov[idx], belief.initialized[idx])
    P = bel.pose_cov.double().cpu()
    chol = torch.linalg.cholesky(0.5 * (P + P.mT) + 1e-12 * torch.eye(3, dtype=torch.float64))
    eps = torch.randn(B * draws, 3, 1, generator=generator, dtype=torch.float64)
    pose = bel.pose.double().cpu() + (chol @ eps)[..., 0]
    pose[:, 2] = torch.atan2(torch.sin(pose[:, 2]), torch.cos(pose[:, 2]))
    est = bel.landmarks.double().cpu()
    prior = world_size * torch.rand(B * draws, L, 2, generator=generator, dtype=torch.float64)
    lms = torch.where(bel.initialized.cpu()[..., None], est, prior)
    return pose.to(dtype=dtype, device=device), lms.to(dtype=dtype, device=device), bel


def _objective(
    sim: Simulator,
    worlds: tuple[Pose, Landmarks, Belief],
    goal: Tensor,
    action: Tensor,
    s: DecisionSettings,
    noise_seed: int,
    smooth: bool,
) -> Tensor:
    """``(B,)`` ``f_b(a)`` of ``action (B, 3)`` in the belief worlds (fixed noise for ``noise_seed``); or,
    for ``action (B, J, 3)``, ``(B, J)``: every one of ``J`` actions per state in the same worlds and noise."""
    pose, lms, bel = worlds
    R = s.draws
    B = goal.shape[0]
    J = 1 if action.dim() == 2 else action.shape[1]
    acts = action.reshape(B, 1, J, 3).expand(B, R, J, 3).reshape(-1, 3)
    # rows (b, r, j): belief world (b, r) and its noise group for every action j
    rows = torch.arange(B * R, device=pose.device).repeat_interleave(J)
    res = sim.leg(
        true_pose=pose[rows],
        belief=Belief(*(x[rows] for x in bel)),
        landmarks=lms[rows],
        goal=goal.repeat_interleave(R * J, 0),
        action=acts,
        noise=GroupedNoise(rows, torch.Generator(device=pose.device).manual_seed(noise_seed), B * R),
    )
    cost = uncertainty(res.belief, s.metric) + corridor_penalty(
        res.max_line_distance, s.corridor_width, s.corridor_penalty, s.corridor_softness if smooth else None
    )
    f = cost.reshape(B, R, J).mean(1)
    return f[:, 0] if action.dim() == 2 else f


class Refinement(NamedTuple):
    """What :func:`refine_actions` returns (``B`` states, ``K = steps``).

    Attributes:
        actions: ``(B, 3)`` the best iterate of every state (inside the box).
        start_objective: ``(B,)`` ``f`` of the starting actions.
        best_objective: ``(B,)`` ``f`` of ``actions`` (``<= start_objective``).
        objectives: ``(K + 1, B)`` ``f`` of every iterate, the start first (line search: of the iterate
            kept after every step, so non-increasing).
    """

    actions: Tensor
    start_objective: Tensor
    best_objective: Tensor
    objectives: Tensor


def _box(box: ActionRanges, like: Tensor) -> tuple[Tensor, Tensor]:
    lo = like.new_tensor([box.start_scale[0], box.arrival_angle[0], box.end_scale[0]])
    hi = like.new_tensor([box.start_scale[1], box.arrival_angle[1], box.end_scale[1]])
    return lo, hi


def refine_actions(
    sim: Simulator,
    belief: Belief,
    goal: Tensor,
    start: Tensor,
    *,
    box: ActionRanges,
    settings: DecisionSettings,
    key: tuple,
) -> Refinement:
    """Projected gradient descent on ``f`` from ``start (B, 3)`` (module docstring: ``settings.method``);
    belief worlds and noise keyed by ``key``. ``goal (B, 2)``; the objective is the unsmoothed ``f`` except
    that the corridor penalty the gradient sees is the smooth one (the returned objectives use the exact
    penalty)."""
    s = settings
    lo, hi = _box(box, start)
    gen = torch.Generator().manual_seed(derive_seed(*key, "worlds"))
    with torch.no_grad():
        worlds = belief_worlds(belief, s.draws, world_size=s.world_size, generator=gen)
    noise_seed = derive_seed(*key, "noise")
    smooth = s.corridor_width is not None

    def f_exact(a: Tensor) -> Tensor:
        with torch.no_grad():
            return _objective(sim, worlds, goal, a, s, noise_seed, smooth=False)

    def grad(y: Tensor) -> Tensor:
        """``df/dy`` at ``y`` (the gradient of the smooth penalty, if any)."""
        y = y.detach().requires_grad_(True)
        f = _objective(sim, worlds, goal, lo + (hi - lo) * y, s, noise_seed, smooth=smooth)
        return torch.autograd.grad(f.sum(), y)[0]  # states are independent: the sum's gradient is each one's

    y = ((start.detach() - lo) / (hi - lo)).clamp(0.0, 1.0)
    if s.method == "linesearch":
        cur = f_exact(start.detach())
        history, moved = [cur], torch.zeros_like(cur, dtype=torch.bool)
        sizes = s.lr * 0.5 ** torch.arange(s.backtrack, dtype=y.dtype, device=y.device)
        B = y.shape[0]
        for _ in range(s.steps):
            g = grad(y)
            d = -g / g.abs().amax(1, keepdim=True).clamp_min(torch.finfo(g.dtype).tiny)
            trial = (y[:, None, :] + sizes[None, :, None] * d[:, None, :]).clamp(0.0, 1.0)  # (B, J, 3)
            ft = f_exact(lo + (hi - lo) * trial)
            best, j = ft.min(1)
            better = best < cur
            y = torch.where(better[:, None], trial[torch.arange(B, device=y.device), j], y)
            cur, moved = torch.where(better, best, cur), moved | better
            history.append(cur)
        actions = torch.where(moved[:, None], lo + (hi - lo) * y, start.detach())
        return Refinement(actions, history[0], cur, torch.stack(history))
    y = y.requires_grad_(True)
    opt = torch.optim.Adam([y], lr=s.lr)
    best_a, best_f, history = start.detach().clone(), None, []
    for k in range(s.steps + 1):
        a = lo + (hi - lo) * y
        last = k == s.steps
        with torch.set_grad_enabled(not last):
            f = _objective(sim, worlds, goal, a, s, noise_seed, smooth=smooth and not last)
        fd = f.detach() if not (smooth and not last) else f_exact(a.detach())
        history.append(fd)
        if best_f is None:
            best_f = fd.clone()
        better = fd < best_f
        best_f = torch.where(better, fd, best_f)
        best_a = torch.where(better[:, None], a.detach(), best_a)
        if last:
            break
        opt.zero_grad(set_to_none=True)
        f.sum().backward()  # states are independent: the sum's gradient is every state's own
        opt.step()
        with torch.no_grad():
            y.clamp_(0.0, 1.0)
    return Refinement(best_a, history[0], best_f, torch.stack(history))


def best_of_set(
    sim: Simulator, belief: Belief, goal: Tensor, actions: Tensor, *, settings: DecisionSettings, key: tuple
) -> tuple[Tensor, Tensor]:
    """``((B, 3) argmin actions, (B, A) f of every action)``: every action of ``actions (A, 3)`` scored in
    the same ``R`` belief worlds of each state (common random numbers across actions)."""
    s = settings
    B, A = belief.initialized.shape[0], actions.shape[0]
    gen = torch.Generator().manual_seed(derive_seed(*key, "worlds"))
    with torch.no_grad():
        worlds = belief_worlds(belief, s.draws, world_size=s.world_size, generator=gen)
        acts = actions.to(worlds[0])
        f = _objective(sim, worlds, goal, acts.expand(B, A, 3), s, derive_seed(*key, "noise"), smooth=False)
    return acts[f.argmin(1)], f


class _Decider(Policy):
    """A :class:`Policy` whose ``decide`` simulates from the belief; ``act`` (pose only) is refused."""

    def __init__(self, base: Policy, sim: Simulator, settings: DecisionSettings) -> None:
        super().__init__(base.classifiers, base.actions, base.window)
        self.base, self.sim, self.settings, self.decisions = base, sim, settings, 0

    def _key(self) -> tuple:
        self.decisions += 1
        return (self.settings.seed, type(self).__name__, self.decisions)


class RefinedPolicy(_Decider):
    """``base``'s action refined by :func:`refine_actions` at every decision.

    Attributes:
        last: the :class:`Refinement` of the latest decision (for statistics).
    """

    def __init__(self, base: Policy, sim: Simulator, settings: DecisionSettings, box: ActionRanges) -> None:
        super().__init__(base, sim, settings)
        self.box, self.last, self.history = box, None, []

    def decide(self, t: int, belief: Belief, waypoints: Tensor) -> Tensor:
        start = self.base.act(t, belief.pose, waypoints)
        with torch.enable_grad():
            r = refine_actions(
                self.sim,
                belief,
                waypoints[:, 0],
                start,
                box=self.box,
                settings=self.settings,
                key=self._key(),
            )
        self.last = r
        self.history.append(r)
        return r.actions


class OraclePolicy(_Decider):
    """The best of ``actions (A, 3)`` by :func:`best_of_set` at every decision, whatever ``base`` says
    (``base`` only gives the horizon and the waypoint window)."""

    def __init__(self, base: Policy, sim: Simulator, settings: DecisionSettings, actions: Tensor) -> None:
        super().__init__(base, sim, settings)
        self.candidates = actions

    def decide(self, t: int, belief: Belief, waypoints: Tensor) -> Tensor:
        a, _ = best_of_set(
            self.sim, belief, waypoints[:, 0], self.candidates, settings=self.settings, key=self._key()
        )
        return a
