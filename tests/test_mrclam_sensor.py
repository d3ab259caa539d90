"""The MRCLAM camera's range distortion: what the loader does with it, and its fit recovering a known camera."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_datasets import BARCODES, HEADER, LANDMARKS, SHARED, write_mrclam

from torchslam.datasets import load_mrclam
from torchslam.datasets.mrclam import corrected_ranges
from torchslam.datasets.mrclam_sensor import fit_range_model, reading_residuals, robust_std

CAMERA = {"offset": 0.03, "bearing_sq": -0.45}  # the synthetic camera: +3 % at the centre, -13 % at 0.6 rad
SHARED_LOGS = [("dataset6", "Robot1"), ("dataset6", "Robot2"), ("dataset6", "Robot4"),
               ("dataset7", "Robot1"), ("dataset7", "Robot3")]  # fmt: skip


def test_corrected_ranges() -> None:
    r, b = np.array([2.0, 2.0, 2.0, 2.0, 4.0]), np.array([0.0, 0.3, -0.3, 1.5, -0.6])
    out = corrected_ranges(r, b, offset=0.03, bearing_sq=-0.45, max_bearing=0.6)
    want = r / (1.03 - 0.45 * np.array([0.0, 0.09, 0.09, 0.36, 0.36]))  # beyond 0.6 rad: as at it
    np.testing.assert_allclose(out, want, rtol=1e-15)
    np.testing.assert_array_equal(corrected_ranges(r, b), r)  # the defaults: the logged ranges
    bad = [
        ({"offset": float("nan")}, r"^range_offset: must be finite, got nan$"),
        ({"bearing_sq": float("inf")}, r"^range_bearing_sq: must be finite, got inf$"),
        ({"max_bearing": 0.0}, r"^range_max_bearing: must be finite and > 0 \[rad\], got 0.0$"),
        ({"offset": -1.0}, r"^range_offset: the divisor 1 \+ a \+ b beta\^2 must be > 0 .* got 0 "),
        ({"bearing_sq": -3.0}, r"^range_bearing_sq: the divisor .* got -0.08 "),
    ]
    for kwargs, match in bad:
        with pytest.raises(ValueError, match=match):
            corrected_ranges(r, b, **kwargs)


def distort(files: dict[str, Path], *, noise: float = 0.0, outliers: int = 0, seed: int = 0) -> None:
    """Rewrite the (noise-free) readings of :func:`write_mrclam` as :data:`CAMERA` reads them, with relative
    range noise ``noise`` and ``outliers`` readings at half their range."""
    rng = np.random.default_rng(seed)
    path = files["Robot1_Measurement.dat"]
    lines = path.read_text().splitlines()
    rows = [i for i, line in enumerate(lines) if line and not line.startswith("#")]
    gross = set(rng.choice(rows, size=outliers, replace=False).tolist()) if outliers else set()
    for i in rows:
        t, code, r, b = lines[i].split("\t")
        beta = min(abs(float(b)), 0.6)
        r_new = (
            float(r) * (1 + CAMERA["offset"] + CAMERA["bearing_sq"] * beta**2) * (1 + noise * rng.normal())
        )
        lines[i] = f"{t}\t{code}\t {r_new * (0.5 if i in gross else 1.0):.6f} \t{b}"
    path.write_text("\n".join(lines) + "\n")


def readings_from_truth(root: Path, *, period: float = 0.5) -> None:
    """Rewrite ``root``'s Robot1_Measurement.dat as :data:`CAMERA` reads every landmark of
    :func:`write_mrclam` from the pose of ``root``'s Robot1_Groundtruth.dat, every ``period`` seconds."""
    gt = np.loadtxt(root / "Robot1_Groundtruth.dat", comments="#")
    rows = []
    for t in np.arange(gt[0, 0] + 0.25, gt[-1, 0] - 0.25, period):
        x, y, h = (np.interp(t, gt[:, 0], c) for c in (gt[:, 1], gt[:, 2], np.unwrap(gt[:, 3])))
        for s, (lx, ly) in LANDMARKS.items():
            b = np.arctan2(ly - y, lx - x) - h
            b = np.arctan2(np.sin(b), np.cos(b))
            k = 1 + CAMERA["offset"] + CAMERA["bearing_sq"] * min(abs(b), 0.6) ** 2
            rows.append(f"{t:.3f} \t {BARCODES[s]} \t {np.hypot(lx - x, ly - y) * k:.6f} \t {b:.6f}\n")
    (root / "Robot1_Measurement.dat").write_text(HEADER + "".join(rows))


def test_load_mrclam_divides_the_ranges(tmp_path: Path) -> None:
    files = write_mrclam(tmp_path)
    distort(files)
    logged = load_mrclam(tmp_path)
    assert logged.info["range_model"] == {"offset": 0.0, "bearing_sq": 0.0, "max_bearing": 0.6}
    log = load_mrclam(tmp_path, range_offset=CAMERA["offset"], range_bearing_sq=CAMERA["bearing_sq"])
    assert log.info["range_model"] == {**CAMERA, "max_bearing": 0.6}
    beta = np.minimum(np.abs(log.meas_bearing), 0.6)
    np.testing.assert_allclose(log.meas_range, logged.meas_range / (1.03 - 0.45 * beta**2), rtol=1e-14)
    # the truth again (the readings of write_mrclam are exact, up to the file's 6 decimals)
    p = log.true_poses[log.meas_step]
    true = np.hypot(*(log.true_landmarks[log.meas_landmark] - p[:, :2]).T)
    np.testing.assert_allclose(log.meas_range, true, atol=3e-5)
    assert np.abs(logged.meas_range - true).max() > 0.2
    with pytest.raises(ValueError, match=r"^range_max_bearing: must be finite and > 0 \[rad\], got -1$"):
        load_mrclam(tmp_path, range_max_bearing=-1)


def test_reading_residuals_of_exact_readings(tmp_path: Path) -> None:
    write_mrclam(tmp_path, duration=20.0)
    res = reading_residuals(tmp_path, "Robot1")
    assert set(res["subject"].tolist()) == {6, 7, 8}  # the other robot's readings are left out
    np.testing.assert_allclose(res["range"], res["true_range"], atol=1e-4)  # Vicon interpolated at 50 Hz
    d = (res["bearing"] - res["true_bearing"] + np.pi) % (2 * np.pi) - np.pi
    np.testing.assert_allclose(d, 0.0, atol=1e-4)


def test_fit_recovers_a_known_camera(tmp_path: Path) -> None:
    roots = []
    for n in (0, 1):
        files = write_mrclam(tmp_path / f"d{n}", duration=60.0)
        distort(files, noise=0.01, outliers=5, seed=n)
        roots.append((tmp_path / f"d{n}", "Robot1"))
    fit = fit_range_model(roots)
    assert fit.offset == pytest.approx(CAMERA["offset"], abs=0.004)
    assert fit.bearing_sq == pytest.approx(CAMERA["bearing_sq"], abs=0.02)
    assert fit.readings == 2 * 3 * 85 and fit.inliers <= fit.readings - 10  # the outliers are left out
    assert fit.robust_std_after < 0.5 * fit.robust_std_before
    assert fit.load_kwargs() == {
        "range_offset": fit.offset,
        "range_bearing_sq": fit.bearing_sq,
        "range_max_bearing": 0.6,
    }
    for kwargs, match in (
        ({"logs": []}, r"^logs: expected at least one \(path, robot\) pair, got none$"),
        ({"logs": roots, "max_bearing": 0.0}, r"^max_bearing: must be finite and > 0 \[rad\], got 0.0$"),
        ({"logs": roots, "clip": 0.0}, r"^clip: must be > 0"),
    ):
        with pytest.raises(ValueError, match=match):
            fit_range_model(**kwargs)


def test_robust_std() -> None:
    x = np.random.default_rng(0).normal(size=20000)
    assert robust_std(x) == pytest.approx(1.0, abs=0.03)
    assert robust_std(np.concatenate([x, np.full(200, 1e6)])) == pytest.approx(1.0, abs=0.05)


@pytest.mark.parametrize("held_out", range(len(SHARED_LOGS)), ids=[" ".join(k) for k in SHARED_LOGS])
def test_shared_logs_range_fit_holds_on_a_log_it_was_not_fitted_on(held_out: int) -> None:
    """docs/datasets.md, "How the MRCLAM robots execute their commands": fitted on four shared logs, the correction shrinks the fifth's range
    residual (robust std 0.07-0.18 m -> 0.02-0.04 m)."""
    roots = [SHARED / "data" / "mrclam" / d for d, _ in SHARED_LOGS]
    if not all(r.is_dir() for r in roots):
        pytest.skip(f"the shared MRCLAM logs are not all at {SHARED / 'data' / 'mrclam'}")
    logs = [(r, robot) for r, (_, robot) in zip(roots, SHARED_LOGS)]
    fit = fit_range_model([x for i, x in enumerate(logs) if i != held_out])
    assert 0.02 < fit.offset < 0.05 and -0.5 < fit.bearing_sq < -0.4
    res = reading_residuals(*logs[held_out])
    err = res["range"] - res["true_range"]
    inl = np.abs(err) < 0.5
    after = corrected_ranges(
        res["range"], res["bearing"], **{"offset": fit.offset, "bearing_sq": fit.bearing_sq}
    )
    assert robust_std((after - res["true_range"])[inl]) < 0.6 * robust_std(err[inl])


def test_train_replay_passes_the_range_model(tmp_path: Path, compose_config) -> None:
    """``dataset.range_*`` of train/replay.py reach the loader; a model it cannot apply names its key."""
    from omegaconf import OmegaConf

    from torchslam.config.build import ConfigError
    from train.replay import load_log

    distort(write_mrclam(tmp_path))
    keys = [f"dataset.path={tmp_path}", "dataset.unknown_barcode=error"]
    cfg = compose_config("replay", [*keys, "dataset.range_offset=0.03", "dataset.range_bearing_sq=-0.45"])
    log = load_log(OmegaConf.to_object(cfg))
    assert log.info["range_model"] == {**CAMERA, "max_bearing": 0.6}
    bad = compose_config("replay", [*keys, "dataset.range_bearing_sq=-5"])
    with pytest.raises(
        ConfigError, match=r"^dataset\.range_bearing_sq: the divisor .* dataset\.range_max_bearing=0\.6\)$"
    ):
        load_log(OmegaConf.to_object(bad))


def test_train_replay_names_the_key_of_every_bad_loader_argument(tmp_path: Path, compose_config) -> None:
    """A value load_mrclam refuses is one error naming its ``dataset.*`` key; a malformed file still names
    the file (not a key)."""
    from omegaconf import OmegaConf

    from torchslam.config.build import ConfigError
    from torchslam.datasets import LogFormatError
    from train.replay import load_log

    write_mrclam(tmp_path)
    bad = {
        "dataset.odometry_drift=nan": r"^dataset\.odometry_drift: must be finite, got nan$",
        "dataset.max_period=0": r"^dataset\.max_period: must be > 0 \[s\], got 0\.0$",
        "dataset.robot=Robot9": r"^dataset\.robot: expected 'Robot1'\.\.'Robot5', got 'Robot9'$",
        "dataset.unknown_barcode=maybe": r"^dataset\.unknown_barcode: expected 'error' or 'skip', got 'maybe'$",
        "dataset.odometry_scale=[1,0]": r"^dataset\.odometry_scale: expected 2 finite values > 0, got \[1\.0, 0\.0\]$",
    }
    for override, match in bad.items():
        cfg = compose_config("replay", [f"dataset.path={tmp_path}", override])
        with pytest.raises(ConfigError, match=match):
            load_log(OmegaConf.to_object(cfg))
    cfg = compose_config("replay", [f"dataset.path={tmp_path / 'nowhere'}"])
    with pytest.raises(LogFormatError, match="nowhere: dataset directory not found$"):
        load_log(OmegaConf.to_object(cfg))
