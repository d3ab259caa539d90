"""torchslam.policy.NetworkStep: the exported network policy step (no SB3 needed): the observation it
builds, box and discrete outputs, the plain-array round trip, and its refusals."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from torchslam.policy import NetworkStep, Policy

LO, HI = np.array([0.05, -2.0, 0.05]), np.array([2.5, 2.0, 2.5])


def _layers(out: int, K: int = 2, seed: int = 0):
    g = np.random.default_rng(seed)
    W = [g.normal(size=(5, 2 * K + 1)), g.normal(size=(out, 5))]
    return W, [g.normal(size=5), g.normal(size=out)]


def test_box_step_acts_as_its_equation_and_round_trips():
    W, b = _layers(3)
    step = NetworkStep(
        W, b, activation="tanh", output="box", leg=1, horizon=2, travel_scale=15.0, low=LO, high=HI
    )
    X = torch.tensor([[10.0, 0.5, 20.0, -3.0], [7.0, math.pi, 9.0, 0.1]], dtype=torch.float64)
    o = torch.cat(
        (X / torch.tensor([15.0, math.pi, 15.0, math.pi], dtype=torch.float64), torch.full((2, 1), 0.5)), 1
    )
    h = torch.tanh(o @ torch.tensor(W[0]).T + torch.tensor(b[0])) @ torch.tensor(W[1]).T + torch.tensor(b[1])
    want = torch.tensor(LO) + torch.tensor(HI - LO) * (h.clamp(-1, 1) + 1) / 2
    assert torch.allclose(step.act_torch(X), want, rtol=1e-12, atol=1e-12)
    arrays, meta = step.to_arrays()
    again = NetworkStep.from_arrays(arrays, meta)
    assert torch.equal(again.act_torch(X), step.act_torch(X)) and again.continuous
    with pytest.raises(TypeError, match="no action labels"):
        step.predict_torch(X)


def test_discrete_step_labels_index_the_policy_action_set():
    W, b = _layers(6)
    step = NetworkStep(W, b, activation="relu", output="discrete", leg=0, horizon=1, travel_scale=15.0)
    actions = torch.rand(6, 3, dtype=torch.float64)
    pol = Policy([step], actions, window=2)
    pose, wps = torch.zeros(4, 3, dtype=torch.float64), torch.rand(4, 2, 2, dtype=torch.float64) * 10
    labels = pol.labels(1, pose, wps)
    assert labels.shape == (4,) and torch.equal(pol.act(1, pose, wps), actions[labels])


@pytest.mark.parametrize(
    "kwargs,needle",
    [
        ({"activation": "gelu"}, "activation: must be one of"),
        ({"output": "grid"}, "output: must be one of"),
        ({"travel_scale": 0.0}, "travel_scale: must be finite and > 0"),
        ({"low": None}, "output: box needs 3 outputs and the box bounds"),
    ],
)
def test_bad_steps_are_refused(kwargs, needle):
    W, b = _layers(3)
    args = dict(activation="tanh", output="box", leg=0, horizon=1, travel_scale=15.0, low=LO, high=HI)
    with pytest.raises(ValueError, match=needle):
        NetworkStep(W, b, **{**args, **kwargs})
