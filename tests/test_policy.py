import json
import os
import stat

import numpy as np
import pytest
import torch

from torchslam.policy import ConstantClassifier, MLPClassifier, Policy, SVMClassifier
from torchslam.policy.io import PolicyFileError, atomic_write_json, save_step
from torchslam.runs import MANIFEST, load_policy


def _data(n=600, k=12, seed=0):
    rng = np.random.default_rng(seed)
    X = np.c_[
        rng.uniform(7, 15, n), rng.uniform(-np.pi, np.pi, n), rng.uniform(7, 15, n), rng.uniform(-3, 3, n)
    ]
    # a structured but noisy labelling with k classes
    y = (
        np.floor((X[:, 1] + np.pi) / (2 * np.pi) * k).astype(int)
        + (rng.random(n) < 0.3) * rng.integers(0, k, n)
    ) % k
    return X, y


@pytest.mark.parametrize("standardize", [False, True])
@pytest.mark.parametrize("k", [2, 3, 12])
def test_torch_svm_labels_equal_sklearn(k, standardize):
    X, y = _data(k=k, seed=k)
    clf = SVMClassifier(C=5.0, gamma=0.2, standardize=standardize).fit(X, y)
    rng = np.random.default_rng(100 + k)
    Xt = np.c_[
        rng.uniform(0, 25, 4000), rng.uniform(-4, 4, 4000), rng.uniform(0, 25, 4000), rng.uniform(-4, 4, 4000)
    ]
    ref = clf._svc.predict((Xt - clf.mean) / clf.scale)
    got64 = clf.predict_torch(torch.as_tensor(Xt)).numpy()
    assert (got64 == ref).all()
    # the decision values agree with libsvm's one-vs-one decision function
    dec = clf._svc.decision_function((Xt - clf.mean) / clf.scale) if k == 2 else None
    if dec is not None:
        np.testing.assert_allclose(
            -clf.decision_function_torch(torch.as_tensor(Xt))[:, 0].numpy(), dec, rtol=1e-8, atol=1e-10
        )
    # the few-row path (a single policy decision: one scatter-add) gives the same labels, row by row
    one = torch.cat([clf.predict_torch(torch.as_tensor(Xt[i : i + 1])) for i in range(200)]).numpy()
    assert (one == ref[:200]).all()
    few = clf.predict_torch(torch.as_tensor(Xt[:500]), chunk=clf.small_batch).numpy()
    assert (few == ref[:500]).all()
    # float32 inference (the rollout dtype) agrees except at numerical ties
    got32 = clf.predict_torch(torch.as_tensor(Xt, dtype=torch.float32)).numpy()
    assert (got32 == ref).mean() > 0.995


def test_svm_arrays_round_trip_and_chunking():
    X, y = _data()
    clf = SVMClassifier().fit(X, y)
    arrays, meta = clf.to_arrays()
    back = SVMClassifier.from_arrays(arrays, json.loads(json.dumps(meta)))
    Xt = torch.as_tensor(X)
    assert torch.equal(back.predict_torch(Xt, chunk=97), clf.predict_torch(Xt))


def test_mlp_fits_round_trips_and_soft_labels():
    X, y = _data(k=4, seed=3)
    clf = MLPClassifier(4, hidden=(32,), epochs=40, seed=1).fit(X, y)
    acc = (clf.predict(X) == y).mean()
    assert acc > 0.6, acc
    arrays, meta = clf.to_arrays()
    back = MLPClassifier.from_arrays(arrays, meta)
    assert (back.predict(X) == clf.predict(X)).all()
    # deterministic for a seed
    again = MLPClassifier(4, hidden=(32,), epochs=40, seed=1).fit(X, y)
    assert (again.predict(X) == clf.predict(X)).all()
    values = -np.abs(np.arange(4)[None, :] - y[:, None]).astype(float)
    soft = MLPClassifier(4, hidden=(32,), epochs=40, seed=1, soft_labels=True).fit(X, y, values=values)
    assert (soft.predict(X) == y).mean() > 0.6


def test_constant_classifier():
    c = ConstantClassifier().fit(np.zeros((5, 2)), np.array([3, 3, 1, 3, 2]))
    assert (c.predict(np.zeros((4, 2))) == 3).all()
    assert (c.predict_torch(torch.zeros(4, 2)) == 3).all()


def _write_run(tmp_path, clfs):
    pdir = tmp_path / "policy"
    steps = {str(t + 1): save_step(pdir, t + 1, c) for t, c in enumerate(clfs)}
    actions = np.random.default_rng(0).uniform(size=(12, 3)).tolist()
    atomic_write_json(pdir / MANIFEST, {"horizon": len(clfs), "actions": actions, "steps": steps})
    return pdir


def test_policy_files_load_and_act(tmp_path):
    X, y = _data()
    clfs = [SVMClassifier().fit(X, y), ConstantClassifier(4)]
    _write_run(tmp_path, clfs)
    pol = load_policy(tmp_path)
    assert pol.horizon == 2
    pose = torch.zeros(7, 3)
    wps = torch.rand(7, 2, 2) * 10 + 5
    a = pol.act(1, pose, wps)
    assert a.shape == (7, 3)
    assert torch.equal(pol.act(2, pose, wps), pol.actions[torch.full((7,), 4)])


def test_tampered_truncated_and_missing_files_are_refused(tmp_path):
    X, y = _data()
    pdir = _write_run(tmp_path, [SVMClassifier().fit(X, y)])
    f = pdir / "step_1.npz"
    data = f.read_bytes()
    f.write_bytes(data[: len(data) // 2])
    with pytest.raises(PolicyFileError, match="checksum"):
        load_policy(tmp_path)
    flipped = bytearray(data)
    flipped[len(flipped) // 3] ^= 0xFF
    f.write_bytes(bytes(flipped))
    with pytest.raises(PolicyFileError, match="checksum"):
        load_policy(tmp_path)
    f.unlink()
    with pytest.raises(PolicyFileError, match="missing"):
        load_policy(tmp_path)
    with pytest.raises(PolicyFileError, match="manifest"):
        load_policy(tmp_path / "nowhere")
    (pdir / MANIFEST).write_text("{ not json")
    with pytest.raises(PolicyFileError, match="JSON"):
        load_policy(tmp_path)


def test_pickled_arrays_are_never_loaded(tmp_path):
    """A file whose checksum matches but which holds an object array is refused by np.load."""
    import hashlib
    import io

    pdir = tmp_path / "policy"
    pdir.mkdir()
    buf = io.BytesIO()
    np.savez(buf, label=np.array([object()], dtype=object))
    data = buf.getvalue()
    (pdir / "step_1.npz").write_bytes(data)
    entry = {
        "file": "step_1.npz",
        "sha256": hashlib.sha256(data).hexdigest(),
        "classifier": {"kind": "constant", "label": 0},
    }
    atomic_write_json(pdir / MANIFEST, {"horizon": 1, "actions": [[1, 0, 1]], "steps": {"1": entry}})
    with pytest.raises(PolicyFileError, match="npz"):
        load_policy(tmp_path)


# k = 40: many pairs per block of rows (svm_predict.cpp, predict_block); 3000 rows: a partial last block
@pytest.mark.parametrize("k", [2, 3, 12, 40])
def test_compiled_svm_inference_equals_sklearn(k):
    from torchslam import csrc

    if csrc.svm_extension() is None:
        pytest.skip(f"compiled SVM inference could not be built: {csrc.svm_extension_error()}")
    X, y = _data(k=k, seed=k)
    clf = SVMClassifier(C=5.0, gamma=0.2, standardize=k == 3).fit(X, y)
    rng = np.random.default_rng(200 + k)
    Xt = np.c_[
        rng.uniform(0, 25, 3000), rng.uniform(-4, 4, 3000), rng.uniform(0, 25, 3000), rng.uniform(-4, 4, 3000)
    ]
    ref = clf._svc.predict((Xt - clf.mean) / clf.scale)
    fast = clf.predict_torch(torch.as_tensor(Xt), backend="auto").numpy()
    assert (fast == ref).all()
    assert (clf.predict_torch(torch.as_tensor(Xt), backend="torch").numpy() == ref).all()
    # float32 features: the kernel computes in float64, so it agrees with sklearn except at ties
    fast32 = clf.predict_torch(torch.as_tensor(Xt, dtype=torch.float32)).numpy()
    assert (fast32 == ref).mean() > 0.995
    assert clf.predict_torch(torch.zeros(0, 4, dtype=torch.float64)).shape == (0,)


def test_svm_backend_is_validated_and_env_var_forces_torch(monkeypatch):
    from torchslam import csrc

    X, y = _data(k=3, seed=1)
    clf = SVMClassifier().fit(X, y)
    with pytest.raises(ValueError, match="^backend: must be"):
        clf.predict_torch(torch.as_tensor(X), backend="gpu")
    monkeypatch.setenv("TORCHSLAM_NO_EXT", "1")
    monkeypatch.setattr(csrc, "svm_extension", lambda: pytest.fail("extension used despite TORCHSLAM_NO_EXT"))
    got = clf.predict_torch(torch.as_tensor(X))
    assert (got.numpy() == clf.predict(X)).all()


@pytest.mark.parametrize(
    "t, pose_shape, wps_shape, needle",
    [
        (0, (3, 3), (3, 2, 2), r"^t: must be an integer step in 1\.\.2 \(this policy has 2 steps\), got 0$"),
        (-1, (3, 3), (3, 2, 2), r"^t: must be an integer step in 1\.\.2"),
        (3, (3, 3), (3, 2, 2), r"^t: .* got 3$"),
        (1.0, (3, 3), (3, 2, 2), r"^t: .* got 1\.0$"),
        (1, (3, 2), (3, 2, 2), r"^pose: want \(B, 3\) estimated poses, got \(3, 2\)$"),
        (1, (3, 3), (3, 1, 2), r"^waypoints: want \(B, K, 2\) = \(3, 2, 2\).*got \(3, 1, 2\)$"),
        (1, (3, 3), (4, 2, 2), r"^waypoints: want .*got \(4, 2, 2\)$"),
    ],
)
def test_policy_act_validates_the_step_and_the_shapes(t, pose_shape, wps_shape, needle):
    pol = Policy(
        [ConstantClassifier(0), ConstantClassifier(1)], torch.tensor([[1.0, 0.0, 1.0], [0.5, 0.25, 0.5]])
    )
    with pytest.raises(ValueError, match=needle):
        pol.act(t, torch.zeros(pose_shape), torch.ones(wps_shape))
    assert pol.act(2, torch.zeros(3, 3), torch.ones(3, 2, 2)).tolist() == [[0.5, 0.25, 0.5]] * 3


def test_svm_fit_on_many_distinct_labels_is_quiet():
    # as in PSDP: more distinct action labels than half the states (scikit-learn warns it looks like regression)
    rng = np.random.default_rng(0)
    X, y = rng.normal(size=(40, 2)), np.arange(40) % 30  # > 20 samples, 30 classes: scikit-learn warns
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        clf = SVMClassifier().fit(X, y)
    assert set(clf.predict(X)) <= set(y)


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_atomic_writes_honour_the_umask(tmp_path, umask):
    """Step files, manifests and metrics get an ordinary file's mode (0o666 less the umask), as the plots
    beside them do, so colleagues on a shared filesystem can read a run; no temporary file is left."""
    old = os.umask(umask)
    try:
        atomic_write_json(tmp_path / "a.json", {"x": 1})
        save_step(tmp_path / "policy", 1, ConstantClassifier(2))
        (tmp_path / "plain.txt").write_text("x")  # what open() gives under this umask
    finally:
        os.umask(old)
    want = 0o666 & ~umask
    for f in (tmp_path / "a.json", tmp_path / "policy" / "step_1.npz", tmp_path / "plain.txt"):
        assert stat.S_IMODE(f.stat().st_mode) == want, f
    assert not list(tmp_path.rglob("*.tmp"))


def test_regret_weighted_svm_follows_the_states_where_the_choice_matters():
    """60 states prefer action 1 by a hair, 40 prefer action 0 by a lot, all in one region: the paper's
    unweighted SVM votes with the majority (1), the regret-weighted one with the value (0)."""
    from torchslam.policy.svm import regret_weights

    rng = np.random.default_rng(0)
    X = rng.normal(0, 0.05, (100, 2))
    values = np.zeros((100, 3))
    values[:60, 1], values[:60, 2] = 0.01, -0.01  # small regret
    values[60:, 0], values[60:, 2] = 1.0, -1.0  # large regret
    y = values.argmax(1)
    assert regret_weights(values).mean() == pytest.approx(1.0)
    Xt = rng.normal(0, 0.05, (50, 2))
    plain = SVMClassifier(C=1.0, gamma=0.5).fit(X, y, values=values)
    weighted = SVMClassifier(C=1.0, gamma=0.5, weights="regret").fit(X, y, values=values)
    assert (plain.predict(Xt) == 1).all() and (weighted.predict(Xt) == 0).all()
    arrays, meta = weighted.to_arrays()
    assert meta["weights"] == "regret" and "weights" not in plain.to_arrays()[1]  # old files unchanged
    assert (SVMClassifier.from_arrays(arrays, meta).predict_torch(torch.as_tensor(Xt)).numpy() == 0).all()
    with pytest.raises(ValueError, match="needs the action values"):
        SVMClassifier(weights="regret").fit(X, y)
    with pytest.raises(ValueError, match=r"weights: must be one of \('none', 'regret'\), got 'x'"):
        SVMClassifier(weights="x")
