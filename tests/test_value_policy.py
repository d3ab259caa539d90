"""Cost-sensitive PSDP: the value regressors (policy=value_mlp, policy=value_krr) on a planted value table,
their safe files, a tiny in-process training run that resumes and loads, and their config errors."""

import json

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

import torchslam
from torchslam.config import build
from torchslam.policy import SVMClassifier, ValueKernelRidge, ValueMLP
from torchslam.policy.io import load_classifier, save_step
from torchslam.policy.value import value_targets
from torchslam.psdp import cross_validate

A = 8  # actions of the planted table
TINY = ["psdp.m1=24", "psdp.num_actions=8", "horizon=2", "psdp.cv_folds=2", "example_episodes=0"]
MAKE = {
    "value_mlp": lambda seed=0: ValueMLP(A, hidden=(64,), epochs=60, seed=seed),
    "value_krr": lambda seed=0: ValueKernelRidge(A, gamma=0.5, alpha=1.0),
}


def _planted(n, seed, noise=0.3):
    """Features like the policy's ``[r_1, b_1, r_2, b_2]`` and values that depend smoothly on them: action
    ``a`` is best where the first bearing is near ``c_a``; every state adds its own large offset (the
    part of a value that no action changes) and every value its own noise (one rollout)."""
    rng = np.random.default_rng(seed)
    X = np.c_[
        rng.uniform(7, 15, n), rng.uniform(-np.pi, np.pi, n), rng.uniform(7, 15, n), rng.uniform(-3, 3, n)
    ]
    c = np.linspace(-np.pi, np.pi, A, endpoint=False) + np.pi / A
    clean = -((X[:, 1:2] - c) ** 2) + 0.1 * X[:, :1]  # (n, A)
    offset = 5.0 * rng.standard_normal((n, 1))
    return X, clean + offset + noise * rng.standard_normal((n, A)), clean


def test_value_targets_are_centred_per_state_and_keep_the_argmax():
    _, values, _ = _planted(50, 0)
    Y, sigma = value_targets(values)
    np.testing.assert_allclose(Y.mean(1), 0.0, atol=1e-12)
    assert abs(Y.std() - 1.0) < 1e-12 and sigma > 0
    assert (Y.argmax(1) == values.argmax(1)).all()
    assert value_targets(np.zeros((3, 4)))[1] == 1.0  # constant values: no division by zero


@pytest.mark.parametrize("kind", sorted(MAKE))
def test_regressor_argmax_recovers_the_best_action_on_held_out_states(kind):
    X, values, _ = _planted(600, 1)
    Xt, _, clean_t = _planted(400, 2)
    clf = MAKE[kind]().fit(X, values.argmax(1), values=values)
    pred = clf.predict(Xt)
    best = clean_t.argmax(1)
    hit = (pred == best).mean()
    regret = (clean_t.max(1) - clean_t[np.arange(len(Xt)), pred]).mean()
    # chance is 1/8 = 0.125 and a random action's regret is ~3.3; the planted table is learnable
    assert hit > 0.7, (kind, hit)
    assert regret < 0.1, (kind, regret)
    # the torch path in float32 (the rollout dtype) acts the same except at near-ties
    pred32 = clf.predict_torch(torch.as_tensor(Xt, dtype=torch.float32)).numpy()
    assert (pred32 == pred).mean() > 0.99
    # predicted values are relative to the state's mean over actions, in value units
    v = clf.predict_values(torch.as_tensor(Xt)).numpy()
    centred = clean_t - clean_t.mean(1, keepdims=True)
    assert v.shape == (400, A) and np.abs(v - centred).mean() < 0.15 * np.abs(centred).mean()


def test_kernel_ridge_subset_of_centres():
    X, values, _ = _planted(600, 1)
    Xt, _, clean_t = _planted(400, 2)
    clf = ValueKernelRidge(A, gamma=0.5, alpha=1.0, max_centers=150, seed=3).fit(X, None, values=values)
    assert clf.centers.shape == (150, 4) and clf.coef.shape == (150, A)
    assert (clf.predict(Xt) == clean_t.argmax(1)).mean() > 0.7
    again = ValueKernelRidge(A, gamma=0.5, alpha=1.0, max_centers=150, seed=3).fit(X, None, values=values)
    assert np.array_equal(again.coef, clf.coef)  # seeded centres


def test_cross_validation_reports_accuracy_and_value_and_beats_the_argmax_svm():
    """One noisy rollout per value (the paper's m2 = 1): the argmax labels are mostly noise, the regressor
    pools every action's value over neighbouring states."""
    X, values, clean = _planted(600, 4, noise=2.0)
    hand = values.mean(1)
    cv = {
        k: cross_validate(make, 1, X, values, hand, folds=3, seed=0)
        for k, make in {
            "svm": lambda t: SVMClassifier(),
            **{k: (lambda t, m=m: m()) for k, m in MAKE.items()},
        }.items()
    }
    for r in cv.values():
        assert 0 <= r["accuracy"] <= 1 and set(r) >= {"accuracy", "value_policy_mean"}
    for k in MAKE:
        # measured: svm 0.74, value_krr 1.03, value_mlp 1.18 (the best action's mean value is 1.28)
        assert cv[k]["value_policy_mean"] > cv["svm"]["value_policy_mean"] + 0.2, cv


@pytest.mark.parametrize("kind", sorted(MAKE))
def test_safe_file_round_trip_gives_identical_predictions(kind, tmp_path):
    X, values, _ = _planted(300, 5)
    clf = MAKE[kind]().fit(X, values.argmax(1), values=values)
    entry = json.loads(json.dumps(save_step(tmp_path, 1, clf)))  # the manifest entry, as JSON
    assert entry["classifier"]["kind"] == kind
    back = load_classifier(tmp_path, entry)
    assert type(back) is type(clf)
    Xt = torch.as_tensor(_planted(500, 6)[0])
    for dt in (torch.float64, torch.float32):
        assert torch.equal(back.predict_torch(Xt.to(dt)), clf.predict_torch(Xt.to(dt)))
        assert torch.equal(back.predict_values(Xt.to(dt)), clf.predict_values(Xt.to(dt)))
    with np.load(tmp_path / entry["file"], allow_pickle=False) as z:  # plain arrays only
        assert all(z[k].dtype != object for k in z.files)


@pytest.mark.parametrize("kind", ["value_mlp", "value_krr"])
def test_tiny_training_run_resumes_and_loads(kind, tmp_path, compose_config):
    from train.psdp import train

    extra = ["policy.epochs=5", "policy.hidden=[16]"] if kind == "value_mlp" else []
    cfg = compose_config("psdp", [f"policy={kind}", *TINY, *extra])
    ref = tmp_path / "ref"
    run = train(cfg, ref)
    m = run.manifest
    assert run.complete and m["policy"] == kind
    for t in ("1", "2"):
        st = m["steps"][t]
        assert st["classifier"]["kind"] in (kind, "constant")
        assert 0 <= st["cv_accuracy"] <= 1 and np.isfinite(st["cv_value_policy_mean"])
        assert st["value_best_mean"] >= st["value_policy_mean"] - 1e-12
    # interrupt after step 2 (the first trained): drop step 1, then resume
    part = tmp_path / "part"
    train(cfg, part)
    manifest = part / "policy" / "manifest.json"
    d = json.loads(manifest.read_text())
    del d["steps"]["1"]
    d["complete"] = False
    manifest.write_text(json.dumps(d))
    (part / "policy" / "step_1.npz").unlink()
    resumed = train(compose_config("psdp", [f"policy={kind}", *TINY, *extra, "resume=true"]), part)
    assert resumed.resumed and resumed.complete
    for name in ("step_1.npz", "step_2.npz"):
        assert (part / "policy" / name).read_bytes() == (ref / "policy" / name).read_bytes()
    pol = torchslam.load_policy(part)
    pose, wps = torch.zeros(5, 3), torch.rand(5, 2, 2, generator=torch.Generator().manual_seed(0)) * 10
    assert torch.equal(pol.act(1, pose, wps), torchslam.load_policy(ref).act(1, pose, wps))
    assert pol.act(2, pose, wps).shape == (5, 3)


@pytest.mark.parametrize(
    "overrides, needle",
    [
        (["policy=value_krr", "policy.gamma=0"], "policy.gamma: must be finite and > 0, got 0.0"),
        (["policy=value_krr", "policy.alpha=-1"], "policy.alpha: must be finite and > 0, got -1.0"),
        (["policy=value_krr", "policy.max_centers=0"], "policy.max_centers: must be an integer >= 1, got 0"),
        (["policy=value_mlp", "policy.epochs=0"], "policy.epochs: must be >= 1, got 0"),
    ],
)
def test_bad_value_policy_setting_is_one_line_naming_the_key(compose_config, overrides, needle):
    with pytest.raises(build.ConfigError) as e:
        build.Training(OmegaConf.to_object(compose_config("psdp", overrides)))
    msg = str(e.value)
    assert msg.startswith(needle) and "\n" not in msg, msg


def test_strong_preset_uses_the_value_learner_and_leaves_the_paper_presets_alone(compose_config):
    s = compose_config("psdp", ["experiment=strong_four_step"])
    assert s.policy.name == "value_krr" and s.horizon == 4 and s.psdp.m1 * s.psdp.m2 > 1000
    job = build.Training(OmegaConf.to_object(s))
    assert isinstance(job.make_classifier(1), ValueKernelRidge)
    for preset in ("paper_one_step", "paper_four_step"):
        p = compose_config("psdp", [f"experiment={preset}"])
        assert p.policy.name == "svm" and p.psdp.labels == "argmax" and p.psdp.m1 == 1000
