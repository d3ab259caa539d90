"""A neural spline policy trained by backpropagating the simulated return through the simulator.

PSDP (:mod:`torchslam.psdp`) values a fixed set of sampled actions and classifies; here each step's
policy ``pi_t`` is a :class:`~torchslam.policy.actor.SplineActor` (features of the next ``T`` waypoints
-> the three continuous spline parameters inside the action box), and all ``T`` actors are trained
jointly by gradient ascent on the expected ``T``-leg return

.. math::

    J(\\theta) = \\mathbb{E}_{s_1 \\sim \\mu,\\ \\varepsilon}\\Big[\\sum_{k=1}^{T} r_k\\Big]
             = \\mathbb{E}\\big[u_1 - u_{T+1} - \\textstyle\\sum_k c_k\\big],

``u`` the pose-covariance trace (or determinant), ``c_k`` the smooth corridor penalty of leg ``k``
(:func:`torchslam.mdp.corridor_penalty`, off by default). One iteration:

1. sample ``batch`` start states from PSDP's proposal distribution (seeded by ``(seed, "grad", i)``);
2. draw the noise of every control step and the new waypoints from streams keyed by ``(seed, "grad-noise",
   i, leg)``: the realised standard normals are fixed for this batch (reparameterisation: the noise is an
   input, the dynamics a differentiable function of the actions), fresh at the next iteration;
3. drive the ``T`` legs with the actors in the *training simulator* (the simulator with the turn-rate
   saturation smoothed, ``smooth_saturation``); the return of every state is a differentiable function
   of the actors' parameters through the spline, the tracker, the motion model and the EKF;
4. ``loss = -mean(return)``; backpropagate, clip the global gradient norm (``grad_clip``), Adam step
   with a linear warm-up and cosine decay of the learning rate.

Every ``validate_every`` iterations the actors are scored on fixed validation states of the *training*
seed (``(seed, "grad-validation")``) in the *unmodified* simulator (clamped saturation, no gradient);
with ``keep_best`` the saved policy is the best one on that score. Truncation (``truncate = k > 0``)
detaches the pose and the belief every ``k`` legs: leg ``j``'s action then only sees the rewards up to
the end of its window (SHAC's short horizons, without its critic). What is and is not differentiable,
and why these choices: ``docs/differentiable.md``.

**The zeroth-order estimator** (``estimator="zeroth_order"``). The pathwise gradient of a ``T``-leg
return does not see its jumps (a landmark coming into range, a leg ending one control step later), and
on four legs following it *lowers* the return of the unmodified simulator (docs/differentiable.md).
Suh et al. (ICML 2022, "Do differentiable simulators give better policy gradients?") show that the
zeroth-order (randomised-smoothing) gradient is unbiased for such objectives. Iteration ``i`` trains the
actor of one leg ``k`` (cycling through ``train_legs``, as PSDP trains one step at a time with the
others fixed): the current actors drive legs ``1..k-1`` of ``batch`` states; at leg ``k`` the actor's
action ``a`` (as ``u = (a - low) / (high - low)``, box widths) is perturbed by ``pairs`` antithetic pairs
``u +- sigma eps`` (``eps ~ N(0, I)``, clipped to the box), the *unmodified* simulator drives legs
``k..T`` of every copy (legs after ``k`` by the current actors), all copies of a state on the same noise
and new waypoints (common random numbers), and

.. math::

    \\hat g_u = \\frac{1}{2 \\sigma P} \\sum_{p=1}^{P} \\big(R(u + \\sigma\\varepsilon_p)
              - R(u - \\sigma\\varepsilon_p)\\big)\\, \\varepsilon_p

(``R`` the return of legs ``k..T``; ``shaping="sign"`` replaces the difference by its sign: a rank
shaping that bounds the heavy-tailed differences; ``shaping="mixed"`` by ``sign(d) + kappa d / mean|d|``, the
sign's count of the typical state plus the difference's weight of the tail, whose pairs decide the mean). The surrogate ``-mean(g_u . u(theta))`` then carries
``g_u`` into the actor's parameters by one backward pass through the actor alone; clipping, Adam and the
schedule are the pathwise estimator's. ``truncate`` and ``smooth_saturation`` do not apply (no gradient
flows through the simulator).

**The paired term** (``paired_weight = w > 0``, with a ``reference`` policy, e.g. the PSDP policy of
the warm start ``gradient.init_policy``). The mean return is decided by a few heavy-tailed trials, the
paired win rate against the reference by the typical one; a learner that should win both is trained on
both. The reference drives the same ``batch`` states on the same noise and new waypoints (common random
numbers, no graph), and every state earns, besides its return,

.. math::

    w\\, \\sigma\\big((\\log u^{\\mathrm{ref}}_{T+1} - \\log u_{T+1}) / \\tau\\big)

of the two final uncertainties (:func:`~torchslam.gradient.estimators.paired_gain`; ``tau =
paired_temperature`` in relative terms): a smooth count of the states on which the policy ends below the
reference, ``w / 2`` on a tie. Validation scores the same sum against the reference on the validation
states (its final uncertainties computed once per launch), so ``keep_best`` keeps the actors that trade
the two best. The reference costs ``batch x T`` more legs per iteration, and ``validation_states x T``.

**The fallback** (``fallback_bearing = beta``, with a ``reference`` policy). Where the next waypoint's
robot-frame bearing exceeds ``beta`` (a U-turn), step ``t`` plays the reference's step ``t`` instead of
its actor (:class:`~torchslam.policy.gated.GatedStep`), in training (those states give the actor no
gradient; the zeroth-order estimator does not perturb them and their estimate is 0), in validation and
in the saved policy, whose step files then hold both. The reference's decisions are classifier
predictions: no legs are added. With ``residual`` each actor adds its offset
from the box centre to the reference's action (the same step, ``residual=True``): fresh actors play the
reference exactly and training learns corrections to it.

Cost: ``iterations x batch x T`` simulated legs, plus ``validation_states x T`` per validation (the
zeroth-order estimator: ``batch x (k - 1 + 2 pairs (T - k + 1))`` legs at an iteration of leg ``k``).
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import torch
from torch import Tensor

from ..mdp import (
    StartStates,
    sample_start_states,
    waypoint_features,
)
from ..noise import derive_seed
from ..policy import GatedStep, Policy, SplineActor
from ..rollout import Simulator
from ..spline import ActionRanges
from .estimators import (
    PolicyStep,
    ZerothOrder,
    episode_return,
    paired_gain,
    training_simulator,
    zeroth_order_gradient,
)
from .settings import GradientSettings

__all__ = ["GradientLearner", "TrainerState"]


class TrainerState(NamedTuple):
    """What a resumed run continues from: the iteration reached, the actors' and Adam's state, the best
    validation score and the actors that reached it (``None`` before the first validation)."""

    iteration: int
    actors: list[dict[str, Tensor]]
    optimizer: dict[str, Any]
    best_value: float
    best_actors: list[dict[str, Tensor]] | None


class GradientLearner:
    """Trains ``T`` :class:`~torchslam.policy.actor.SplineActor` s through the simulator (module docstring).

    Args:
        sim: the simulator; the policy is always scored in it, unmodified.
        settings: :class:`GradientSettings`.
        pose_cov: ``(3, 3)`` initial pose covariance of the start states.
        box: the action box (:class:`~torchslam.spline.ActionRanges`).
        dtype, device: of the simulation (the actors follow).
        reference: with ``settings.paired_weight > 0`` the policy of the paired term, with
            ``settings.fallback_bearing`` the fallback's, with ``settings.residual`` the one the actors
            add offsets to (module docstring; required then, ignored otherwise).
    """

    def __init__(
        self,
        sim: Simulator,
        settings: GradientSettings,
        *,
        pose_cov: Tensor,
        box: ActionRanges = ActionRanges(),
        dtype: torch.dtype = torch.float32,
        device: torch.device | str = "cpu",
        reference: Policy | None = None,
    ) -> None:
        if settings.paired and reference is None:
            raise ValueError(
                f"paired_weight: the paired term needs a reference policy (gradient.init_policy), got "
                f"{settings.paired_weight} without one"
            )
        if settings.keep_best_win is not None and reference is None:
            raise ValueError(
                f"keep_best_win: compares the validated iterates with a reference policy (gradient.init_policy), "
                f"got {settings.keep_best_win} without one"
            )
        if settings.residual and reference is None:
            raise ValueError(
                "residual: the actors add offsets to a reference policy's actions (gradient.init_policy), got none"
            )
        if settings.fallback_bearing is not None and reference is None:
            raise ValueError(
                f"fallback_bearing: the fallback plays a reference policy's actions (gradient.init_policy), "
                f"got {settings.fallback_bearing} without one"
            )
        if reference is not None and reference.horizon != settings.horizon:
            raise ValueError(
                f"reference: has {reference.horizon} steps, the run's horizon is {settings.horizon}"
            )
        if (settings.fallback_bearing is not None or settings.residual) and any(
            getattr(c, "continuous", False) for c in reference.classifiers
        ):
            raise ValueError(
                "reference: the fallback and the residual need a policy over an action set (a PSDP run)"
            )
        self.reference = reference if settings.needs_reference else None
        self._reference_validation: Tensor | None = None
        self.validation_win: float = math.nan  # the last validation's fraction below the reference
        self.sim, self.settings, self.pose_cov, self.box = sim, settings, pose_cov, box
        self.train_sim = training_simulator(sim, settings.smooth_saturation)
        self.dtype, self.device = dtype, torch.device(device)
        s = settings
        self.corridor_train = (s.corridor_width, s.corridor_penalty, s.corridor_softness)
        self.corridor_exact = (s.corridor_width, s.corridor_penalty, None)

    # states ---------------------------------------------------------------------------------------------
    def states(self, n: int, key: tuple) -> StartStates:
        """``n`` start states with ``T`` waypoints from the stream keyed by ``key``."""
        s = self.settings
        g = torch.Generator().manual_seed(derive_seed(*key))
        st = sample_start_states(
            n, num_waypoints=s.horizon, world=s.world, pose_cov=self.pose_cov.double(), generator=g
        )
        return st.to(device=self.device, dtype=self.dtype)

    def make_actors(self, init: Sequence[SplineActor] | None = None) -> list[SplineActor]:
        """Fresh actors, features standardised by 4096 training-seed states.

        Without ``init`` every actor's output starts at the box centre. With ``init`` (the steps of a
        trained run, e.g. a one-step run: a warm start) actor ``t`` starts as ``init[min(t, len - 1)]``
        widened to this run's features (:meth:`SplineActor.widened`): the new actors then compute the
        ``init`` policy exactly, a one-step actor iterated over the ``T`` legs, and training starts there.
        """
        s, b = self.settings, self.box
        st = self.states(4096, (s.seed, "grad-scaling"))
        X = waypoint_features(st.belief.pose, st.waypoints).double().cpu()
        std = X.std(0)
        lo = torch.tensor([b.start_scale[0], b.arrival_angle[0], b.end_scale[0]], dtype=torch.float64)
        hi = torch.tensor([b.start_scale[1], b.arrival_angle[1], b.end_scale[1]], dtype=torch.float64)
        scale = torch.where(std > 0, std, torch.ones_like(std))
        if init is not None:
            if not init or not all(isinstance(a, SplineActor) for a in init):
                raise ValueError(
                    "init: need the steps of a gradient-trained run (SplineActor), got another policy"
                )
            for a in init:
                a_lo, a_hi = a.low.double().cpu(), a.high.double().cpu()
                if not (
                    torch.allclose(a_lo, lo, rtol=1e-6) and torch.allclose(a_hi, hi, rtol=1e-6)
                ):  # float32 files
                    raise ValueError(
                        f"init: its action box {a_lo.tolist()}..{a_hi.tolist()} is not this run's "
                        f"{lo.tolist()}..{hi.tolist()}"
                    )
                if a.in_dim > X.shape[1] or a.hidden != tuple(s.hidden):
                    raise ValueError(
                        f"init: an actor with {a.in_dim} features and hidden {list(a.hidden)} cannot start one "
                        f"with {X.shape[1]} features and hidden {list(s.hidden)}"
                    )
            return [
                init[min(t, len(init) - 1)]
                .widened(X.shape[1], X.mean(0), scale, seed=derive_seed(s.seed, "actor", t + 1))
                .to(device=self.device, dtype=self.dtype)
                for t in range(s.horizon)
            ]
        return [
            SplineActor(
                X.shape[1],
                lo,
                hi,
                hidden=s.hidden,
                feature_mean=X.mean(0),
                feature_scale=scale,
                seed=derive_seed(s.seed, "actor", t + 1),
            ).to(device=self.device, dtype=self.dtype)
            for t in range(s.horizon)
        ]

    def steps(self, actors: Sequence[SplineActor]) -> list[Any]:
        """The ``T`` steps the actors play: themselves, or with ``fallback_bearing`` or ``residual`` each
        around the reference's step (:class:`~torchslam.policy.gated.GatedStep`)."""
        s = self.settings
        if s.fallback_bearing is None and not s.residual:
            return list(actors)
        assert self.reference is not None
        ref, b = self.reference, math.pi if s.fallback_bearing is None else s.fallback_bearing
        return [GatedStep(a, ref.classifiers[t], ref.actions, b, s.residual) for t, a in enumerate(actors)]

    # objective ------------------------------------------------------------------------------------------
    def objective(self, actors: Sequence[SplineActor], iteration: int) -> tuple[Tensor, dict[str, Any]]:
        """``(B,)`` training returns of iteration ``iteration`` (its states and noise), with a graph."""
        s = self.settings
        states = self.states(s.batch, (s.seed, "grad", iteration))
        noise_seed = derive_seed(s.seed, "grad-noise", iteration)
        ret, info = episode_return(
            self.train_sim,
            self.steps(actors),
            states,
            noise_seed=noise_seed,
            world=s.world,
            metric=s.metric,
            truncate=s.truncate,
            corridor=self.corridor_train,
            objective=s.objective,
            objective_power=s.objective_power,
        )
        if s.paired:
            ref = self.reference_final(self.train_sim, states, noise_seed, self.corridor_train)
            ret = ret + self._paired(info, ref)
        return ret, info

    def reference_final(
        self, sim: Simulator, states: StartStates, noise_seed: int, corridor: tuple
    ) -> Tensor:
        """``(B,)`` the reference policy's final uncertainties on ``states`` with the noise of
        ``noise_seed`` (as :func:`episode_return` draws it), without a graph."""
        assert self.reference is not None
        s = self.settings
        steps = [PolicyStep(self.reference, t) for t in range(1, s.horizon + 1)]
        with torch.no_grad():
            _, info = episode_return(
                sim, steps, states, noise_seed=noise_seed, world=s.world, metric=s.metric, corridor=corridor
            )
        return info["final"]

    def _paired(self, info: dict[str, Any], reference: Tensor) -> Tensor:
        """``(B,)`` the paired term of an :func:`episode_return` ``info`` against ``reference`` finals;
        records the fraction of states below the reference in ``info["paired_win"]``."""
        s = self.settings
        final = info["final"]
        info["paired_win"] = float((final.detach() < reference).double().mean())
        return paired_gain(final, reference, s.paired_weight, s.paired_temperature)

    def zeroth_order(self, actors: Sequence[SplineActor], iteration: int) -> tuple[int, ZerothOrder]:
        """``(leg, estimate)`` of iteration ``iteration`` with the zeroth-order estimator (its states and
        noise are those :meth:`objective` would use)."""
        s = self.settings
        k = s.zo_leg(iteration)
        zo = zeroth_order_gradient(
            self.sim,
            self.steps(actors),
            self.states(s.batch, (s.seed, "grad", iteration)),
            k,
            sigma=s.zo_sigma,
            pairs=s.zo_pairs,
            noise_seed=derive_seed(s.seed, "grad-noise", iteration),
            world=s.world,
            low=actors[k - 1].low,  # the action box, as the actor holds it
            high=actors[k - 1].high,
            shaping=s.zo_shaping,
            mix=s.zo_mix,
            metric=s.metric,
            corridor=self.corridor_exact,
        )
        return k, zo

    def validate(self, actors: Sequence[SplineActor]) -> float:
        """Mean return on the fixed validation states of the training seed, in the unmodified simulator
        with the exact corridor penalty, without a graph. With the paired term or ``keep_best_win`` the
        fraction of those states on which the actors end below the reference (its finals computed once:
        fixed states, noise and reference) is left in ``self.validation_win``."""
        s = self.settings
        states = self.states(s.validation_states, (s.seed, "grad-validation"))
        noise_seed = derive_seed(s.seed, "grad-validation-noise")
        with torch.no_grad():
            ret, info = episode_return(
                self.sim,
                self.steps(actors),
                states,
                noise_seed=noise_seed,
                world=s.world,
                metric=s.metric,
                corridor=self.corridor_exact,
                objective=s.objective,
                objective_power=s.objective_power,
            )
            if s.paired or s.keep_best_win is not None:
                if self._reference_validation is None:  # fixed states, noise and reference: once
                    self._reference_validation = self.reference_final(
                        self.sim, states, noise_seed, self.corridor_exact
                    )
                ref = self._reference_validation
                self.validation_win = float((info["final"] < ref).double().mean())
                if s.paired:
                    ret = ret + self._paired(info, ref)
        return float(ret.mean())

    # training -------------------------------------------------------------------------------------------
    def train(
        self,
        actors: list[SplineActor] | None = None,
        resume: TrainerState | None = None,
        on_iteration: Callable[[int, dict[str, float]], None] | None = None,
        on_checkpoint: Callable[[TrainerState, list[SplineActor]], None] | None = None,
        checkpoint_every: int = 25,
    ) -> tuple[Policy, TrainerState]:
        """Run the iterations left (all, or those after ``resume.iteration``).

        ``on_iteration(i, stats)`` after every iteration (``objective``, ``grad_norm`` before clipping,
        ``lr``, ``capped_legs``, ``seconds``, and ``validation`` when validated); ``on_checkpoint(state,
        saved_actors)`` every ``checkpoint_every`` iterations and at the end, ``saved_actors`` being the
        ones a policy file holds (the best validated with ``keep_best``).

        Returns:
            ``(policy, final state)``; the policy's steps are the saved actors.
        """
        s = self.settings
        actors = self.make_actors() if actors is None else actors
        trained = set(s.trained_legs)
        for t, a in enumerate(actors, start=1):  # the others stay as they start (fixed later steps)
            a.requires_grad_(t in trained)
        params = [p for t, a in enumerate(actors, start=1) if t in trained for p in a.parameters()]
        opt = torch.optim.Adam(params, lr=s.lr)
        best_value, best = -math.inf, None
        start = 0
        if resume is not None:
            for a, sd in zip(actors, resume.actors):
                a.load_state_dict({k: v.to(a.low.dtype) for k, v in sd.items()})
            if resume.optimizer["state"]:
                opt.load_state_dict(
                    {"state": resume.optimizer["state"], "param_groups": opt.state_dict()["param_groups"]}
                )
                for st in opt.state.values():  # moments in the parameters' dtype and device
                    for k, v in st.items():
                        if k != "step":
                            st[k] = v.to(device=self.device, dtype=self.dtype)
            best_value, start = resume.best_value, resume.iteration
            best = resume.best_actors

        def snapshot() -> list[dict[str, Tensor]]:
            return [{k: v.detach().clone() for k, v in a.state_dict().items()} for a in actors]

        def saved() -> list[SplineActor]:
            if not (s.keep_best and best is not None):
                return actors
            out = copy.deepcopy(actors)
            for a, sd in zip(out, best):
                a.load_state_dict({k: v.to(a.low.dtype) for k, v in sd.items()})
            return out

        def state(i: int) -> TrainerState:
            return TrainerState(i, snapshot(), opt.state_dict(), best_value, best)

        if start == 0 and s.validate_every > 0:  # the initial actors' score: what training must beat
            best_value, best = self.validate(actors), snapshot()
            if on_iteration is not None:
                on_iteration(-1, {"validation": best_value})
        for i in range(start, s.iterations):
            t0 = time.perf_counter()
            lr = s.learning_rate(i)
            for g in opt.param_groups:
                g["lr"] = lr
            extra: dict[str, float] = {}
            if s.estimator == "pathwise":
                ret, info = self.objective(actors, i)
                loss = -ret.mean()
            else:  # the surrogate whose gradient is J_theta(u)^T g_u (module docstring)
                k, zo = self.zeroth_order(actors, i)
                a = actors[k - 1]
                u = (a(zo.features) - a.low) / (a.high - a.low)
                loss = -(zo.gradient * u).sum(-1).mean()
                ret, info = zo.returns.mean((1, 2)), {"capped_legs": zo.capped_legs, "penalty": zo.penalty}
                extra = {"leg": float(k)}
            opt.zero_grad(set_to_none=True)
            loss.backward()
            norm = torch.nn.utils.clip_grad_norm_(params, s.grad_clip if s.grad_clip > 0 else math.inf)
            if not bool(torch.isfinite(norm)):
                raise FloatingPointError(f"gradient training: non-finite gradient at iteration {i}")
            opt.step()
            stats = {
                "objective": float(ret.detach().mean()),
                "grad_norm": float(norm),
                "lr": lr,
                "capped_legs": float(info["capped_legs"]),
                "penalty": float(info["penalty"].mean()),
                "seconds": time.perf_counter() - t0,
                **({"paired_win": info["paired_win"]} if "paired_win" in info else {}),
                **extra,
            }
            if s.validate_every > 0 and ((i + 1) % s.validate_every == 0 or i + 1 == s.iterations):
                v = self.validate(actors)
                stats["validation"] = v
                won = s.keep_best_win is None or self.validation_win > s.keep_best_win
                if s.keep_best_win is not None:
                    stats["validation_win"] = self.validation_win
                if v > best_value and won:
                    best_value, best = v, snapshot()
            if on_iteration is not None:
                on_iteration(i, stats)
            if on_checkpoint is not None and ((i + 1) % checkpoint_every == 0 or i + 1 == s.iterations):
                on_checkpoint(state(i + 1), self.steps(saved()))
        final = state(s.iterations)
        return Policy(self.steps(saved()), torch.zeros(0, 3, dtype=self.dtype, device=self.device)), final
