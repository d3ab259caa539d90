"""The paper's claims as one short table: a cell and a verdict per claim and world.

Reads nothing from disk: the caller (``train/figures.py figure=claims``) loads the ``metrics.json`` and
``manifest.json`` files that ``scripts/claims.sh`` writes into one directory per world and passes them in
as :class:`WorldRuns`. Every cell is one line; the verdict compares the measured numbers with the
targets below (``TARGETS``; docs/results.md, "Claims"), which make the paper's words checkable:

| claim | the paper (``../shared/PAPER.md``) | target here |
| --- | --- | --- |
| C1 | one-step policy: lower pose and map uncertainty | win rate > 0.5 with sign-test p < 0.01, pose and map trace, at every landmark count |
| C2 | pose and map better "nearly 98%", SSE "up to 80%", growing with the landmarks | pose and map >= 0.98 at 10 landmarks and >= 0.95 at the others; SSE >= 0.8 at some count and higher at the largest count than at the smallest |
| C3 | high rotation noise curves the paths, low noise keeps them near the distance-optimal path | over >= 5 noise ratios: Spearman correlation with the ratio >= 0.9 for the path-length ratio and <= -0.9 for the turn per metre; at the lowest ratio the learned path within 3 % of the hand's length |
| C4 | iterated one-step over 6 legs: pose ~80 %, map almost always | pose >= 0.8, map >= 0.95 |
| C5 | true four-step: map nearly always, SSE up to 80 % | map >= 0.95, SSE >= 0.8 |
| C6 | four-step significantly beats the iterated one-step policy | win rate > 0.5 with sign-test p < 0.01, pose and map trace |
| C7 | one-step 30-60 min, four-step ~5 h | reported (our hardware is not the paper's) |

Map numbers are the paper's definition, over all ``n`` landmarks (``map_trace``, ``map_sse``;
docs/evaluation.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

CLAIMS = ("C1", "C2", "C3", "C4", "C5", "C6", "C7")
PAPER = {
    "C1": "one-step policy: lower pose and map uncertainty than the hand controller",
    "C2": 'one-step: pose and map better "nearly 98%", SSE "up to 80%", growing with the landmarks',
    "C3": "high rotation noise: curved paths; low: near the distance-optimal path",
    "C4": "one-step iterated over 6 legs: pose ~80 %, map almost always, SSE some of the time",
    "C5": "true four-step: map nearly always, SSE up to 80 %",
    "C6": "four-step significantly outperforms the iterated one-step policy",
    "C7": "training: one-step 30-60 min, four-step ~5 h (2006 hardware)",
}
TARGETS = {
    "C1": "win > 0.5, p < 0.01 (pose, map) at every count",
    "C2": "pose, map >= 0.98 at 10, >= 0.95 at 5/20/40; SSE >= 0.8 somewhere, growing",
    "C3": "Spearman >= 0.9 (path ratio), <= -0.9 (turn/m); lowest ratio within 3 % of hand",
    "C4": "pose >= 0.8, map >= 0.95",
    "C5": "map >= 0.95, SSE >= 0.8",
    "C6": "win > 0.5, p < 0.01 (pose, map)",
    "C7": "reported",
}


@dataclass
class WorldRuns:
    """One world's claims directory, loaded (``scripts/claims.sh <world> <dir>``).

    Attributes:
        fig3: ``num_landmarks -> metrics`` of ``eval_fig3/*/metrics.json`` (C1, C2).
        fig5a, fig5b, c6: ``metrics.json`` of ``eval_fig5a`` (C4), ``eval_fig5b`` (C5), ``eval_c6`` (C6).
        c3: ``c3/eval/*/metrics.json`` (C3), any order.
        one_step, four_step: the training runs' ``policy/manifest.json`` (C7).
        Any may be missing (``None`` / empty): its cell then says so.
    """

    fig3: dict[int, dict[str, Any]] = field(default_factory=dict)
    fig5a: dict[str, Any] | None = None
    fig5b: dict[str, Any] | None = None
    c6: dict[str, Any] | None = None
    c3: list[dict[str, Any]] = field(default_factory=list)
    one_step: dict[str, Any] | None = None
    four_step: dict[str, Any] | None = None


@dataclass
class Cell:
    """One claim in one world: the numbers (one line) and the verdict (``yes``, ``no``, ``-``)."""

    text: str
    holds: str


def _cmp(m: dict[str, Any], name: str = "rl_vs_hand") -> dict[str, Any]:
    return m["comparisons"][name]


def _p(p: float) -> str:
    return f"{p:.2g}"


def spearman(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman's rank correlation (``scipy.stats.spearmanr``: average ranks for ties); NaN when one side
    is constant.

    Example:
        >>> round(spearman(np.array([1.0, 2.0, 3.0]), np.array([3.0, 5.0, 4.0])), 3)
        0.5
    """
    from scipy.stats import spearmanr  # imported here: scipy.stats is slow to import

    x, y = np.asarray(x, float), np.asarray(y, float)
    if np.ptp(x) == 0 or np.ptp(y) == 0:  # undefined (scipy would warn and return NaN)
        return float("nan")
    return float(spearmanr(x, y).statistic)


def _noise_ratio(m: dict[str, Any]) -> float:
    """``sigma_theta / sigma_trans`` of an evaluation's effective noise."""
    noise = m["config"]["effective"]["noise"]
    return noise["sigma_theta"] / noise["sigma_trans"]


def c1(w: WorldRuns) -> Cell:
    if not w.fig3:
        return Cell("(not run)", "-")
    counts = sorted(w.fig3)
    ok, parts = True, []
    for n in counts:
        c = _cmp(w.fig3[n])
        ok &= all(c["win_rate"][k] > 0.5 and c["sign_test_p"][k] < 0.01 for k in ("pose_trace", "map_trace"))
        rl, hand = w.fig3[n]["rl"], w.fig3[n]["hand"]
        parts.append(f"{rl['pose_trace']:.3g}/{hand['pose_trace']:.3g}")
    worst = max(_cmp(w.fig3[n])["sign_test_p"][k] for n in counts for k in ("pose_trace", "map_trace"))
    counts_s = ",".join(map(str, counts))
    return Cell(
        f"pose trace RL/hand at {counts_s}: {' '.join(parts)}; largest p {_p(worst)}", "yes" if ok else "no"
    )


def c2(w: WorldRuns) -> Cell:
    if not w.fig3:
        return Cell("(not run)", "-")
    counts = sorted(w.fig3)
    win = {n: _cmp(w.fig3[n])["win_rate"] for n in counts}
    line = " ".join(
        f"{n}: {win[n]['pose_trace']:.2f}/{win[n]['map_trace']:.2f}/{win[n]['map_sse']:.2f}" for n in counts
    )
    ok = all(min(win[n]["pose_trace"], win[n]["map_trace"]) >= (0.98 if n == 10 else 0.95) for n in counts)
    sse = [win[n]["map_sse"] for n in counts]
    ok &= max(sse) >= 0.8 and sse[-1] > sse[0]
    return Cell(f"win pose/map/SSE at {line}", "yes" if ok else "no")


def c3(w: WorldRuns) -> Cell:
    if not w.c3:
        return Cell("(not run)", "-")
    rows = sorted(w.c3, key=_noise_ratio)
    ratio = np.array([_noise_ratio(m) for m in rows])
    path = np.array([m["rl"]["path_length_ratio"] for m in rows])
    turn = np.array([m["rl"]["turn_per_m"] for m in rows])
    low = rows[0]["rl"]["path_length_ratio"] / rows[0]["hand"]["path_length_ratio"] - 1.0
    rp, rt = spearman(ratio, path), spearman(ratio, turn)
    ok = len(rows) >= 5 and rp >= 0.9 - 1e-9 and rt <= -0.9 + 1e-9 and abs(low) <= 0.03
    text = (
        f"ratios {ratio[0]:g}-{ratio[-1]:g}: path ratio {' '.join(f'{v:.2f}' for v in path)} (rho {rp:+.2f}); "
        f"turn/m {' '.join(f'{v:.2f}' for v in turn)} (rho {rt:+.2f}); lowest ratio vs hand {low:+.1%}"
    )
    return Cell(text, "yes" if ok else "no")


def _wins(m: dict[str, Any] | None, keys: tuple[str, ...], name: str = "rl_vs_hand") -> str:
    c = _cmp(m, name)
    return ", ".join(
        f"{k.replace('_trace', '').replace('map_sse', 'SSE')} {c['win_rate'][k]:.2f}" for k in keys
    )


def c4(w: WorldRuns) -> Cell:
    if w.fig5a is None:
        return Cell("(not run)", "-")
    c = _cmp(w.fig5a)["win_rate"]
    ok = c["pose_trace"] >= 0.8 and c["map_trace"] >= 0.95
    legs = w.fig5a["waypoints"]
    return Cell(
        f"{legs} legs, win {_wins(w.fig5a, ('pose_trace', 'map_trace', 'map_sse'))}", "yes" if ok else "no"
    )


def c5(w: WorldRuns) -> Cell:
    if w.fig5b is None:
        return Cell("(not run)", "-")
    c = _cmp(w.fig5b)["win_rate"]
    ok = c["map_trace"] >= 0.95 and c["map_sse"] >= 0.8
    return Cell(f"win {_wins(w.fig5b, ('map_trace', 'map_sse', 'pose_trace'))}", "yes" if ok else "no")


def c6(w: WorldRuns) -> Cell:
    if w.c6 is None:
        return Cell("(not run)", "-")
    c = _cmp(w.c6, "rl_vs_baseline")
    keys = ("pose_trace", "map_trace")
    ok = all(c["win_rate"][k] > 0.5 and c["sign_test_p"][k] < 0.01 for k in keys)
    text = ", ".join(
        f"{k.replace('_trace', '')} {c['win_rate'][k]:.2f} (p {_p(c['sign_test_p'][k])}, ties {c['tie_rate'][k]:.2f})"
        for k in keys
    )
    return Cell(f"four-step vs iterated one-step: {text}", "yes" if ok else "no")


def c7(w: WorldRuns) -> Cell:
    if w.one_step is None and w.four_step is None:
        return Cell("(not run)", "-")
    parts = [
        f"{name} {m['wall_seconds']:.0f} s"
        for name, m in (("one-step", w.one_step), ("four-step", w.four_step))
        if m is not None and m.get("wall_seconds") is not None
    ]
    return Cell("training " + ", ".join(parts), "-")


CELLS = {"C1": c1, "C2": c2, "C3": c3, "C4": c4, "C5": c5, "C6": c6, "C7": c7}


def table(worlds: dict[str, WorldRuns], commands: dict[str, str] | None = None) -> str:
    """The claims table (Markdown): one row per claim, the paper and the target, a cell per world.

    Args:
        worlds: column name -> that world's runs, in column order.
        commands: column name -> the command that produced its runs (a second header row).
    """
    names = list(worlds)
    out = [
        "| claim | paper | target | " + " | ".join(names) + " |",
        "| --- | --- | --- | " + " | ".join(["---"] * len(names)) + " |",
    ]
    if commands:
        out.append("| command | | | " + " | ".join(f"`{commands.get(n, '')}`" for n in names) + " |")
    for claim in CLAIMS:
        cells = [CELLS[claim](worlds[n]) for n in names]
        shown = [c.text if c.holds == "-" else f"**{c.holds}**: {c.text}" for c in cells]
        out.append(f"| {claim} | {PAPER[claim]} | {TARGETS[claim]} | " + " | ".join(shown) + " |")
    return "\n".join(out)
