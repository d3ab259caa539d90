"""The nested leave-one-log-out with an inner leave-one-log-out in each fold
(``torchslam.replay.nested.nested_inner_leave_one_log_out``; the registration:
docs/research/2026-12-25-nested-lolo-inner.md): a fold's objective never reads its held-out log, no replay
is scored on a log its fit saw, memoised replays equal fresh ones, and on logs where the fitted part
overfits the inner objective chooses otherwise than the in-sample one."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest
import torch

from tests.test_replay_nested import sim_log
from torchslam.datasets import SlamLog
from torchslam.replay import replay_batch
from torchslam.replay.nested import (
    GROUP_SETS,
    GROUPS,
    INNER_GROUPS,
    VALUE_SETS,
    Fit,
    Structure,
    _candidates,
    candidate_settings,
    load_kwargs,
    nested_inner_leave_one_log_out,
    nested_leave_one_log_out,
    nested_tables,
    replay_overrides,
)
from torchslam.replay.tuning import batch_filter

# none/additive; three execution levels in one batch (per-filter controls)
FEW = (GROUPS[0], (("full", "full-no-scale", "delay"), "invariant", ("logged",)))


class Logs:
    """Three logs. ``fit`` estimates the turn scale from the training logs' truth and marks its fit by a
    delay unique to the call (``load`` ignores delays), so every load says which training logs its
    loader arguments were fitted on."""

    def __init__(self, tampered: int | None = None) -> None:
        self.logs = [sim_log(s, t, T=80) for s, t in ((0, 1.1), (1, 1.2), (2, 1.15))]
        if tampered is not None:  # the log's truth, wrong by metres
            log = self.logs[tampered]
            self.logs[tampered] = dataclasses.replace(
                log, true_poses=log.true_poses + [3.0, -2.0, 0.5], true_landmarks=log.true_landmarks + 2.0
            )
        self.fits: list[tuple[int, ...]] = []
        self.fitted_on: dict[float, tuple[int, ...]] = {}
        self.loads: list[tuple[int, float | None]] = []

    def fit(self, train: tuple[int, ...]) -> Fit:
        self.fits.append(train)
        true_turn = sum(np.diff(np.unwrap(self.logs[i].true_poses[:, 2])).sum() for i in train)
        logged = sum(self.logs[i].controls[:, 1].sum() for i in train)
        delay = 1e-3 * len(self.fits)
        self.fitted_on[delay] = train
        odometry = {
            "odometry_delay": delay,
            "odometry_scale": [1.0, float(true_turn / logged)],
            "odometry_turn_slowdown": 0.0,
            "odometry_drift": 0.0,
        }
        return Fit(odometry=odometry, range_model={"range_offset": 0.01, "range_bearing_sq": -0.1})

    def load(self, i: int, kwargs: dict) -> SlamLog:
        self.loads.append((i, kwargs.get("odometry_delay")))
        s = kwargs.get("odometry_scale", [1.0, 1.0])
        return dataclasses.replace(self.logs[i], controls=self.logs[i].controls * np.asarray(s))


@pytest.fixture(scope="module")
def runs() -> tuple[dict, dict, Logs, Logs]:
    clean_logs, tampered_logs = Logs(), Logs(tampered=0)
    clean = nested_inner_leave_one_log_out(3, clean_logs.fit, clean_logs.load, groups=FEW)
    tampered = nested_inner_leave_one_log_out(3, tampered_logs.fit, tampered_logs.load, groups=FEW)
    return clean, tampered, clean_logs, tampered_logs


def test_per_filter_controls_are_the_separate_replays() -> None:
    log = sim_log(4, 1.1)
    other = dataclasses.replace(log, controls=log.controls * np.array([0.9, 1.2]))
    c = candidate_settings(Structure("none", "invariant", "logged", "bias", True), dict(VALUE_SETS[1]))
    ekf, kw = batch_filter([c, c])
    with torch.inference_mode():
        both = replay_batch(log, ekf, 2, controls=np.stack((log.controls, other.controls)), **kw)
        ekf1, kw1 = batch_filter([c])
        alone = [replay_batch(lg, ekf1, 1, **kw1)[0] for lg in (log, other)]
    for a, b in zip(both, alone):
        torch.testing.assert_close(a.poses, b.poses, rtol=0, atol=1e-12)
        torch.testing.assert_close(a.dead_reckoning, b.dead_reckoning, rtol=0, atol=1e-12)
    assert not torch.allclose(both[0].poses, both[1].poses)
    with pytest.raises(ValueError, match=r"^controls: expected \(2, 120, 2\)"):
        replay_batch(log, ekf, 2, controls=log.controls[None], **kw)


def test_the_inner_objective_never_reads_the_held_out_log(runs) -> None:
    clean, tampered, _, _ = runs
    a, b = clean["folds"][0], tampered["folds"][0]  # the folds holding out the tampered log
    assert a["held_out"] == b["held_out"] == 0
    assert a["objectives"] == b["objectives"] and a["choice"] == b["choice"]
    assert a["inner_scores"] == b["inner_scores"] and a["inner_folds"] == b["inner_folds"]
    assert b["held_out_metrics"]["pose_rmse_m"] > a["held_out_metrics"]["pose_rmse_m"] + 1.0
    # the folds whose inner folds score the tampered log see it (the test can fail)
    assert clean["folds"][1]["objectives"] != tampered["folds"][1]["objectives"]
    assert clean["folds"][-1]["objectives"] != tampered["folds"][-1]["objectives"]


def test_no_replay_is_scored_on_a_log_its_fit_saw(runs) -> None:
    clean, _, logs, _ = runs
    fitted = [(i, d) for i, d in logs.loads if d is not None]
    assert fitted and all(i not in logs.fitted_on[d] for i, d in fitted)
    # every training set fitted once: the inner folds' (one and two logs) and the folds' own
    want = {t for k in (1, 2, 3) for t in itertools.combinations(range(3), k)}
    assert sorted(logs.fits) == sorted(want)
    for f in clean["folds"]:
        assert [j["held_out"] for j in f["inner_folds"]] == f["train"]
        for j in f["inner_folds"]:
            assert j["train"] == [i for i in f["train"] if i != j["held_out"]]
            assert j["fit"]["odometry"]["odometry_delay"] in logs.fitted_on
            assert logs.fitted_on[j["fit"]["odometry"]["odometry_delay"]] == tuple(j["train"])
    # the three execution levels of the fitted group came from one batch per (fit, log)
    assert clean["batched_replays"] == 3 + 3 * 2 + 3  # none: per log; fitted: 6 one-log fits, 3 two-log fits


def test_memoised_replays_equal_fresh_ones(runs) -> None:
    clean, _, _, _ = runs
    logs = Logs()
    fresh = nested_inner_leave_one_log_out(3, logs.fit, logs.load, groups=FEW, memo=False)
    assert fresh["batched_replays"] > clean["batched_replays"]
    for a, b in zip(clean["folds"], fresh["folds"]):
        for k in ("objectives", "choice", "inner_scores", "held_out_metrics", "best_by_structure"):
            assert a[k] == b[k], k


def test_the_choice_follows_the_rule_and_tables(runs) -> None:
    clean, _, _, _ = runs
    cands = clean["candidates"]
    assert len(cands) == 24 + 3 * 24  # none/additive, three execution levels
    comp = np.array([Structure(**c["structure"]).complexity for c in cands])
    for f in clean["folds"]:
        obj = np.array(f["objectives"])
        tied = obj <= obj.min() + max(0.01, 0.05 * obj.min())
        assert tied[f["choice"]] and f["complexity"] == comp[tied].min()
    text = nested_tables(clean, ["a", "b", "c"])
    assert "inner held-out objective" in text and text.count("\n| a |") == 1
    assert "| full-no-scale/invariant/logged/bias/recovery |" in text


def test_the_safety_tie_break_prefers_the_lost_lock_rule(runs) -> None:
    """``tie_break="recovery"`` (docs/research/2026-12-25-replay-safety-rule.md): the same objectives, and
    each fold's choice is the rule's among the tied candidates with the lost-lock rule on; where the simpler
    choice had it off and an equal one with it on ties, the choice differs (the test can fail)."""
    clean, _, _, _ = runs
    logs = Logs()
    safe = nested_inner_leave_one_log_out(3, logs.fit, logs.load, groups=FEW, tie_break="recovery")
    assert safe["tie_break"] == "recovery" and clean["tie_break"] == "simpler"
    cands = [Structure(**c["structure"]) for c in safe["candidates"]]
    comp = np.array([s.complexity for s in cands])
    rec = np.array([s.recovery for s in cands])
    changed = 0
    for a, b in zip(clean["folds"], safe["folds"]):
        assert a["objectives"] == b["objectives"]
        obj = np.array(b["objectives"])
        tied = obj <= obj.min() + max(0.01, 0.05 * obj.min())
        assert rec[b["choice"]] == rec[tied].any()
        pool = tied & (rec == rec[tied].any())
        assert pool[b["choice"]] and comp[b["choice"]] == comp[pool].min()
        changed += a["choice"] != b["choice"]
    assert changed > 0
    with pytest.raises(ValueError, match=r"^tie_break: must be one of simpler, recovery, got 'safest'$"):
        nested_inner_leave_one_log_out(3, logs.fit, logs.load, groups=FEW, tie_break="safest")


def test_inner_and_in_sample_objectives_choose_differently() -> None:
    """A fit that memorises each training log's own turn scale (and takes their mean for another log):
    in sample the fitted execution model looks exact and wins every fold; held out from the fits it is
    worse than the logged commands, and the inner objective chooses those."""
    turns = (0.7, 1.0, 1.3)
    logs = [sim_log(s, t, T=80) for s, t in zip((0, 1, 2), turns)]

    def fit(train: tuple[int, ...]) -> Fit:
        scale = [1.0, float(np.mean([turns[i] for i in train]))]
        odometry = {
            "odometry_delay": 0.0,
            "odometry_scale": scale,
            "per_log": tuple((i, turns[i]) for i in train),
        }
        return Fit(odometry, {"range_offset": 0.0, "range_bearing_sq": 0.0})

    def load(i: int, kwargs: dict) -> SlamLog:
        own = dict(kwargs.get("per_log", ()))
        s = [1.0, own[i]] if i in own else kwargs.get("odometry_scale", [1.0, 1.0])
        return dataclasses.replace(logs[i], controls=logs[i].controls * np.asarray(s))

    groups = (("none", "invariant", ("logged",)), ("full", "invariant", ("logged",)))
    in_sample = nested_leave_one_log_out(3, fit, load, groups=groups)
    inner = nested_inner_leave_one_log_out(3, fit, load, groups=groups)
    for a, b in zip(in_sample["folds"], inner["folds"]):
        assert a["held_out"] == b["held_out"]
        assert a["structure"]["execution"] == "full" and b["structure"]["execution"] == "none"
        name = "full/invariant/logged/off/no-recovery"
        assert b["best_by_structure"][name] > a["best_by_structure"][name] + 0.1


def test_the_registered_candidates() -> None:
    """docs/research/2026-12-25-nested-lolo-inner.md: 288 candidates, every execution level."""
    cands = _candidates(INNER_GROUPS)
    assert len(cands) == 24 + 24 + 5 * 2 * 24
    assert {s.execution for _, s, _ in cands} == {
        "none", "delay", "full", "full-no-scale", "full-no-slowdown", "full-no-drift"
    }  # fmt: skip
    assert {(s.execution, s.error) for _, s, _ in cands if s.error == "additive"} == {("none", "additive")}


def test_the_additive_candidates() -> None:
    """docs/research/2026-12-25-replay-additive-fitted.md: the 288 and the additive error under every fitted
    execution level (240 more, one batch per log and fit)."""
    cands = _candidates(GROUP_SETS["inner_additive"])
    assert GROUP_SETS["inner"] == INNER_GROUPS and cands[:288] == _candidates(INNER_GROUPS)
    assert len(cands) == 288 + 5 * 2 * 24
    extra = {(s.execution, s.error, s.ranges) for _, s, _ in cands[288:]}
    assert extra == {(e, "additive", r) for e in INNER_GROUPS[2][0] for r in ("logged", "corrected")}


def test_the_parts_of_the_execution_model() -> None:
    fit = Fit(
        {
            "odometry_delay": 0.2,
            "odometry_scale": [1.04, 0.95],
            "odometry_turn_slowdown": 0.09,
            "odometry_drift": -0.04,
        },
        {"range_offset": 0.03, "range_bearing_sq": -0.4},
    )
    kw = lambda e: load_kwargs(Structure(e, "invariant", "logged", "off", False), fit)  # noqa: E731
    assert kw("full-no-scale") == {**fit.odometry, "odometry_scale": [1.0, 1.0]}
    assert kw("full-no-slowdown") == {**fit.odometry, "odometry_turn_slowdown": 0.0}
    assert kw("full-no-drift") == {**fit.odometry, "odometry_drift": 0.0}
    assert kw("delay") == {"odometry_delay": 0.2}
    assert Structure("full-no-drift", "invariant", "logged", "off", False).complexity == 4
    fold = {"structure": dataclasses.asdict(Structure("full-no-slowdown", "invariant", "logged", "off", False)),
            "values": 0, "fit": dataclasses.asdict(fit)}  # fmt: skip
    over = replay_overrides(fold)
    assert over["dataset.odometry_turn_slowdown"] == 0.0 and over["dataset.odometry_drift"] == -0.04
    assert over["dataset.odometry_scale"] == [1.04, 0.95] and over["dataset.range_offset"] == 0.0
