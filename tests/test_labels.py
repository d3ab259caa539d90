"""PSDP training labels: the paper's argmax and kernel-smoothed values (torchslam.labels)."""

import numpy as np
import pytest

from torchslam.labels import choose_bandwidth, make_labels, smoothed_values
from torchslam.policy import SVMClassifier
from torchslam.psdp import PSDPSettings, fit_classifier


def _noisy_problem(n=600, A=12, noise=2.0, seed=0):
    """States x in [0, 1]^2 whose best action index grows with x_0; one noisy draw per (state, action)."""
    rng = np.random.default_rng(seed)
    X = rng.uniform(0, 1, (n, 2))
    best = np.minimum((X[:, 0] * A).astype(int), A - 1)
    a = np.arange(A)
    true = -0.5 * (a[None, :] - best[:, None]) ** 2 / A
    return X, true, true + noise * rng.standard_normal((n, A)) / A, best


def test_argmax_labels_are_the_best_action():
    X, _, values, _ = _noisy_problem()
    y, h = make_labels(X, values, "argmax")
    assert h is None and (y == values.argmax(1)).all()


def test_a_tiny_bandwidth_gives_back_the_argmax():
    X, _, values, _ = _noisy_problem()
    y, h = make_labels(X, values, "smoothed", bandwidth=1e-4)
    assert h == 1e-4 and (y == values.argmax(1)).all()


def test_smoothing_recovers_the_true_best_action_from_noisy_values():
    X, true, values, best = _noisy_problem()
    raw = values.argmax(1)
    y, h = make_labels(X, values, "smoothed")  # leave-one-out bandwidth
    n = len(y)
    # the raw value of the chosen actions under the noise-free values: smoothing is much closer to best
    regret_raw = (true.max(1) - true[np.arange(n), raw]).mean()
    regret_smooth = (true.max(1) - true[np.arange(n), y]).mean()
    assert regret_smooth < 0.5 * regret_raw, (regret_smooth, regret_raw, h)
    assert (np.abs(y - best) <= 1).mean() > 0.9
    # the leave-one-out choice is an interior point of the grid here, and the best of its scores
    h_best, scores = choose_bandwidth(X, values)
    assert h_best == h and scores[h] == max(scores.values())
    assert min(scores) < h < max(scores)


def test_leave_one_out_excludes_the_state_itself():
    X = np.array([[0.0, 0.0], [10.0, 10.0], [10.1, 10.0]])
    values = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 0.0]])
    loo = smoothed_values(X, values, 0.05, leave_one_out=True)
    # state 1's nearest other state is state 2, whose best action is 0
    assert loo[1].argmax() == 0 and loo[2].argmax() == 1


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"mode": "best"}, "^mode: must be one of"),
        ({"mode": "smoothed", "bandwidth": -1.0}, "^bandwidth: must be >= 0"),
    ],
)
def test_bad_label_settings_name_the_field(kwargs, field):
    X, _, values, _ = _noisy_problem(n=20)
    with pytest.raises(ValueError, match=field):
        make_labels(X, values, **kwargs)


def test_settings_validate_the_label_fields():
    with pytest.raises(ValueError, match="^labels: must be one of"):
        PSDPSettings(labels="best")
    with pytest.raises(ValueError, match="^label_bandwidth: must be >= 0"):
        PSDPSettings(labels="smoothed", label_bandwidth=-0.1)


def test_fit_classifier_labels_from_the_rows_it_is_given():
    X, _, values, _ = _noisy_problem(n=300)
    clf = fit_classifier(
        lambda t: SVMClassifier(standardize=True), 1, X[:200], values[:200], labels="smoothed"
    )
    y, _ = make_labels(X[:200], values[:200], "smoothed")
    ref = SVMClassifier(standardize=True).fit(X[:200], y)
    assert (clf.predict(X[200:]) == ref.predict(X[200:])).all()


def test_top_k_labels_lie_among_the_best_mean_actions():
    X, _, values, _ = _noisy_problem()
    k = 3
    top = np.argsort(-values.mean(0), kind="stable")[:k]
    y, h = make_labels(X, values, "argmax", top_k=k)
    assert h is None and set(np.unique(y)) <= set(top.tolist())
    # each state's label is its best action among the k, not among all
    assert (values[np.arange(len(y)), y] == values[:, top].max(1)).all()
    assert (make_labels(X, values, "argmax", top_k=0)[0] == values.argmax(1)).all()
    assert (make_labels(X, values, "argmax", top_k=values.shape[1])[0] == values.argmax(1)).all()
    ys, hs = make_labels(X, values, "smoothed", top_k=k)  # composes with the smoothing
    assert hs is not None and set(np.unique(ys)) <= set(top.tolist())
    with pytest.raises(ValueError, match="top_k: must be an integer >= 0"):
        make_labels(X, values, "argmax", top_k=-1)
    with pytest.raises(ValueError, match="label_top_k: must be an integer >= 0"):
        PSDPSettings(label_top_k=1.5)


def test_top_k_in_cross_validation_comes_from_the_training_folds():
    """The k actions are the training folds' best: a held-out state's own values never choose them."""
    from torchslam.psdp import select_step

    rng = np.random.default_rng(3)
    n, A = 90, 10
    X = rng.uniform(0, 1, (n, 2))
    values = rng.normal(0, 0.01, (n, A))
    values[:, 7] += 0.5  # the best action of every state
    values[:, 2] += 0.4  # the second best on average
    values[11, 3] = 1000.0  # one state makes action 3 the best on average wherever it is a training state
    assert set(np.unique(make_labels(X, values, top_k=2)[0])) == {3, 7}
    seen = []

    class Recorder:
        kind = "recorder"

        def fit(self, X, y, values=None):
            seen.append(set(np.unique(y).tolist()))
            return self

        def predict(self, X):
            return np.full(len(X), 7)

    select_step(lambda t: Recorder(), 1, X, values, grid=[], folds=3, seed=0, fallback=False, top_k=2)
    # the two folds that train on state 11 label it 3; the fold holding it out has the top two {7, 2}, in
    # which every state's label is 7: one class, a constant classifier, the recorder not fitted
    assert seen == [{3, 7}, {3, 7}]
