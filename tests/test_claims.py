"""The claims table (torchslam/claims.py): each verdict against its target on planted metrics."""

from __future__ import annotations

import numpy as np
import pytest

from torchslam import claims

KEYS = ("pose_trace", "map_trace", "map_sse", "map_trace_mapped", "map_sse_mapped", "pose_sq_error")


def metrics(win: dict[str, float], p: float = 1e-4, name: str = "rl_vs_hand", **extra) -> dict:
    """A metrics.json with the given win rates (the others 0.5), sign-test p and sides."""
    w = {k: win.get(k, 0.5) for k in KEYS}
    side = {"pose_trace": 1.0, "path_length_ratio": 1.0, "turn_per_m": 0.1}
    return {
        "comparisons": {
            name: {"win_rate": w, "sign_test_p": dict.fromkeys(KEYS, p), "tie_rate": dict.fromkeys(KEYS, 0.0)}
        },
        "rl": {**side, **extra.get("rl", {})},
        "hand": {**side, "pose_trace": 2.0, **extra.get("hand", {})},
        "waypoints": extra.get("waypoints", 1),
    }


def c3_row(sigma_theta: float, path: float, turn: float, hand_path: float = 1.0) -> dict:
    m = metrics({}, rl={"path_length_ratio": path, "turn_per_m": turn}, hand={"path_length_ratio": hand_path})
    m["config"] = {"effective": {"noise": {"sigma_theta": sigma_theta, "sigma_trans": 0.05}}}
    return m


def test_c1_and_c2_hold_only_when_every_count_meets_its_target():
    good = {
        n: metrics({"pose_trace": 0.99, "map_trace": 0.985, "map_sse": 0.5 + n / 100})
        for n in (5, 10, 20, 40)
    }
    w = claims.WorldRuns(fig3=good)
    assert claims.c1(w).holds == "yes" and claims.c2(w).holds == "yes"
    assert "10: 0.99/0.98/0.60" in claims.c2(w).text
    # 0.97 at 10 landmarks misses the 0.98 there (0.95 elsewhere would do)
    w.fig3[10] = metrics({"pose_trace": 0.97, "map_trace": 0.99, "map_sse": 0.6})
    assert claims.c2(w).holds == "no" and claims.c1(w).holds == "yes"
    # the SSE win rate must reach 0.8 somewhere and grow from the smallest count to the largest
    flat = {
        n: metrics({"pose_trace": 0.99, "map_trace": 0.99, "map_sse": 0.85 - n / 1000})
        for n in (5, 10, 20, 40)
    }
    assert claims.c2(claims.WorldRuns(fig3=flat)).holds == "no"
    # C1 needs significance at every count
    w.fig3[40] = metrics({"pose_trace": 0.99, "map_trace": 0.99}, p=0.02)
    assert claims.c1(w).holds == "no" and "largest p 0.02" in claims.c1(w).text


def test_c3_needs_monotone_trends_and_a_near_straight_low_ratio_path():
    rows = [c3_row(s, 1.0 + s / 10, 0.5 - s / 10) for s in (0.01, 0.03, 0.1, 0.3, 1.0)]
    assert claims.c3(claims.WorldRuns(c3=rows[::-1])).holds == "yes"  # any order of the runs
    rows[0] = c3_row(0.01, 1.05, 0.5)  # 5 % longer than the hand's path at the lowest ratio
    cell = claims.c3(claims.WorldRuns(c3=rows))
    assert cell.holds == "no" and "lowest ratio vs hand +5.0%" in cell.text
    swapped = [
        c3_row(s, p, 0.5 - s / 10) for s, p in zip((0.01, 0.03, 0.1, 0.3, 1.0), (1.0, 1.2, 1.1, 1.3, 1.4))
    ]
    assert claims.c3(claims.WorldRuns(c3=swapped)).holds == "yes"  # one adjacent swap: rho 0.9
    assert claims.c3(claims.WorldRuns(c3=swapped[:4])).holds == "no"  # fewer than 5 ratios


def test_c4_c5_c6_thresholds_and_missing_runs():
    w = claims.WorldRuns(
        fig5a=metrics({"pose_trace": 0.8, "map_trace": 0.95}, waypoints=6),
        fig5b=metrics({"map_trace": 0.96, "map_sse": 0.79}),
        c6=metrics({"pose_trace": 0.6, "map_trace": 0.6}, p=0.005, name="rl_vs_baseline"),
    )
    assert claims.c4(w).holds == "yes" and claims.c4(w).text.startswith("6 legs")
    assert claims.c5(w).holds == "no"
    assert claims.c6(w).holds == "yes"
    w.c6 = metrics({"pose_trace": 0.6, "map_trace": 0.6}, p=0.02, name="rl_vs_baseline")
    assert claims.c6(w).holds == "no"
    empty = claims.WorldRuns()
    for claim in claims.CLAIMS:
        assert claims.CELLS[claim](empty).text == "(not run)"
    table = claims.table({"a": w, "b": empty}, {"a": "bash scripts/claims.sh paper x"})
    lines = table.splitlines()
    assert len(lines) == 3 + len(claims.CLAIMS) and lines[2].startswith("| command |")
    assert "| **yes**: 6 legs" in lines[6] and lines[6].endswith("| (not run) |")


def test_spearman_matches_the_rank_formula():
    x = np.array([0.2, 0.6, 2.0, 6.0, 20.0])
    assert claims.spearman(x, x**2) == pytest.approx(1.0)
    assert claims.spearman(x, -x) == pytest.approx(-1.0)
    assert claims.spearman(x, np.array([1.0, 3.0, 2.0, 4.0, 5.0])) == pytest.approx(0.9)
    assert np.isnan(claims.spearman(x, np.ones(5)))
