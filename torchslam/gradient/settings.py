"""The settings of the gradient-trained policy (:class:`GradientSettings`): every value checked, and the
schedule and cost they imply (the learning rate of an iteration, the legs it simulates). The algorithm:
:mod:`torchslam.gradient.learner`; the reasons for the defaults: ``docs/differentiable.md``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from ..mdp import (
    METRICS,
    check_corridor,
)
from ..world import WorldSettings

__all__ = ["ESTIMATORS", "OBJECTIVES", "SHAPINGS", "GradientSettings"]

ESTIMATORS = ("pathwise", "zeroth_order")
SHAPINGS = ("difference", "sign", "mixed")
OBJECTIVES = ("return", "log_ratio", "power")  # what a leg earns (estimators.leg_gain)
DEFAULT_POWER = 0.25  # p of objective="power" (docs/research/2026-12-25-gradient-power-objective.md)
DEFAULT_PAIRED_TEMPERATURE = (
    0.01  # tau of the paired term [log units]: a 1 % lower final uncertainty ~ sigma(1)
)


@dataclass(frozen=True)
class GradientSettings:
    """Everything the gradient learner needs besides the simulator (plain values)."""

    horizon: int = 1  # [-] T, legs of the return (and actors pi_1..pi_T)
    iterations: int = 30  # [-] Adam steps
    batch: int = 2048  # [-] start states per iteration
    lr: float = 0.012  # peak learning rate
    lr_final: float = 0.1  # [-] learning rate at the end, as a fraction of lr (cosine decay)
    warmup_iterations: int = 2  # [-] linear warm-up of the learning rate
    grad_clip: float = 1.0  # largest global gradient norm; 0 disables clipping
    truncate: int = 0  # [legs] backpropagation window; 0: the whole T-leg return
    smooth_saturation: bool = True  # tanh turn-rate saturation in the training pass (docs/differentiable.md)
    hidden: tuple[int, ...] = (64, 64)  # actor hidden layers
    validation_states: int = 128  # [-] fixed states of the training seed, scored in the unmodified simulator
    validate_every: int = 2  # [iterations]; 0 disables validation (and keep_best)
    keep_best: bool = True  # the saved actors are the best validated ones
    # with keep_best, an iterate is saved only if it also ends below the reference on more than this fraction
    # of the validation states (the reference's finals: one pass, counted); None: the mean alone decides
    keep_best_win: float | None = None
    metric: str = "trace"
    objective: str = "return"  # "return" (the drop in the metric), "log_ratio" (its relative drop) or "power"
    objective_power: float = DEFAULT_POWER  # [-] p in (0, 1] of "power": a leg earns (u_k^p - u_{k+1}^p) / p
    corridor_width: float | None = None  # [m] corridor around the start-goal line; None: off
    corridor_penalty: float = 100.0  # [reward units] P of leaving the corridor
    corridor_softness: float = 0.02  # [m] tau of the smooth penalty used by the gradient
    estimator: str = "pathwise"  # "pathwise" (backpropagation) or "zeroth_order" (module docstring)
    zo_sigma: float = 0.1  # [box widths] smoothing scale of the zeroth-order estimator
    zo_pairs: int = 4  # [-] antithetic perturbation pairs per state
    zo_shaping: str = "difference"  # "difference", "sign" or "mixed" of each pair's returns
    zo_mix: float = 1.0  # [-] kappa of zo_shaping="mixed": sign(d) + kappa d / mean|d|
    train_legs: tuple[int, ...] | None = None  # 1-based legs whose actors are trained; None: all
    # the paired term against a reference policy (GradientLearner's ``reference``): each state earns
    # paired_weight * sigmoid((log u_ref - log u) / paired_temperature) of its final uncertainties
    paired_weight: float = 0.0  # [reward units] lambda; 0: off
    paired_temperature: float = DEFAULT_PAIRED_TEMPERATURE  # [-] tau, in units of log uncertainty
    # the fallback (torchslam.policy.gated): where the next waypoint's bearing exceeds this, the reference
    # policy's action is played (in training, validation and the saved policy); None: off
    fallback_bearing: float | None = None  # [rad] in (0, pi]
    # the residual (torchslam.policy.gated): each actor adds its offset to the reference's action; fresh
    # actors then play the reference exactly (no distillation)
    residual: bool = False
    world: WorldSettings = WorldSettings()
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("horizon", "iterations", "batch"):
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= 1):
                raise ValueError(f"{name}: must be an integer >= 1, got {v!r}")
        for name in ("warmup_iterations", "truncate", "validate_every", "validation_states"):
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= 0):
                raise ValueError(f"{name}: must be an integer >= 0, got {v!r}")
        if not (math.isfinite(self.lr) and self.lr > 0):
            raise ValueError(f"lr: must be finite and > 0, got {self.lr}")
        if not 0.0 <= self.lr_final <= 1.0:
            raise ValueError(f"lr_final: must be in [0, 1], got {self.lr_final}")
        if not (math.isfinite(self.grad_clip) and self.grad_clip >= 0):
            raise ValueError(f"grad_clip: must be finite and >= 0, got {self.grad_clip}")
        if self.metric not in METRICS:
            raise ValueError(f"metric: must be 'trace' or 'det', got {self.metric!r}")
        check_corridor(self.corridor_width, self.corridor_penalty)
        if not (math.isfinite(self.corridor_softness) and self.corridor_softness > 0):
            raise ValueError(f"corridor_softness: must be finite and > 0, got {self.corridor_softness}")
        if self.validate_every > 0 and self.validation_states < 1:
            raise ValueError("validation_states: must be >= 1 when validate_every > 0, got 0")
        if not self.hidden or any(int(h) < 1 for h in self.hidden):
            raise ValueError(f"hidden: need at least one layer width >= 1, got {list(self.hidden)}")
        if self.objective not in OBJECTIVES:
            raise ValueError(f"objective: must be one of {list(OBJECTIVES)}, got {self.objective!r}")
        p = self.objective_power
        if isinstance(p, bool) or not isinstance(p, (int, float)) or not (math.isfinite(p) and 0 < p <= 1):
            raise ValueError(f"objective_power: must be in (0, 1], got {p!r}")
        if self.objective != "power" and p != DEFAULT_POWER:
            raise ValueError(
                f"objective_power: applies to objective=power only (the objective is {self.objective!r}), got {p!r}"
            )
        if self.estimator not in ESTIMATORS:
            raise ValueError(f"estimator: must be one of {list(ESTIMATORS)}, got {self.estimator!r}")
        if not (math.isfinite(self.zo_sigma) and 0 < self.zo_sigma <= 1):
            raise ValueError(f"zo_sigma: must be in (0, 1] box widths, got {self.zo_sigma}")
        if not (
            isinstance(self.zo_pairs, int) and not isinstance(self.zo_pairs, bool) and self.zo_pairs >= 1
        ):
            raise ValueError(f"zo_pairs: must be an integer >= 1, got {self.zo_pairs!r}")
        if self.zo_shaping not in SHAPINGS:
            raise ValueError(f"zo_shaping: must be one of {list(SHAPINGS)}, got {self.zo_shaping!r}")
        if not (math.isfinite(self.zo_mix) and self.zo_mix >= 0):
            raise ValueError(f"zo_mix: must be a finite number >= 0, got {self.zo_mix!r}")
        if self.zo_shaping != "mixed" and self.zo_mix != 1.0:
            raise ValueError(
                f"zo_mix: applies to zo_shaping=mixed only (the shaping is {self.zo_shaping!r}), got {self.zo_mix!r}"
            )
        if self.estimator == "pathwise":
            for f in dataclasses.fields(self):
                if f.name.startswith("zo_") and getattr(self, f.name) != f.default:
                    raise ValueError(
                        f"{f.name}: applies to estimator=zeroth_order only (the estimator is pathwise), "
                        f"got {getattr(self, f.name)!r}"
                    )
        if self.estimator == "zeroth_order" and self.truncate:
            raise ValueError(
                f"truncate: applies to the pathwise estimator only (no gradient flows through the "
                f"simulator with estimator=zeroth_order), got {self.truncate}"
            )
        if self.objective != "return" and self.estimator != "pathwise":
            raise ValueError(
                f"objective: {self.objective!r} applies to the pathwise estimator only (the zeroth-order "
                f"estimator scores returns: set objective to 'return' with it), got estimator {self.estimator!r}"
            )
        w, tau = self.paired_weight, self.paired_temperature
        if isinstance(w, bool) or not isinstance(w, (int, float)) or not (math.isfinite(w) and w >= 0):
            raise ValueError(f"paired_weight: must be finite and >= 0, got {w!r}")
        if isinstance(tau, bool) or not isinstance(tau, (int, float)) or not (math.isfinite(tau) and tau > 0):
            raise ValueError(f"paired_temperature: must be finite and > 0, got {tau!r}")
        if w == 0 and tau != DEFAULT_PAIRED_TEMPERATURE:
            raise ValueError(
                f"paired_temperature: applies to paired_weight > 0 only (the paired term is off), got {tau!r}"
            )
        if w > 0 and self.estimator != "pathwise":
            raise ValueError(
                f"paired_weight: applies to the pathwise estimator only, got estimator {self.estimator!r}"
            )
        b = self.fallback_bearing
        if b is not None:
            if isinstance(b, bool) or not isinstance(b, (int, float)) or not (0 < b <= math.pi):
                raise ValueError(f"fallback_bearing: must be in (0, pi] rad or null (off), got {b!r}")
        if not isinstance(self.residual, bool):
            raise ValueError(f"residual: must be true or false, got {self.residual!r}")
        kw = self.keep_best_win
        if kw is not None:
            if isinstance(kw, bool) or not isinstance(kw, (int, float)) or not (0 <= kw < 1):
                raise ValueError(f"keep_best_win: must be in [0, 1) or null (off), got {kw!r}")
            if not self.keep_best or self.validate_every == 0:
                raise ValueError(
                    f"keep_best_win: selects among validated iterates (needs keep_best and validate_every > 0), "
                    f"got {kw!r} with keep_best={self.keep_best}, validate_every={self.validate_every}"
                )
        if self.train_legs is not None:
            legs = list(self.train_legs)
            if (
                not legs
                or len(set(legs)) != len(legs)
                or not all(
                    isinstance(k, int) and not isinstance(k, bool) and 1 <= k <= self.horizon for k in legs
                )
            ):
                raise ValueError(
                    f"train_legs: must be distinct legs in 1..{self.horizon} (horizon), got {legs}"
                )

    @property
    def trained_legs(self) -> tuple[int, ...]:
        """The 1-based legs whose actors are trained, in the order the zeroth-order estimator cycles."""
        return tuple(range(1, self.horizon + 1)) if self.train_legs is None else tuple(self.train_legs)

    def zo_leg(self, i: int) -> int:
        """The (1-based) leg trained at iteration ``i`` by the zeroth-order estimator."""
        legs = self.trained_legs
        return legs[i % len(legs)]

    def learning_rate(self, i: int) -> float:
        """The learning rate of (0-based) iteration ``i``: linear warm-up, then cosine to ``lr * lr_final``."""
        if i < self.warmup_iterations:
            return self.lr * (i + 1) / self.warmup_iterations
        span = max(1, self.iterations - self.warmup_iterations - 1)
        frac = min(1.0, (i - self.warmup_iterations) / span)
        return self.lr * (self.lr_final + (1 - self.lr_final) * 0.5 * (1 + math.cos(math.pi * frac)))

    def legs_of_iteration(self, i: int) -> int:
        """Legs simulated by iteration ``i`` (its validation not counted)."""
        if self.estimator == "pathwise":
            return self.batch * self.horizon
        k = self.zo_leg(i)
        return self.batch * (k - 1 + 2 * self.zo_pairs * (self.horizon - k + 1))

    @property
    def paired(self) -> bool:
        """Whether the objective has the paired term against a reference policy."""
        return self.paired_weight > 0

    @property
    def needs_reference(self) -> bool:
        """Whether the learner needs a reference policy (the paired term, the fallback, the residual or
        ``keep_best_win``)."""
        return (
            self.paired
            or self.fallback_bearing is not None
            or self.residual
            or self.keep_best_win is not None
        )

    def simulated_legs(self, iterations: int | None = None) -> int:
        """Legs simulated by ``iterations`` (default all) iterations and their validations; with the paired
        term also the reference policy's: the batch of every iteration, and the validation states once
        (their states and noise are fixed); with ``keep_best_win`` alone the reference's validation once."""
        n = self.iterations if iterations is None else iterations
        ve = self.validate_every  # the initial actors, every ve-th iteration and the last one
        validations = 0 if ve == 0 else 1 + n // ve + int(n == self.iterations and n % ve != 0)
        if self.estimator == "pathwise":
            train = n * self.batch * self.horizon
        else:
            train = sum(self.legs_of_iteration(i) for i in range(n))
        legs = train + validations * self.validation_states * self.horizon
        if self.paired:
            legs += (
                n * self.batch * self.horizon + int(validations > 0) * self.validation_states * self.horizon
            )
        elif self.keep_best_win is not None:
            legs += int(validations > 0) * self.validation_states * self.horizon
        return legs
