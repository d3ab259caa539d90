"""Decisions simulated from the belief (torchslam.refine): refinement never worse than its start on its own
draws and inside the action box; belief worlds; the oracle; refinement inside an evaluation."""

from __future__ import annotations

import pytest
import torch

from torchslam import MotionModel, RangeBearingSensor
from torchslam.episodes import run_episodes
from torchslam.mdp import sample_start_states
from torchslam.policy import ConstantClassifier, Policy
from torchslam.refine import (
    DecisionSettings,
    OraclePolicy,
    RefinedPolicy,
    _objective,
    belief_worlds,
    best_of_set,
    refine_actions,
)
from torchslam.rollout import Simulator
from torchslam.spline import ActionRanges, sample_action_set
from torchslam.world import WorldSettings

F64 = torch.float64
P0 = torch.diag(torch.tensor([0.01, 0.01, 0.0025], dtype=F64))
BOX = ActionRanges()
LO = torch.tensor([BOX.start_scale[0], BOX.arrival_angle[0], BOX.end_scale[0]], dtype=F64)
HI = torch.tensor([BOX.start_scale[1], BOX.arrival_angle[1], BOX.end_scale[1]], dtype=F64)


def _states(n, seed=0):
    g = torch.Generator().manual_seed(seed)
    return sample_start_states(n, num_waypoints=1, world=WorldSettings(), pose_cov=P0, generator=g)


def _sim():
    return Simulator(MotionModel(0.05, 0.3), RangeBearingSensor(max_range=6.0))


def test_belief_worlds_sample_the_pose_from_the_belief_and_unmapped_landmarks_from_the_prior():
    st = _states(2)
    bel = st.belief._replace(initialized=torch.tensor([[True] + [False] * 9, [False] * 10]))
    g = torch.Generator().manual_seed(0)
    pose, lms, rep = belief_worlds(bel, 2000, world_size=35.0, generator=g)
    assert pose.shape == (4000, 3) and lms.shape == (4000, 10, 2) and rep.mean.shape[0] == 4000
    err = (pose[:2000] - st.belief.pose[0]).double()
    assert torch.allclose(err.T.cov(), P0, rtol=0.15, atol=4e-4)  # 2000 samples: off-diagonal se ~1e-4
    assert torch.equal(lms[:2000, 0], bel.landmarks[0, 0].expand(2000, 2))  # mapped: its estimate
    assert 15 < float(lms[:, 1:].mean()) < 20 and float(lms.min()) >= 0 and float(lms.max()) <= 35


@pytest.mark.parametrize("method", ["linesearch", "adam"])
def test_refinement_is_never_worse_than_its_start_and_stays_in_the_box(method):
    st = _states(12, seed=4)
    acts = sample_action_set(160, seed=2)[:12]
    acts[0] = LO  # starts on the box's corners and faces
    acts[1] = HI
    s = DecisionSettings(steps=4, lr=0.1, draws=2, method=method)
    r = refine_actions(_sim(), st.belief, st.waypoints[:, 0], acts, box=BOX, settings=s, key=(3,))
    assert torch.equal(r.objectives[0], r.start_objective) and r.objectives.shape == (5, 12)
    assert bool((r.best_objective <= r.start_objective).all())
    assert torch.equal(r.best_objective, r.objectives.min(0).values)
    assert bool(((r.actions >= LO) & (r.actions <= HI)).all())
    assert (r.best_objective < r.start_objective - 1e-6).float().mean() >= 0.5, "most states improve"
    # the returned objective is what the action scores on the same draws
    again = refine_actions(
        _sim(),
        st.belief,
        st.waypoints[:, 0],
        r.actions,
        box=BOX,
        settings=DecisionSettings(0, 0.1, 2),
        key=(3,),
    )
    assert torch.allclose(again.start_objective, r.best_objective, rtol=1e-10)


def test_oracle_picks_the_lowest_mean_of_the_set_on_its_draws():
    st = _states(3, seed=5)
    acts = sample_action_set(6, seed=1)
    s = DecisionSettings(draws=2)
    best, f = best_of_set(_sim(), st.belief, st.waypoints[:, 0], acts, settings=s, key=(1,))
    assert f.shape == (3, 6) and torch.equal(best, acts[f.argmin(1)])
    # each action's score equals refine's objective of that action on the same belief worlds and noise
    for a in range(6):
        r = refine_actions(
            _sim(),
            st.belief,
            st.waypoints[:, 0],
            acts[a].expand(3, 3),
            box=BOX,
            settings=DecisionSettings(0, 0.1, 2),
            key=(1,),
        )
        assert torch.allclose(r.start_objective, f[:, a], rtol=1e-9)


def test_deciders_drive_episodes():
    st = _states(4, seed=6)
    g = torch.Generator().manual_seed(1)
    extra = torch.rand(4, 1, 2, generator=g, dtype=F64) * 35
    wps = torch.cat((st.waypoints, extra), 1)
    acts = sample_action_set(8)
    base = Policy([ConstantClassifier(3)], acts)
    for pol in (
        RefinedPolicy(base, _sim(), DecisionSettings(steps=1, draws=1), BOX),
        OraclePolicy(base, _sim(), DecisionSettings(draws=1), acts),
    ):
        with torch.no_grad():
            legs = run_episodes(
                _sim(),
                pol,
                true_pose=st.true_pose,
                belief=st.belief,
                landmarks=st.landmarks,
                waypoints=wps,
                num_legs=2,
                window=1,
                noise_seed=0,
            )
        assert len(legs) == 2 and pol.decisions == 2 and bool(legs[-1].reached.all())


def test_line_search_scores_every_trial_step_in_the_same_worlds_and_noise():
    """The batched trial points of one line-search step score what each scores alone (common random
    numbers), so the step taken is the best of them; the objectives never increase."""
    st = _states(5, seed=6)
    s = DecisionSettings(steps=3, lr=0.2, draws=3)
    g = torch.Generator().manual_seed(1)
    worlds = belief_worlds(st.belief, s.draws, world_size=35.0, generator=g)
    acts = LO + (HI - LO) * torch.rand(5, 4, 3, generator=g, dtype=F64)
    goal = st.waypoints[:, 0]
    with torch.no_grad():
        batched = _objective(_sim(), worlds, goal, acts, s, 11, smooth=False)
        alone = torch.stack(
            [_objective(_sim(), worlds, goal, acts[:, j], s, 11, smooth=False) for j in range(4)], 1
        )
    assert batched.shape == (5, 4) and torch.allclose(batched, alone, rtol=1e-12, atol=1e-12)
    r = refine_actions(_sim(), st.belief, goal, acts[:, 0], box=BOX, settings=s, key=(5,))
    assert bool((r.objectives[1:] <= r.objectives[:-1]).all()) and r.objectives.shape == (4, 5)
    unmoved = r.best_objective == r.start_objective
    assert torch.equal(r.actions[unmoved], acts[:, 0][unmoved])  # not improved: the start itself


@pytest.mark.parametrize(
    "kw, needle",
    [
        ({"method": "newton"}, "method: must be 'linesearch' or 'adam'"),
        ({"backtrack": 0}, "backtrack: must be"),
    ],
)
def test_bad_refinement_settings_name_the_field(kw, needle):
    with pytest.raises(ValueError, match=needle):
        DecisionSettings(**kw)
