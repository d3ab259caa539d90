"""The nested leave-one-log-out (``torchslam.replay.nested``): structure and values are chosen inside each
fold on its training logs only; a tampered held-out log changes that fold's held-out score and nothing it
chose (the registration: docs/research/2026-12-21-nested-lolo.md)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from tests.simlog import record_log
from torchslam import MotionModel, RangeBearingSensor
from torchslam.datasets import SlamLog
from torchslam.replay.nested import (
    GROUPS,
    VALUE_SETS,
    Fit,
    Structure,
    candidate_settings,
    choose,
    load_kwargs,
    nested_leave_one_log_out,
    nested_tables,
)

F64 = torch.float64
FEW = (
    GROUPS[0],
    GROUPS[2],
)  # none/additive and full/invariant (logged and corrected ranges): two replays per log


def sim_log(seed: int, turn: float, T: int = 120) -> SlamLog:
    """A short loop; the robot turns ``turn`` times what its odometry logs."""
    g = torch.Generator().manual_seed(seed)
    motion = MotionModel(sigma_trans=0.05, sigma_theta=0.05, floor_trans=0.002, floor_theta=0.002)
    sensor = RangeBearingSensor(sigma_range=0.05, sigma_bearing=0.01, max_range=4.0)
    landmarks = (torch.rand(1, 8, 2, generator=g, dtype=F64) - 0.5) * 8.0
    executed = torch.stack((torch.full((T,), 0.1, dtype=F64), torch.full((T,), 0.03, dtype=F64)), -1)
    pose = torch.tensor([[0.0, -2.0, 0.0]], dtype=F64)
    log = record_log(
        motion, sensor, landmarks, executed, pose, g, dt=0.1, initial_cov=1e-6, landmark_ids=np.arange(8)
    )
    return dataclasses.replace(log, controls=executed.numpy() / np.array([1.0, turn]))


class Logs:
    """Three logs; ``fit`` estimates the turn scale from the training logs' truth (so a leak of the
    held-out truth into a fit would show), ``load`` applies it; both record what they were asked."""

    def __init__(self, tampered: int | None = None) -> None:
        self.logs = [sim_log(s, t) for s, t in ((0, 1.1), (1, 1.2), (2, 1.15))]
        if tampered is not None:  # the held-out log's truth, wrong by metres
            log = self.logs[tampered]
            self.logs[tampered] = dataclasses.replace(
                log, true_poses=log.true_poses + [3.0, -2.0, 0.5], true_landmarks=log.true_landmarks + 2.0
            )
        self.fits: list[tuple[int, ...]] = []

    def fit(self, train: tuple[int, ...]) -> Fit:
        self.fits.append(train)
        true_turn = sum(np.diff(np.unwrap(self.logs[i].true_poses[:, 2])).sum() for i in train)
        logged = sum(self.logs[i].controls[:, 1].sum() for i in train)
        odometry = {"odometry_delay": 0.0, "odometry_scale": [1.0, float(true_turn / logged)]}
        return Fit(odometry=odometry, range_model={"range_offset": 0.01, "range_bearing_sq": -0.1})

    def load(self, i: int, kwargs: dict) -> SlamLog:
        s = kwargs.get("odometry_scale", [1.0, 1.0])
        return dataclasses.replace(self.logs[i], controls=self.logs[i].controls * np.asarray(s))


@pytest.fixture(scope="module")
def clean_and_tampered() -> tuple[dict, dict, Logs]:
    clean = nested_leave_one_log_out(3, Logs().fit, Logs().load, groups=FEW)
    tampered_logs = Logs(tampered=0)
    tampered = nested_leave_one_log_out(3, tampered_logs.fit, tampered_logs.load, groups=FEW)
    return clean, tampered, tampered_logs


def test_a_fold_never_sees_its_held_out_logs_truth(clean_and_tampered) -> None:
    clean, tampered, logs = clean_and_tampered
    assert logs.fits == [(0, 1, 2), (1, 2), (0, 2), (0, 1)]  # fits only on the training logs
    a, b = clean["folds"][0], tampered["folds"][0]  # the fold holding out the tampered log
    assert a["held_out"] == b["held_out"] == 0
    assert a["fit"] == b["fit"] and a["choice"] == b["choice"] and a["objectives"] == b["objectives"]
    assert a["train_scores"] == b["train_scores"]
    # ... while its held-out score reads the tampered truth
    assert b["held_out_metrics"]["pose_rmse_m"] > a["held_out_metrics"]["pose_rmse_m"] + 1.0
    # the folds that train on the tampered log see it (the test can fail)
    assert clean["folds"][1]["objectives"] != tampered["folds"][1]["objectives"]


def test_the_fold_chooses_structure_on_its_training_logs(clean_and_tampered) -> None:
    clean, _, _ = clean_and_tampered
    for f in clean["folds"]:
        cands = clean["candidates"]
        assert (
            len(f["objectives"]) == len(cands) == 3 * 3 * 2 * 4
        )  # (group, ranges) x states x recovery x values
        obj = np.array(f["objectives"])
        comp = np.array([Structure(**c["structure"]).complexity for c in cands])
        tied = obj <= obj.min() + max(0.01, 0.05 * obj.min())
        assert tied[f["choice"]] and f["complexity"] == comp[tied].min()
        assert f["train_objective"] == obj[f["choice"]]
        assert f["complexity"] == Structure(**f["structure"]).complexity
    text = nested_tables(clean, ["a", "b", "c"])
    assert text.count("\n| a |") == 1 and "The fold of all logs chooses" in text


def test_choose_prefers_the_simpler_structure_within_noise() -> None:
    obj = np.array([0.300, 0.296, 0.250, np.inf])
    comp = np.array([0, 3, 7, 0])
    assert choose(obj, obj, comp) == 2  # 0.300 is more than 5 % above 0.250
    obj[2] = 0.290
    assert choose(obj, obj, comp) == 0  # every one within 0.0145 m of 0.290: the simplest
    assert choose(np.array([np.inf, np.inf]), np.array([1.0, 0.5]), np.array([0, 1])) == 1


def test_structure_and_candidate_settings() -> None:
    s = Structure("delay", "invariant", "corrected", "bias+turn", True)
    assert s.complexity == 1 + 1 + 1 + 2 + 1
    fit = Fit({"odometry_delay": 0.2, "odometry_scale": [1.04, 0.95]}, {"range_offset": 0.03})
    assert load_kwargs(s, fit) == {"odometry_delay": 0.2}
    assert load_kwargs(dataclasses.replace(s, execution="none", ranges="logged"), fit) == {}
    c = candidate_settings(s, {"gate_prob": 0.999}, fit)
    assert c["heading_bias"] and c["heading_bias.turn_scale_std"] > 0 and c["recovery"]
    assert c["range_offset"] == 0.03
    with pytest.raises(ValueError, match="fit"):
        candidate_settings(s, {"gate_prob": 0.999})
    with pytest.raises(ValueError, match="execution"):
        Structure("most", "invariant", "logged", "off", False)


def test_range_correction_per_filter_is_the_loaders() -> None:
    """A filter that divides out the range distortion computes what the replay of the corrected log does."""
    from torchslam.datasets.mrclam import corrected_ranges
    from torchslam.replay import replay_batch, replay_metrics
    from torchslam.replay.tuning import batch_filter

    log = sim_log(3, 1.0)
    a, b = 0.03, -0.45
    fixed = dataclasses.replace(
        log, meas_range=corrected_ranges(log.meas_range, log.meas_bearing, offset=a, bearing_sq=b)
    )
    base = candidate_settings(Structure("none", "additive", "logged", "off", False), dict(VALUE_SETS[0]))
    ekf, kw = batch_filter([base, {**base, "range_offset": a, "range_bearing_sq": b}])
    with torch.inference_mode():
        plain, corr = replay_batch(log, ekf, 2, **kw)
        ekf1, kw1 = batch_filter([base])
        ref = replay_batch(fixed, ekf1, 1, **kw1)[0]
        raw = replay_batch(log, ekf1, 1, **kw1)[0]
    torch.testing.assert_close(corr.poses, ref.poses, rtol=0, atol=1e-9)
    torch.testing.assert_close(plain.poses, raw.poses, rtol=0, atol=1e-9)
    assert replay_metrics(log, corr)["pose_rmse_m"] != replay_metrics(log, plain)["pose_rmse_m"]
