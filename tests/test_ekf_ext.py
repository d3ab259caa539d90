"""The compiled EKF kernels (``EKFSLAM(backend="cpp")``, torchslam/csrc: the sequential update, the
prediction's covariance writes and the fused ``step``) against the torch reference, the rules that choose
between them, and ``Simulator.leg`` on either.

The extension is built once per test session (30-90 s, into torch's per-user extension cache); where it
cannot be built the tests that need it are skipped with the build error.
"""

import sys
import warnings
from pathlib import Path

import pytest
import torch

from torchslam import EKFSLAM, MotionModel, RangeBearingSensor, csrc
from torchslam.config import build
from torchslam.config import sim as sim_config
from torchslam.noise import GroupedNoise
from torchslam.rollout import Simulator
from torchslam.types import Belief

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from bench_filter import SETTINGS, Drive, models, start_belief  # noqa: E402

F32, F64 = torch.float32, torch.float64
# float32: the compiled loop and torch's kernels round differently; over 50 steps the differences stay
# below this (relative to 1 + |value|), far below the filter's own float32 noise
F32_TOL = 2e-3


@pytest.fixture(scope="module")
def ext():
    if csrc.disabled():
        pytest.skip("TORCHSLAM_NO_EXT is set")
    module = csrc.ekf_extension()
    if module is None:
        pytest.skip(f"compiled EKF update could not be built: {csrc.ekf_extension_error()}")
    return module


def _close(a, b, tol):
    err = float(((a - b).abs() / (1.0 + a.abs())).max()) if a.numel() else 0.0
    assert err <= tol, f"max relative difference {err:.2e} > {tol:.0e}"


def _proportional_sensor():
    """The default sensor with the range-proportional noise model (3 cm of range std per metre)."""
    return RangeBearingSensor(sigma_range=0.03, max_range=6.0, noise_model="proportional")


def _run_pair(dtype, gate_prob, setting, B=64, L=10, steps=50, seed=7, sensor=None):
    """Torch and compiled filters through the same ``steps`` of a benchmark drive; yields both results.
    ``sensor``: the truth's and both filters' (default: the benchmark's)."""
    motion, default_sensor, P0 = models()
    sensor = default_sensor if sensor is None else sensor
    drive = Drive(B, L, SETTINGS[setting], motion, sensor, seed=seed)
    bel = start_belief(drive, L, P0, dtype, "cpu")
    ref = EKFSLAM(motion, sensor, gate_prob=gate_prob, backend="torch")
    fast = EKFSLAM(motion, sensor, gate_prob=gate_prob, backend="cpp")
    bt = bc = bel
    with torch.no_grad():
        for k in range(steps):
            u, z, vis = drive.next()
            u, z = u.to(dtype), z.to(dtype)
            if k % 2:  # both entry points: step() (copies) and predict/update in place
                bt, it = ref.step(bt, u, z, vis)
                bc, ic = fast.step(bc, u, z, vis)
            else:
                bt, it = ref.update(ref.predict(bt, u, overwrite=True), z, vis, overwrite=True)
                bc, ic = fast.update(fast.predict(bc, u, overwrite=True), z, vis, overwrite=True)
            yield bt, it, bc, ic


def _assert_same_float64(bt, it, bc, ic, seen):
    """Torch belief/info ``bt, it`` == compiled ``bc, ic`` to 1e-12 (float64), masks exactly; counts the
    updated / initialized / gated slots into ``seen``."""
    assert torch.equal(bt.initialized, bc.initialized)
    for f in ("updated", "initialized", "gated"):
        assert torch.equal(getattr(it, f), getattr(ic, f)), f
        seen[f] += int(getattr(it, f).sum())
    torch.testing.assert_close(bc.mean, bt.mean, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(bc.cov, bt.cov, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(ic.innovation, it.innovation, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(ic.nis, it.nis, rtol=1e-11, atol=1e-12)  # NIS ~ nu^2 / S: 1/S amplifies


@pytest.mark.parametrize("gate_prob", [None, 0.9])
@pytest.mark.parametrize("setting", ["dense", "sparse"])
def test_compiled_equals_torch_float64(ext, gate_prob, setting):
    seen = {"updated": 0, "initialized": 0, "gated": 0}
    for bt, it, bc, ic in _run_pair(F64, gate_prob, setting):
        _assert_same_float64(bt, it, bc, ic, seen)
    assert seen["updated"] > 100 and seen["initialized"] > 50  # the scenario exercises both branches
    assert (seen["gated"] > 0) == (gate_prob is not None)


def test_compiled_float32_within_tolerance(ext):
    for bt, it, bc, ic in _run_pair(F32, 0.99, "dense"):
        assert torch.equal(bt.initialized, bc.initialized)
        _close(bt.mean, bc.mean, F32_TOL)
        _close(bt.cov, bc.cov, F32_TOL)
        assert torch.equal(it.updated | it.gated, ic.updated | ic.gated)  # a gate decision may flip at 1 ulp
    assert bc.cov.dtype == F32 and torch.isfinite(bc.cov).all()


def test_initialisation_before_a_later_update_in_one_step(ext):
    # filter 0 initialises slot 0 and updates slot 1 at the same step: the compiled loop keeps slot order
    motion, sensor, P0 = models()
    drive = Drive(4, 3, 8.0, motion, sensor, seed=1)
    bel = start_belief(drive, 3, P0, F64, "cpu")
    init = torch.tensor([[False, True, True]] * 4)
    bel = Belief(bel.mean.clone(), bel.cov.clone(), init)
    bel.mean[:, 3:] = drive.landmarks.reshape(4, -1) + 0.05
    for j in (1, 2):
        i = 3 + 2 * j
        bel.cov[:, i : i + 2, i : i + 2] = 0.04 * torch.eye(2, dtype=F64)
    u, z, _ = drive.next()
    vis = torch.ones(4, 3, dtype=torch.bool)
    with torch.no_grad():
        bt, it = EKFSLAM(motion, sensor, backend="torch").step(bel, u, z, vis)
        bc, ic = EKFSLAM(motion, sensor, backend="cpp").step(bel, u, z, vis)
    assert ic.initialized[:, 0].all() and ic.updated[:, 1:].all()
    torch.testing.assert_close(bc.mean, bt.mean, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(bc.cov, bt.cov, rtol=1e-12, atol=1e-12)
    assert torch.equal(bel.initialized, init)  # inputs untouched without overwrite


def _leg(backend, dtype):
    motion, sensor = MotionModel(0.05, 0.3), RangeBearingSensor(max_range=6.0)
    # the filter's backends inside the torch loop (the whole-leg pass: tests/test_leg_pass.py)
    s = Simulator(motion, sensor, max_steps=150, backend=backend, gate_prob=0.999, whole_leg=False)
    st = build.pose_cov(sim_config.FilterConfig(), dtype)
    g = torch.Generator().manual_seed(4)
    B, L = 48, 8
    from torchslam import initial_belief
    from torchslam.spline import sample_action_set
    from torchslam.world import sample_landmarks, sample_next_waypoint, sample_poses

    pose = sample_poses(B, 20.0, margin=2.0, generator=g).to(dtype)
    goal = sample_next_waypoint(pose[:, :2].double(), 3.0, 6.0, 20.0, generator=g).to(dtype)
    lms = sample_landmarks(B, L, 20.0, generator=g).to(dtype)
    action = sample_action_set(B, seed=2).to(dtype)
    bel = initial_belief(pose, st, L)
    with torch.no_grad():
        return s.leg(
            true_pose=pose,
            belief=bel,
            landmarks=lms,
            goal=goal,
            action=action,
            noise=GroupedNoise(torch.arange(B) // 4, torch.Generator().manual_seed(3)),
        )


@pytest.mark.parametrize("dtype, tol", [(F64, 1e-9), (F32, 1e-2)])
def test_simulator_leg_compiled_equals_torch(ext, dtype, tol):
    ref, fast = _leg("torch", dtype), _leg("cpp", dtype)
    assert torch.equal(ref.steps, fast.steps) and torch.equal(ref.reached, fast.reached)
    for f in ("pose_trace", "map_trace_mapped", "map_sse_mapped", "path_length", "max_abs_turn"):
        _close(getattr(ref, f), getattr(fast, f), tol)
    _close(ref.belief.cov, fast.belief.cov, tol)


def test_autograd_uses_torch_and_keeps_gradients(ext, monkeypatch):
    calls = []
    monkeypatch.setattr(csrc, "ekf_extension", lambda: calls.append(1) or ext)
    motion, sensor, P0 = models()
    drive = Drive(3, 4, 10.0, motion, sensor, seed=2)
    bel = start_belief(drive, 4, P0, F64, "cpu")
    mean = bel.mean.clone().requires_grad_()
    ekf = EKFSLAM(motion, sensor, backend="cpp")
    calls.clear()  # the constructor builds (or finds) the extension
    out = Belief(mean, bel.cov, bel.initialized)
    for _ in range(5):
        u, z, vis = drive.next()
        out, _ = ekf.step(out, u, z, vis)
    out.cov.diagonal(dim1=-2, dim2=-1).sum().backward()
    assert not calls and mean.grad is not None and torch.isfinite(mean.grad).all()
    with torch.no_grad():  # the same filter without autograd takes the compiled path
        ekf.step(bel, *drive.next())
    assert calls


def test_torch_backend_and_environment_force_the_reference(ext, monkeypatch):
    called = []
    monkeypatch.setattr(csrc, "ekf_extension", lambda: called.append(1) or ext)
    motion, sensor, P0 = models()
    drive = Drive(2, 3, 10.0, motion, sensor, seed=0)
    bel = start_belief(drive, 3, P0, F64, "cpu")
    with torch.no_grad():
        EKFSLAM(motion, sensor, backend="torch").step(bel, *drive.next())
        EKFSLAM(motion, sensor, joseph="full").step(bel, *drive.next())
        EKFSLAM(motion, sensor, update="joint").update(bel, *drive.next()[1:])
        assert not called
        monkeypatch.setenv("TORCHSLAM_NO_EXT", "1")
        assert csrc.ekf_extension_error() == "disabled by TORCHSLAM_NO_EXT"
        EKFSLAM(motion, sensor, backend="cpp").step(bel, *drive.next())  # the variable wins over "cpp"
        assert not called
        monkeypatch.setenv("TORCHSLAM_NO_EXT", "0")
        EKFSLAM(motion, sensor).step(bel, *drive.next())
        assert called


def test_auto_falls_back_with_one_warning(monkeypatch):
    monkeypatch.setattr(csrc, "ekf_extension", lambda: None)
    monkeypatch.setattr(csrc, "ekf_extension_error", lambda: "RuntimeError: no compiler")
    import torchslam.ekf.compiled as ekf_module

    monkeypatch.setattr(ekf_module, "_fallback_warned", False)
    motion, sensor, P0 = models()
    drive = Drive(2, 3, 10.0, motion, sensor, seed=0)
    bel = start_belief(drive, 3, P0, F64, "cpu")
    ekf = EKFSLAM(motion, sensor)
    with warnings.catch_warnings(record=True) as caught, torch.no_grad():
        warnings.simplefilter("always")
        for _ in range(3):
            bel, _ = ekf.step(bel, *drive.next())
    msgs = [str(w.message) for w in caught if "compiled EKF update" in str(w.message)]
    assert len(msgs) == 1 and "no compiler" in msgs[0]
    with pytest.raises(RuntimeError, match="backend='cpp'.*no compiler"):
        EKFSLAM(motion, sensor, backend="cpp")


def test_backend_values_are_validated():
    motion, sensor, _ = models()
    with pytest.raises(ValueError, match="backend: must be one of"):
        EKFSLAM(motion, sensor, backend="fast")
    d = {
        "noise": sim_config.NoiseConfig(),
        "sensor": sim_config.SensorConfig(),
        "controller": sim_config.ControllerConfig(),
    }
    good = sim_config.FilterConfig(backend="torch")
    assert build.simulator(**d, filter=good).ekf.backend == "torch"
    bad = sim_config.FilterConfig(backend="gpu")
    with pytest.raises(
        build.ConfigError, match=r"^filter\.backend: must be one of 'auto', 'torch', 'cpp', got 'gpu'$"
    ):
        build.simulator(**d, filter=bad)


# the fused step (EKFSLAM.step with the compiled backend: kernel ``step``) -------------------------------
class _Counting:
    """The extension module, recording which kernels are called."""

    def __init__(self, module):
        self.module, self.calls = module, []

    def __getattr__(self, name):
        self.calls.append(name)
        return getattr(self.module, name)


@pytest.fixture
def counting(ext, monkeypatch):
    proxy = _Counting(ext)
    monkeypatch.setattr(csrc, "ekf_extension", lambda: proxy)
    return proxy


FIELDS = ("innovation", "nis", "updated", "initialized", "gated")


def _run_fused_pair(
    dtype, gate_prob, setting, floors=(0.01, 0.02), B=64, L=10, steps=50, seed=11, sensor=None
):
    """The torch reference (predict, then update of ``visible & active``) and the fused compiled step
    through the same ``steps`` of a drive with nonzero noise floors and random ``active`` masks (about a
    third of the filters inactive at each step); yields both results and ``active``. ``sensor``: as in
    :func:`_run_pair`."""
    _, default_sensor, P0 = models()
    sensor = default_sensor if sensor is None else sensor
    motion = MotionModel(0.05, 0.3, *floors)
    drive = Drive(B, L, SETTINGS[setting], motion, sensor, seed=seed)
    bel = start_belief(drive, L, P0, dtype, "cpu")
    ref = EKFSLAM(motion, sensor, gate_prob=gate_prob, backend="torch")
    fast = EKFSLAM(motion, sensor, gate_prob=gate_prob, backend="cpp")
    g = torch.Generator().manual_seed(seed)
    bt = bc = bel
    with torch.no_grad():
        for k in range(steps):
            u, z, vis = drive.next()
            u, z = u.to(dtype), z.to(dtype)
            active = None if k == 0 else torch.rand(B, generator=g) < 0.65
            pred = ref.predict(bt, u, active)
            bt, it = ref.update(pred, z, vis if active is None else vis & active[:, None])
            # both ownership modes: a copy (the caller's belief untouched) and in place
            bc, ic = fast.step(bc, u, z, vis, active, overwrite=bool(k % 2))
            yield bt, it, bc, ic, active


@pytest.mark.parametrize("gate_prob", [None, 0.9])
@pytest.mark.parametrize("setting", ["dense", "sparse"])
def test_fused_step_equals_torch_float64(counting, gate_prob, setting):
    seen = {"updated": 0, "initialized": 0, "gated": 0, "inactive": 0}
    counting.calls.clear()
    for bt, it, bc, ic, active in _run_fused_pair(F64, gate_prob, setting):
        _assert_same_float64(bt, it, bc, ic, seen)
        if active is not None:
            seen["inactive"] += int((~active).sum())
            assert not (ic.updated | ic.initialized | ic.gated)[~active].any()
    assert set(counting.calls) == {"step"}  # every step fused: no predict_cov / sequential_update
    assert seen["updated"] > 100 and seen["initialized"] > 50 and seen["inactive"] > 500
    assert (seen["gated"] > 0) == (gate_prob is not None)


def test_fused_step_float32_within_tolerance(counting):
    counting.calls.clear()
    for bt, it, bc, ic, _ in _run_fused_pair(F32, 0.99, "dense"):
        assert torch.equal(bt.initialized, bc.initialized)
        _close(bt.mean, bc.mean, F32_TOL)
        _close(bt.cov, bc.cov, F32_TOL)
        assert torch.equal(it.updated | it.gated, ic.updated | ic.gated)  # a gate decision may flip at 1 ulp
        assert torch.equal(it.initialized, ic.initialized)
    assert set(counting.calls) == {"step"}
    assert bc.cov.dtype == F32 and torch.isfinite(bc.cov).all()


def test_fused_step_ownership_and_inactive_filters(counting):
    # without overwrite the inputs are untouched; with it the tensors are updated in place; inactive
    # filters keep their covariance exactly and their mean up to the heading's re-wrap
    motion, sensor, P0 = models()
    drive = Drive(6, 4, 10.0, motion, sensor, seed=5)
    bel = start_belief(drive, 4, P0, F64, "cpu")
    fast = EKFSLAM(motion, sensor, backend="cpp")
    u, z, vis = drive.next()
    vis = torch.ones_like(vis)
    active = torch.tensor([True, False, True, True, False, True])
    with torch.no_grad():
        prior = Belief(bel.mean.clone(), bel.cov.clone(), bel.initialized.clone())
        out, info = fast.step(bel, u, z, vis, active)
        assert all(torch.equal(a, b) for a, b in zip(bel, prior))
        assert torch.equal(out.cov[~active], prior.cov[~active])
        torch.testing.assert_close(out.mean[~active], prior.mean[~active], rtol=0, atol=1e-15)
        assert info.initialized[active].all() and not info.initialized[~active].any()
        owned = Belief(bel.mean.clone(), bel.cov.clone(), bel.initialized.clone())
        again, _ = fast.step(owned, u, z, vis, active, overwrite=True)
        assert again.mean is owned.mean and again.cov is owned.cov
        assert torch.equal(again.mean, out.mean) and torch.equal(again.cov, out.cov)
        assert torch.equal(owned.initialized, prior.initialized)  # the mask is a new tensor either way
    assert set(counting.calls) == {"step"}


def test_fused_step_falls_back_when_motion_parameters_require_grad(counting):
    # gradients with respect to the motion noise: step is torch's predict + update (no kernel at all)
    _, sensor, P0 = models()
    s_t = torch.tensor(0.05, dtype=F64, requires_grad=True)
    f_th = torch.tensor(0.01, dtype=F64, requires_grad=True)
    motion = MotionModel(s_t, 0.3, 0.0, f_th)
    drive = Drive(3, 4, 10.0, MotionModel(0.05, 0.3, 0.0, 0.01), sensor, seed=2)  # data without grad
    bel = start_belief(drive, 4, P0, F64, "cpu")
    ekf = EKFSLAM(motion, sensor, backend="cpp")
    ref = EKFSLAM(motion, sensor, backend="torch")
    steps = [drive.next() for _ in range(5)]
    counting.calls.clear()
    out = Belief(bel.mean.clone(), bel.cov.clone(), bel.initialized.clone())  # handed over below
    out_ref = bel
    for u, z, vis in steps:
        out, _ = ekf.step(out, u, z, vis, overwrite=True)
        out_ref, _ = ref.step(out_ref, u, z, vis)
    assert not counting.calls
    loss = out.cov.diagonal(dim1=-2, dim2=-1).sum()
    g_t, g_th = torch.autograd.grad(loss, (s_t, f_th))
    g_t_ref, g_th_ref = torch.autograd.grad(out_ref.cov.diagonal(dim1=-2, dim2=-1).sum(), (s_t, f_th))
    assert torch.isfinite(g_t) and float(g_t) > 0 and float(g_th) > 0
    torch.testing.assert_close((g_t, g_th), (g_t_ref, g_th_ref), rtol=1e-12, atol=0)
    with torch.no_grad():  # without autograd the same parameters are plain numbers: fused
        ekf.step(bel, *steps[0])
    assert set(counting.calls) == {"step"}


def test_fused_step_needs_the_motion_model_it_hard_codes(counting):
    class Slower(MotionModel):
        def forward(self, pose, control):
            return super().forward(pose, 0.5 * control)

    _, sensor, P0 = models()
    drive = Drive(2, 3, 10.0, MotionModel(), sensor, seed=0)
    bel = start_belief(drive, 3, P0, F64, "cpu")
    u, z, vis = drive.next()
    with torch.no_grad():
        counting.calls.clear()
        out, _ = EKFSLAM(Slower(), sensor, backend="cpp").step(bel, u, z, vis)
        assert "step" not in counting.calls and "predict_cov" in counting.calls  # predict + update instead
        ref, _ = EKFSLAM(Slower(), sensor, backend="torch").step(bel, u, z, vis)
    torch.testing.assert_close(out.mean, ref.mean, rtol=1e-12, atol=1e-12)


def test_simulator_leg_uses_the_fused_step(counting):
    counting.calls.clear()
    _leg("cpp", F64)
    assert set(counting.calls) == {"step"}


def test_fused_step_is_the_same_on_two_threads(ext):
    """The kernels split the batch over torch's threads (at::parallel_for, built with -fopenmp); each
    filter is computed by one thread, so the result does not depend on the thread count, bit for bit."""
    _, sensor, P0 = models()
    motion = MotionModel(0.05, 0.3)
    B, L = 600, 10  # several parallel_for grains of 256 filters
    drive = Drive(B, L, SETTINGS["dense"], motion, sensor, seed=5)
    start = start_belief(drive, L, P0, F64, "cpu")
    data = [drive.next() for _ in range(20)]
    ekf = EKFSLAM(motion, sensor, backend="cpp")
    out = []
    threads = torch.get_num_threads()
    try:
        for n in (1, 2):
            torch.set_num_threads(n)
            bel = start
            with torch.no_grad():
                for u, z, vis in data:
                    bel, info = ekf.step(bel, u.to(F64), z.to(F64), vis)
            out.append((bel, info))
    finally:
        torch.set_num_threads(threads)
    (b1, i1), (b2, i2) = out
    assert torch.equal(b1.mean, b2.mean) and torch.equal(b1.cov, b2.cov)
    assert torch.equal(b1.initialized, b2.initialized) and torch.equal(i1.nis, i2.nis)
    assert int(i1.updated.sum()) > 0


def test_other_devices_and_dtypes_take_the_torch_code(ext):
    """The compiled kernels are CPU float32/float64 only: any other device (a GPU run; ``meta`` stands in
    for it here, it has no data), a mixed dtype or a non-contiguous covariance gets ``None`` from
    ``_extension``, so the call runs the torch reference."""
    ekf = EKFSLAM(MotionModel(), RangeBearingSensor(), backend="cpp")
    mean, cov = torch.zeros(2, 7, dtype=F64), torch.eye(7, dtype=F64).expand(2, 7, 7).contiguous()
    assert ekf._extension(mean, cov) is not None
    assert ekf._extension(mean.to("meta"), cov.to("meta")) is None
    assert ekf._extension(mean.half(), cov.half()) is None
    assert ekf._extension(mean, cov, torch.zeros(2, 2, dtype=F32)) is None
    assert ekf._extension(mean, cov.mT) is None  # not contiguous


# the range-proportional noise model (R scaled to the predicted / measured range inside the kernels) ------
@pytest.mark.parametrize("gate_prob", [None, 0.9])
@pytest.mark.parametrize("setting", ["dense", "sparse"])
def test_proportional_noise_compiled_equals_torch_float64(counting, gate_prob, setting):
    """Both kernels (``sequential_update`` through ``update``, ``step`` through ``step``) equal the torch
    reference to 1e-12 with the proportional noise model, and the fused step with inactive filters too."""
    sensor = _proportional_sensor()
    seen = {"updated": 0, "initialized": 0, "gated": 0}
    counting.calls.clear()
    for bt, it, bc, ic in _run_pair(F64, gate_prob, setting, sensor=sensor):
        _assert_same_float64(bt, it, bc, ic, seen)
    assert {"sequential_update", "step"} <= set(counting.calls)
    assert seen["updated"] > 100 and seen["initialized"] > 50
    assert (seen["gated"] > 0) == (gate_prob is not None)
    seen = {"updated": 0, "initialized": 0, "gated": 0}
    for bt, it, bc, ic, _ in _run_fused_pair(F64, gate_prob, setting, sensor=sensor):
        _assert_same_float64(bt, it, bc, ic, seen)
    assert seen["updated"] > 100 and seen["initialized"] > 50


def test_proportional_noise_compiled_float32_within_tolerance(ext):
    for bt, it, bc, ic in _run_pair(F32, 0.99, "dense", sensor=_proportional_sensor()):
        assert torch.equal(bt.initialized, bc.initialized)
        _close(bt.mean, bc.mean, F32_TOL)
        _close(bt.cov, bc.cov, F32_TOL)
        assert torch.equal(it.updated | it.gated, ic.updated | ic.gated)
    assert bc.cov.dtype == F32 and torch.isfinite(bc.cov).all()


def test_proportional_noise_changes_the_compiled_filter(ext):
    """The kernels do apply the range scaling: the same drive through a compiled filter whose sensor has
    the constant model with the same ``sigma_range`` gives a different posterior (the range std differs
    by the range factor, up to 6x)."""
    prop = _proportional_sensor()
    const = RangeBearingSensor(sigma_range=0.03, max_range=6.0)
    motion, _, P0 = models()
    drive = Drive(16, 10, SETTINGS["dense"], motion, prop, seed=3)
    bel = start_belief(drive, 10, P0, F64, "cpu")
    data = [drive.next() for _ in range(10)]
    out = {}
    with torch.no_grad():
        for name, sensor in (("prop", prop), ("const", const)):
            b = bel
            for u, z, vis in data:
                b, _ = EKFSLAM(motion, sensor, backend="cpp").step(b, u, z, vis)
            out[name] = b
    assert float((out["prop"].cov - out["const"].cov).abs().max()) > 1e-4


@pytest.mark.parametrize("kind", ("ekf", "svm", "leg"))
def test_built_library_registers_its_operators_under_its_keyed_name(kind):
    """Each kernel is a library of torch operators in the namespace of its keyed build name, so that two
    builds (another source, another environment) loaded into one process never share an operator."""
    module = getattr(csrc, f"{kind}_extension")()
    if module is None:
        pytest.skip(f"{kind} kernel unavailable: {getattr(csrc, f'{kind}_extension_error')()}")
    namespace = getattr(torch.ops, csrc.module_name(kind))
    for op in csrc._OPS[kind]:
        assert getattr(module, op) is getattr(namespace, op).default
        assert getattr(namespace, op).default.name() == f"{csrc.module_name(kind)}::{op}"
