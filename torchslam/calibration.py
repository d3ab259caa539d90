"""The pre-registered calibration of the paper-silent world (``docs/calibration.md``): design, objective,
selection rule.

Nothing here simulates: :mod:`train/calibrate.py <train.calibrate>` scores each world with the bounds of
:mod:`torchslam.bounds` and hands the numbers to :func:`objective` and :func:`select`.

**The family.** A world is today's default world with the values of :data:`PARAMETERS` replaced, each
parameter at one of its discrete levels (a value; the sensor's noise model and its range noise form one
joint parameter of six levels, ``(model, sigma_range)``). :data:`TODAY` holds today's levels,
:data:`ANCHORS` the two anchor worlds (today's and the full-range preset's).

**The design** (:func:`design`): ``n`` worlds by a Latin hypercube over the parameters: for each
parameter (in :data:`PARAMETERS` order) a random order of its ``k`` levels is repeated cyclically to
length ``n`` (``np.resize``), so that each level appears ``floor(n / k)`` or ``ceil(n / k)`` times, and
then shuffled; all permutations come from one ``numpy.random.default_rng(seed)`` in that order.

**The objective** (:func:`objective`), lower is better:

.. math::

    J(w) = \\max\\Big(\\frac{0.98 - b_a}{0.98}, \\frac{0.98 - b_{a'}}{0.98}, \\frac{0.65 - b_c}{0.65}\\Big),

with ``b_a``, ``b_a'`` the one-step features-only bounds on the pose and all-``n`` map trace win rates
over the hand controller and ``b_c`` the multi-step look-ahead bound against the iterated one-step choice.
Its standard error is that of the term attaining the max: ``sqrt(b (1 - b) / n) / target`` for that
bound's ``n`` scored (state, draw) pairs (binomial).

**The selection rule** (:func:`select`): the smallest ``J``; worlds within two standard errors of the
best are tied (``J_w - J_best <= 2 sqrt(se_w^2 + se_best^2)``, the standard error of the difference), and
among tied worlds the least change from today wins (:func:`change`: fewest parameters changed, then the
smallest sum of ``|log(new / today)|``; a change of noise model counts as one parameter at distance 1).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

#: ``name -> (levels, config keys)``; a level is the value (for ``sensor_noise``: ``(model, sigma_range)``;
#: for the spline box: the upper end of both tangent scales, the half-width of the arrival angle).
PARAMETERS: dict[str, tuple[tuple[Any, ...], str]] = {
    "max_range": ((6.0, 8.0, 10.0, 15.0, 50.0), "sensor.max_range"),
    "sensor_noise": (
        (
            ("constant", 0.1),
            ("constant", 0.3),
            ("constant", 1.0),
            ("proportional", 0.01),
            ("proportional", 0.03),
            ("proportional", 0.1),
        ),
        "sensor.noise_model, sensor.sigma_range",
    ),
    "sigma_bearing": ((0.035, 0.1, 0.3), "sensor.sigma_bearing"),
    "sigma_trans": ((0.02, 0.05, 0.1), "noise.sigma_trans"),
    "sigma_theta": ((0.1, 0.3, 0.6), "noise.sigma_theta"),
    "dt": ((0.2, 0.5, 1.0), "controller.dt"),
    "scale_max": ((1.0, 1.5, 2.5), "actions.start_scale, actions.end_scale (upper end)"),
    "arrival_half_width": ((math.pi / 4, math.pi / 2, 3 * math.pi / 4), "actions.arrival_angle"),
}

#: today's world (``conf/*/default.yaml`` before the calibration)
TODAY: dict[str, Any] = {
    "max_range": 6.0,
    "sensor_noise": ("constant", 0.1),
    "sigma_bearing": 0.035,
    "sigma_trans": 0.05,
    "sigma_theta": 0.3,
    "dt": 0.5,
    "scale_max": 1.5,
    "arrival_half_width": math.pi / 2,
}

#: the two anchors scored beside the design: today's world and the full-range preset
#: (``experiment=full_range_one_step``: every landmark in range, a noisy sensor, ``sigma_theta = 0.1``)
ANCHORS: dict[str, dict[str, Any]] = {
    "today": dict(TODAY),
    "full_range": {
        **TODAY,
        "max_range": 50.0,
        "sensor_noise": ("constant", 1.0),
        "sigma_bearing": 0.1,
        "sigma_theta": 0.1,
    },
}

SCALE_MIN = 0.05  # lower end of both tangent scales (unchanged)
TARGETS = {"a": 0.98, "a_map": 0.98, "c": 0.65}  # (a), (a'), (c) of docs/calibration.md


def _check(world: dict[str, Any]) -> None:
    if set(world) != set(PARAMETERS):
        raise ValueError(f"world: want the parameters {sorted(PARAMETERS)}, got {sorted(world)}")
    for name, value in world.items():
        levels = PARAMETERS[name][0]
        if (tuple(value) if isinstance(value, list) else value) not in levels:
            raise ValueError(f"world.{name}: {value!r} is not one of the levels {levels}")


def design(n: int = 64, seed: int = 20261215) -> list[dict[str, Any]]:
    """``n`` worlds of the balanced Latin hypercube of the module docstring.

    Example:
        >>> ws = design(6, seed=0)
        >>> sorted(w["dt"] for w in ws)
        [0.2, 0.2, 0.5, 0.5, 1.0, 1.0]
    """
    if not (isinstance(n, int) and n >= 1):
        raise ValueError(f"n: must be an integer >= 1, got {n!r}")
    rng = np.random.default_rng(seed)
    columns = {}
    for name, (levels, _) in PARAMETERS.items():
        order = rng.permutation(len(levels))
        columns[name] = rng.permutation(np.resize(order, n))
    return [{name: PARAMETERS[name][0][int(columns[name][i])] for name in PARAMETERS} for i in range(n)]


def overrides(world: dict[str, Any]) -> dict[str, Any]:
    """The config values (``key -> value``) that make today's default config into ``world``.

    Example:
        >>> overrides(TODAY)["sensor.noise_model"], overrides(TODAY)["actions.end_scale"]
        ('constant', [0.05, 1.5])
    """
    _check(world)
    model, sigma_range = world["sensor_noise"]
    h = world["arrival_half_width"]
    return {
        "sensor.max_range": world["max_range"],
        "sensor.noise_model": model,
        "sensor.sigma_range": sigma_range,
        "sensor.sigma_bearing": world["sigma_bearing"],
        "noise.sigma_trans": world["sigma_trans"],
        "noise.sigma_theta": world["sigma_theta"],
        "controller.dt": world["dt"],
        "actions.start_scale": [SCALE_MIN, world["scale_max"]],
        "actions.end_scale": [SCALE_MIN, world["scale_max"]],
        "actions.arrival_angle": [-h, h],
    }


def _same(a: Any, b: Any) -> bool:
    """Equal levels (a JSON round trip turns the tuples into lists)."""
    return (tuple(a) if isinstance(a, list) else a) == (tuple(b) if isinstance(b, list) else b)


def changed(world: dict[str, Any]) -> list[str]:
    """The parameters of ``world`` that differ from :data:`TODAY`, in :data:`PARAMETERS` order."""
    _check(world)
    return [k for k in PARAMETERS if not _same(world[k], TODAY[k])]


def change(world: dict[str, Any]) -> tuple[int, float]:
    """``(parameters changed, sum of |log(new / today)|)`` from :data:`TODAY` (module docstring).

    Example:
        >>> change(TODAY)
        (0, 0.0)
        >>> n, d = change(ANCHORS["full_range"]); n, round(d, 3)
        (4, 6.571)
    """
    names = changed(world)
    dist = 0.0
    for name in names:
        old, value = TODAY[name], world[name]
        if name == "sensor_noise":
            dist += 1.0 if value[0] != old[0] else abs(math.log(value[1] / old[1]))
        else:
            dist += abs(math.log(value / old))
    return len(names), dist


class Score(NamedTuple):
    """The objective of one world: ``J``, its standard error, and which term attains the max."""

    J: float
    se: float
    term: str
    shortfalls: dict[str, float]


def objective(bounds: dict[str, float], pairs: dict[str, int]) -> Score:
    """``J`` and its standard error (module docstring).

    Args:
        bounds: ``{"a": b_a, "a_map": b_a', "c": b_c}``, fractions.
        pairs: the same keys, the number of scored (state, draw) pairs behind each bound.

    Example:
        >>> s = objective({"a": 0.98, "a_map": 0.49, "c": 0.65}, {"a": 100, "a_map": 100, "c": 100})
        >>> round(s.J, 3), s.term, round(s.se, 4)
        (0.5, 'a_map', 0.051)
    """
    short = {k: (TARGETS[k] - bounds[k]) / TARGETS[k] for k in TARGETS}
    term = max(short, key=lambda k: short[k])
    b, n = bounds[term], pairs[term]
    se = math.sqrt(max(b * (1.0 - b), 0.0) / n) / TARGETS[term]
    return Score(short[term], se, term, short)


def select(rows: dict[str, dict[str, Any]]) -> tuple[str, list[str]]:
    """The selection rule: ``(chosen world name, names of the tied worlds)``.

    Args:
        rows: ``name -> {"J": float, "se": float, "world": dict}``.
    """
    if not rows:
        raise ValueError("rows: no world to select from")
    best = min(rows, key=lambda k: rows[k]["J"])
    Jb, sb = rows[best]["J"], rows[best]["se"]
    tied = [k for k, r in rows.items() if r["J"] - Jb <= 2.0 * math.hypot(r["se"], sb)]
    chosen = min(tied, key=lambda k: (*change(rows[k]["world"]), rows[k]["J"], k))
    return chosen, sorted(tied, key=lambda k: rows[k]["J"])


def select_level(wins: dict[int, float], pairs: int, default: int = 10) -> tuple[int, list[int]]:
    """Stage 3's rule (docs/research/2026-12-17-calibration.md): ``(chosen level, tied levels)`` by win fraction.

    Levels within two standard errors of the best (binomial, ``pairs`` scored pairs each, the standard
    error of the difference) are tied; ``default`` wins among them, else the tied level of highest fraction.

    Example:
        >>> select_level({5: 0.90, 10: 0.89, 20: 0.80}, pairs=3200)
        (10, [5, 10])
        >>> select_level({5: 0.95, 10: 0.89, 20: 0.80}, pairs=3200)
        (5, [5])
    """
    if not wins:
        raise ValueError("wins: no level to select from")
    if pairs < 1:
        raise ValueError(f"pairs: must be >= 1, got {pairs}")

    def se(p: float) -> float:
        return math.sqrt(max(p * (1.0 - p), 0.0) / pairs)

    best = max(wins, key=lambda k: (wins[k], k == default))
    tied = sorted(k for k, p in wins.items() if wins[best] - p <= 2.0 * math.hypot(se(p), se(wins[best])))
    chosen = default if default in tied else max(tied, key=lambda k: (wins[k], -abs(k - default)))
    return chosen, tied
