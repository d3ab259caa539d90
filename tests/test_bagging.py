"""Bagged step classifiers (torchslam.policy.bagging): the vote, the resamples, the files, the config."""

import numpy as np
import pytest
import torch

from torchslam.policy import BaggedClassifier, ConstantClassifier, SVMClassifier
from torchslam.policy.bagging import plurality
from torchslam.policy.io import PolicyFileError, atomic_write_json, save_step
from torchslam.runs import MANIFEST, load_policy


def test_plurality_vote_and_its_tie_rule():
    P = torch.tensor(
        [
            [5, 1, 9, 2],
            [3, 1, 8, 4],
            [3, 2, 7, 4],
            [5, 2, 6, 9],
        ]
    )
    # column 0: 5 and 3 tie (2 votes each), member 0 voted 5 first -> 5; column 1: 1/2 tie -> 1 (member 0);
    # column 2: no agreement -> member 0's 9; column 3: 4 has two votes -> 4
    assert plurality(P).tolist() == [5, 1, 9, 4]
    assert plurality(P[1:]).tolist() == [3, 2, 8, 4]  # column 1 of members 1-3: 2 has two votes


def _problem(n=300, k=6, seed=0):
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1, 1, (n, 2))
    y = (np.floor((X[:, 0] + 1) / 2 * k).astype(int) + (rng.random(n) < 0.5) * rng.integers(0, k, n)) % k
    return X, y


def test_members_see_bootstrap_resamples_and_the_seed_fixes_them():
    X, y = _problem()
    sizes = []

    class Recorder(ConstantClassifier):
        def fit(self, X, y, values=None):
            sizes.append(len(np.unique(X[:, 0])))
            return super().fit(X, y)

    BaggedClassifier(Recorder, members=4, seed=1).fit(X, y)
    # n draws with replacement hold about 63 % of the distinct states, never all 300 here
    assert len(sizes) == 4 and all(150 < s < 240 for s in sizes)
    a = BaggedClassifier(lambda: SVMClassifier(C=2.0, gamma=1.0), members=5, seed=7).fit(X, y)
    b = BaggedClassifier(lambda: SVMClassifier(C=2.0, gamma=1.0), members=5, seed=7).fit(X, y)
    c = BaggedClassifier(lambda: SVMClassifier(C=2.0, gamma=1.0), members=5, seed=8).fit(X, y)
    Xt = np.random.default_rng(5).uniform(-1, 1, (200, 2))
    assert (a.predict(Xt) == b.predict(Xt)).all()
    assert (a.predict(Xt) != c.predict(Xt)).any()
    with pytest.raises(ValueError, match="members: must be an integer >= 1, got 0"):
        BaggedClassifier(ConstantClassifier, members=0)


def test_bagging_lowers_the_variance_of_a_memorising_rule():
    """Over independent training draws of a noisy problem, a memorising SVM's bagged predictions on fixed
    states agree more often between draws than one SVM's (Breiman 1996): the regime of PSDP's steps, whose
    SVMs memorise their labels. A smooth SVM (C = 2, gamma = 1) loses agreement instead (0.77 -> 0.71
    here): each resample holds about 63 % of the distinct states."""
    Xt = np.random.default_rng(99).uniform(-1, 1, (300, 2))

    def agreement(members):
        preds = []
        for s in range(4):
            X, y = _problem(seed=10 + s)
            make = lambda: SVMClassifier(C=100.0, gamma=100.0)  # noqa: E731
            clf = make() if members == 1 else BaggedClassifier(make, members=members, seed=s)
            preds.append(clf.fit(X, y).predict(Xt))
        return np.mean([(preds[i] == preds[j]).mean() for i in range(4) for j in range(i + 1, 4)])

    assert agreement(15) > agreement(1) + 0.02  # 0.339 against 0.309


def test_bagged_files_round_trip_and_act_as_the_fitted_ensemble(tmp_path):
    X, y = _problem()
    bag = BaggedClassifier(lambda: SVMClassifier(C=2.0, gamma=1.0, standardize=True), members=3, seed=2)
    bag.fit(X, y)
    pdir = tmp_path / "policy"
    entry = save_step(pdir, 1, bag)
    assert entry["classifier"]["kind"] == "bagged" and len(entry["classifier"]["members"]) == 3
    atomic_write_json(
        pdir / MANIFEST, {"horizon": 1, "actions": np.eye(6, 3).tolist(), "steps": {"1": entry}}
    )
    pol = load_policy(tmp_path)
    loaded = pol.classifiers[0]
    assert isinstance(loaded, BaggedClassifier)
    Xt = torch.as_tensor(np.random.default_rng(1).uniform(-1, 1, (100, 2)))
    assert torch.equal(loaded.predict_torch(Xt), torch.as_tensor(bag.predict(Xt.numpy())))
    assert torch.equal(bag.predict_torch(Xt), loaded.predict_torch(Xt))
    # a member of an unknown kind is refused by name
    entry["classifier"]["members"][1]["kind"] = "forest"
    atomic_write_json(
        pdir / MANIFEST, {"horizon": 1, "actions": np.eye(6, 3).tolist(), "steps": {"1": entry}}
    )
    with pytest.raises(PolicyFileError, match="not a valid bagged policy file .*member 1: unknown"):
        load_policy(tmp_path)


def test_psdp_bagging_key_builds_ensembles_and_refuses_bad_values(compose_config):
    from omegaconf import OmegaConf

    from torchslam.config import build

    def factory(*over):
        return build.classifier_factory(OmegaConf.to_object(compose_config("psdp", list(over))), 160)

    make = factory("psdp.bagging=3")
    clf = make(2, C=8.0)
    assert isinstance(clf, BaggedClassifier) and clf.members == 3
    assert clf.make().C == 8.0 and clf.make().standardize is True
    assert make(1).seed != make(2).seed  # resamples seeded per step
    with pytest.raises(build.ConfigError, match=r"^psdp\.bagging: must be an integer >= 0 .*got -2$"):
        factory("psdp.bagging=-2")
    assert isinstance(factory()(1), SVMClassifier)  # 0: one classifier, today's
