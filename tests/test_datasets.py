"""Log adapters: the npz round trip, the MRCLAM parser, and every malformed-log case (file + line/key)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from torchslam.datasets import LogFormatError, SlamLog, load_mrclam, load_npz_log, save_npz_log
from torchslam.datasets.npzlog import FORMAT

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
DATASET6 = SHARED / "data" / "mrclam" / "dataset6"


# --------------------------------------------------------------------------------------------------
# generic log and npz format


def random_log(seed: int = 0, *, truth: bool = True, T: int = 20, M: int = 30, L: int = 4) -> SlamLog:
    rng = np.random.default_rng(seed)
    kw = {}
    if truth:
        kw = dict(
            step_times=np.cumsum(rng.uniform(0.05, 0.2, T + 1)),
            true_poses=rng.normal(size=(T + 1, 3)),
            true_landmarks=rng.normal(size=(L, 2)),
        )
    return SlamLog(
        initial_pose=rng.normal(size=3),
        initial_cov=np.diag(rng.uniform(1e-4, 1e-2, 3)),
        controls=rng.normal(size=(T, 2)),
        meas_step=np.sort(rng.integers(0, T + 1, M)),
        meas_landmark=rng.integers(0, L, M),
        meas_range=rng.uniform(0.5, 5.0, M),
        meas_bearing=rng.uniform(-math.pi, math.pi, M),
        landmark_ids=np.sort(rng.choice(100, L, replace=False)),
        **kw,
    )


@pytest.mark.parametrize("truth", [True, False])
def test_npz_round_trip(tmp_path: Path, truth: bool) -> None:
    log = random_log(1, truth=truth)
    path = tmp_path / "log.npz"
    save_npz_log(log, path)
    back = load_npz_log(path)
    for key in (
        "initial_pose",
        "initial_cov",
        "controls",
        "meas_step",
        "meas_landmark",
        "meas_range",
        "meas_bearing",
        "landmark_ids",
        "step_times",
        "true_poses",
        "true_landmarks",
    ):
        a, b = getattr(log, key), getattr(back, key)
        if a is None:
            assert b is None, key
        else:
            assert b.dtype == a.dtype and np.array_equal(a, b), key
    assert back.source == str(path)
    assert str(np.load(path)["format"]) == FORMAT


def test_npz_defaults_and_nan_truth(tmp_path: Path) -> None:
    """landmark_ids default to 0..L-1 (L from true_landmarks, else the largest index); NaN rows allowed."""
    log = random_log(2, L=3)
    poses = log.true_poses.copy()
    poses[5] = np.nan
    arrays = {k: getattr(log, k) for k in ("initial_pose", "initial_cov", "controls", "meas_step")}
    arrays.update(meas_landmark=log.meas_landmark, meas_range=log.meas_range, meas_bearing=log.meas_bearing)
    np.savez(tmp_path / "a.npz", **arrays)
    assert load_npz_log(tmp_path / "a.npz").landmark_ids.tolist() == list(
        range(int(log.meas_landmark.max()) + 1)
    )
    np.savez(tmp_path / "b.npz", true_landmarks=np.zeros((6, 2)), true_poses=poses, **arrays)
    back = load_npz_log(tmp_path / "b.npz")
    assert back.landmark_ids.tolist() == list(range(6))
    assert np.isnan(back.true_poses[5]).all() and back.has_pose_truth


def _npz_case(tmp_path: Path, change: dict, drop: tuple[str, ...] = ()) -> Path:
    log = random_log(3)
    arrays = {k: getattr(log, k) for k in ("initial_pose", "initial_cov", "controls", "meas_step")}
    arrays.update(
        meas_landmark=log.meas_landmark,
        meas_range=log.meas_range,
        meas_bearing=log.meas_bearing,
        landmark_ids=log.landmark_ids,
        step_times=log.step_times,
        true_poses=log.true_poses,
    )
    arrays.update(change)
    for k in drop:
        arrays.pop(k)
    path = tmp_path / "bad.npz"
    np.savez(path, **arrays)
    return path


def _step_back(n: int) -> np.ndarray:
    s = np.sort(np.random.default_rng(3).integers(0, 21, n))
    s[-1] = 0
    return s


@pytest.mark.parametrize(
    ("change", "drop", "key", "words"),
    [
        ({}, ("controls",), "controls", "required key missing"),
        ({"true_pose": np.zeros((21, 3))}, (), "true_pose", "unknown key"),
        ({"controls": np.zeros((20, 3))}, (), "controls", "expected shape (*, 2)"),
        ({"meas_range": np.full(30, np.nan)}, (), "meas_range", "finite"),
        ({"meas_range": -np.ones(30)}, (), "meas_range", "range must be > 0"),
        ({"meas_landmark": np.full(30, 4)}, (), "meas_landmark", "unknown landmark index 4"),
        ({"meas_step": np.full(30, 21)}, (), "meas_step", "outside 0..20"),
        ({"meas_step": _step_back(30)}, (), "meas_step", "non-decreasing"),
        ({"meas_step": np.full(30, 1.5)}, (), "meas_step", "expected integers"),
        ({"step_times": np.zeros(21)}, (), "step_times", "strictly increasing"),
        ({"true_poses": np.zeros((20, 3))}, (), "true_poses", "expected shape (21, 3)"),
        ({"initial_cov": np.array([[1.0, 2, 0], [0, 1, 0], [0, 0, 1]])}, (), "initial_cov", "symmetric"),
        ({"initial_cov": -np.eye(3)}, (), "initial_cov", "positive semi-definite"),
        ({"landmark_ids": np.array([3, 2, 5, 7])}, (), "landmark_ids", "strictly increasing"),
        ({"format": np.array("other-format")}, (), "format", "unsupported format"),
    ],
)
def test_npz_malformed(tmp_path: Path, change: dict, drop: tuple, key: str, words: str) -> None:
    path = _npz_case(tmp_path, change, drop)
    with pytest.raises(LogFormatError) as err:
        load_npz_log(path)
    msg = str(err.value)
    assert str(path) in msg and f"key '{key}'" in msg and words in msg, msg
    assert "\n" not in msg


def test_npz_not_a_file_or_archive(tmp_path: Path) -> None:
    with pytest.raises(LogFormatError, match="missing.npz: file not found"):
        load_npz_log(tmp_path / "missing.npz")
    (tmp_path / "junk.npz").write_text("not a zip\n")
    with pytest.raises(LogFormatError, match="junk.npz: not a readable npz archive"):
        load_npz_log(tmp_path / "junk.npz")
    np.save(tmp_path / "single.npy", np.zeros(3))
    with pytest.raises(LogFormatError, match="not an npz archive"):
        load_npz_log(tmp_path / "single.npy")


def test_log_format_error_is_one_line_value_error() -> None:
    err = LogFormatError("bad\nthing", path="f.dat", line=3)
    assert isinstance(err, ValueError) and str(err) == "f.dat, line 3: bad thing"
    assert err.path == "f.dat" and err.line == 3 and err.reason == "bad\nthing"


# --------------------------------------------------------------------------------------------------
# MRCLAM: a small synthetic dataset directory in the real file format

HEADER = "# UTIAS Multi-Robot Cooperative Localization and Mapping Dataset\n# synthetic test data\n"
LANDMARKS = {6: (2.0, 1.0), 7: (-1.0, 2.0), 8: (0.5, -2.0)}  # subject -> (x, y) [m]
BARCODES = {1: 5, 2: 14, 3: 41, 4: 32, 5: 23, 6: 63, 7: 81, 8: 7}  # subject -> barcode
V, W = 0.2, 0.1  # [m/s], [rad/s] constant command: a circle


def _pose(t: np.ndarray) -> np.ndarray:
    """Exact pose of the constant-(v, w) robot started at (0, 0, 0) at t = 0 (odometry starts at t = 0)."""
    th = W * t
    return np.stack(
        ((V / W) * np.sin(th), (V / W) * (1 - np.cos(th)), np.arctan2(np.sin(th), np.cos(th))), -1
    )


def write_mrclam(root: Path, *, duration: float = 10.0, t_base: float = 1000.0) -> dict[str, Path]:
    """Write Barcodes, Landmark_Groundtruth, Robot1_{Odometry,Groundtruth,Measurement}.dat; noise-free."""
    root.mkdir(parents=True, exist_ok=True)
    files = {}

    def write(name: str, rows: list[str]) -> None:
        files[name] = root / name
        files[name].write_text(HEADER + "".join(r + "\n" for r in rows))

    write("Barcodes.dat", [f"  {s} \t  {b}" for s, b in BARCODES.items()])
    write(
        "Landmark_Groundtruth.dat",
        [f"{s} \t {x:.8f} \t {y:.8f} \t 0.0001 \t 0.0001" for s, (x, y) in LANDMARKS.items()],
    )
    t_odo = np.round(np.arange(0.0, duration + 1e-9, 0.01), 3)
    write("Robot1_Odometry.dat", [f"{t_base + t:.3f} \t {V:.3f} \t {W:.3f}" for t in t_odo])
    t_gt = np.round(np.arange(0.0, duration + 1e-9, 0.02), 3)
    write(
        "Robot1_Groundtruth.dat",
        [f"{t_base + t:.3f} \t {p[0]:.8f} \t {p[1]:.8f} \t {p[2]:.8f}" for t, p in zip(t_gt, _pose(t_gt))],
    )
    rows = []
    for t in np.round(np.arange(0.5, duration, 0.7), 3):
        p = _pose(np.array([t]))[0]
        for s, (x, y) in LANDMARKS.items():
            r = math.hypot(x - p[0], y - p[1])
            b = math.atan2(y - p[1], x - p[0]) - p[2]
            rows.append(
                f"{t_base + t:.3f} \t {BARCODES[s]} \t {r:.6f} \t {math.atan2(math.sin(b), math.cos(b)):.6f}"
            )
        rows.append(f"{t_base + t:.3f} \t {BARCODES[3]} \t 1.0 \t 0.0")  # another robot: skipped
    write("Robot1_Measurement.dat", rows)
    return files


def test_mrclam_synthetic_parse(tmp_path: Path) -> None:
    write_mrclam(tmp_path)
    log = load_mrclam(tmp_path, "Robot1", max_period=0.1)
    assert log.landmark_ids.tolist() == [6, 7, 8]
    np.testing.assert_allclose(log.true_landmarks, np.array(list(LANDMARKS.values())))
    np.testing.assert_allclose(log.initial_pose, [0.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(np.diag(log.initial_cov), [1e-4, 1e-4, 1e-4])
    # periods: at most max_period, and a boundary at every measurement time
    assert np.diff(log.step_times).max() <= 0.1 + 1e-9 and log.step_times[-1] == pytest.approx(10.0)
    meas_t = np.unique(np.round(np.arange(0.5, 10.0, 0.7), 3))
    np.testing.assert_allclose(log.step_times[np.unique(log.meas_step)], meas_t, atol=1e-6)
    # zero-order hold integration of the constant command
    np.testing.assert_allclose(log.controls, np.diff(log.step_times)[:, None] * [V, W], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(log.true_poses[:, :2], _pose(log.step_times)[:, :2], atol=2e-5)
    assert log.num_measurements == 3 * len(meas_t)
    assert log.info["skipped"] == {"other_robot": len(meas_t), "unknown_barcode": 0, "outside_window": 0}
    # readings keep file order within a step and match the truth exactly
    assert log.meas_landmark[:3].tolist() == [0, 1, 2]


def _edit_line(path: Path, lineno: int, text: str | None) -> None:
    lines = path.read_text().splitlines()
    if text is None:
        del lines[lineno - 1]
    else:
        lines[lineno - 1] = text
    path.write_text("\n".join(lines) + "\n")


# (file, line to edit (1-based; the header has 2 lines), new text, expected words)
MALFORMED = [
    (
        "Robot1_Odometry.dat",
        5,
        "1000.020 \t 0.2",
        "expected 3 columns (time, forward velocity, angular velocity), got 2",
    ),
    (
        "Robot1_Odometry.dat",
        6,
        "1000.030 \t 0.2x \t 0.1",
        "non-numeric value '0.2x' in column 2 (forward velocity)",
    ),
    ("Robot1_Odometry.dat", 7, "1000.040 \t nan \t 0.1", "non-finite value 'nan' in column 2"),
    (
        "Robot1_Odometry.dat",
        8,
        "1000.001 \t 0.2 \t 0.1",
        "non-monotonic timestamp: 1000.001 is before the previous 1000.04 (line 7)",
    ),
    ("Robot1_Groundtruth.dat", 9, "1000.000 \t 0 \t 0 \t 0", "non-monotonic timestamp"),
    ("Robot1_Groundtruth.dat", 4, "1000.020 \t 0 \t 0 \t 0 \t 5", "expected 4 columns"),
    (
        "Robot1_Measurement.dat",
        10,
        "1000.900 \t 63 \t 1.0 \t 0.0",
        "non-monotonic timestamp: 1000.900 is before the previous 1001.2 (line 9)",
    ),
    ("Robot1_Measurement.dat", 3, "1000.500 \t 43 \t 1.0 \t 0.0", "unknown barcode 43 (not in Barcodes.dat"),
    (
        "Robot1_Measurement.dat",
        4,
        "1000.500 \t 63.5 \t 1.0 \t 0.0",
        "expected an integer in column 2 (barcode)",
    ),
    ("Robot1_Measurement.dat", 4, "1000.500 \t 63 \t 0.0 \t 0.0", "range must be > 0"),
    ("Barcodes.dat", 4, " 9 \t 5", "duplicate barcode 5"),
    (
        "Landmark_Groundtruth.dat",
        3,
        "99 \t 1.0 \t 1.0 \t 0 \t 0",
        "unknown landmark subject 99 (not in Barcodes.dat)",
    ),
    ("Landmark_Groundtruth.dat", 3, "2 \t 1.0 \t 1.0 \t 0 \t 0", "unknown landmark subject 2 (a robot)"),
]


@pytest.mark.parametrize(
    ("name", "lineno", "text", "words"), MALFORMED, ids=[f"{m[0]}:{m[3][:24]}" for m in MALFORMED]
)
def test_mrclam_malformed(tmp_path: Path, name: str, lineno: int, text: str, words: str) -> None:
    files = write_mrclam(tmp_path)
    _edit_line(files[name], lineno, text)
    with pytest.raises(LogFormatError) as err:
        load_mrclam(tmp_path, "Robot1")
    msg = str(err.value)
    assert msg.startswith(f"{files[name]}, line {lineno}: ") and words in msg, msg
    assert err.value.line == lineno and err.value.path == str(files[name])


@pytest.mark.parametrize(
    "name", ["Barcodes.dat", "Landmark_Groundtruth.dat", "Robot1_Odometry.dat", "Robot1_Measurement.dat"]
)
def test_mrclam_missing_file(tmp_path: Path, name: str) -> None:
    files = write_mrclam(tmp_path)
    files[name].unlink()
    with pytest.raises(LogFormatError, match=f"{name}: file not found$"):
        load_mrclam(tmp_path)


def test_mrclam_empty_file_and_missing_dir(tmp_path: Path) -> None:
    files = write_mrclam(tmp_path / "d")
    files["Robot1_Groundtruth.dat"].write_text(HEADER)
    with pytest.raises(LogFormatError, match="Robot1_Groundtruth.dat: no data rows"):
        load_mrclam(tmp_path / "d")
    with pytest.raises(LogFormatError, match="nowhere: dataset directory not found"):
        load_mrclam(tmp_path / "nowhere")


def test_mrclam_skip_policy_and_bad_arguments(tmp_path: Path) -> None:
    files = write_mrclam(tmp_path)
    _edit_line(files["Robot1_Measurement.dat"], 3, "1000.500 \t 43 \t 1.0 \t 0.0")
    log = load_mrclam(tmp_path, unknown_barcode="skip")
    assert log.info["skipped"]["unknown_barcode"] == 1
    with pytest.raises(ValueError, match="robot: expected 'Robot1'..'Robot5', got 'Robot9'"):
        load_mrclam(tmp_path, "Robot9")
    with pytest.raises(ValueError, match="unknown_barcode"):
        load_mrclam(tmp_path, unknown_barcode="ignore")


def test_mrclam_equal_timestamps(tmp_path: Path) -> None:
    """Rows at one time: exact duplicates dropped, odometry held for zero length, ground truth averaged,
    measurements all kept; every file's counts in info["files"]."""
    files = write_mrclam(tmp_path)
    ref = load_mrclam(tmp_path, "Robot1", max_period=0.1)
    # odometry: line 10 duplicated twice (dropped), and a different row at line 20's time (t = 1000.170):
    # held for a zero length, so the integrals are unchanged
    odo = files["Robot1_Odometry.dat"].read_text().splitlines()
    t17 = odo[19].split()[0]
    odo[9:10] = [odo[9]] * 3
    odo.insert(21, f"{t17} \t 5.000 \t -3.000")  # before line 20's original row
    files["Robot1_Odometry.dat"].write_text("\n".join(odo) + "\n")
    # ground truth: a second pose at line 28's time (t = 1000.5, a step time), 0.2 m further in x and
    # 0.1 rad more heading
    gt = files["Robot1_Groundtruth.dat"].read_text().splitlines()
    t, x, y, th = (float(v) for v in gt[27].split())
    gt.insert(28, f"{t:.3f} \t {x + 0.2:.8f} \t {y:.8f} \t {th + 0.1:.8f}")
    files["Robot1_Groundtruth.dat"].write_text("\n".join(gt) + "\n")
    # measurements: line 4 duplicated (dropped); a different reading at its time (kept)
    me = files["Robot1_Measurement.dat"].read_text().splitlines()
    tm = me[3].split()[0]
    me[3:4] = [me[3], me[3], f"{tm} \t {BARCODES[7]} \t 2.5 \t 0.1"]
    files["Robot1_Measurement.dat"].write_text("\n".join(me) + "\n")

    log = load_mrclam(tmp_path, "Robot1", max_period=0.1)
    f = log.info["files"]
    assert f["Robot1_Odometry.dat"]["duplicates_dropped"] == 2
    assert f["Robot1_Odometry.dat"]["duplicate_lines"] == [11, 12]
    assert f["Robot1_Odometry.dat"]["same_time_rows"] == 1 and f["Robot1_Odometry.dat"]["rows_read"] == 1004
    assert f["Robot1_Odometry.dat"]["same_time_lines"] == [23]
    assert f["Robot1_Groundtruth.dat"]["same_time_rows"] == 1 and f["Robot1_Groundtruth.dat"][
        "same_time_lines"
    ] == [29]
    assert f["Robot1_Measurement.dat"]["duplicates_dropped"] == 1 and f["Robot1_Measurement.dat"][
        "duplicate_lines"
    ] == [5]
    # the other same-time readings of the file (4 per time stamp) are counted as well
    assert f["Robot1_Measurement.dat"]["same_time_rows"] == 3 * 14 + 1  # 14 time stamps
    assert log.num_measurements == ref.num_measurements + 1
    assert log.info["measurements_in_file"] == ref.info["measurements_in_file"] + 2
    np.testing.assert_allclose(log.controls[1:], ref.controls[1:], atol=1e-12)  # the zero-length row
    # the merged ground-truth pose is the mean of the two: +0.1 m in x, +0.05 rad at that time
    t_gt = t - 1000.0
    k = int(np.argmin(np.abs(log.step_times - t_gt)))
    assert abs(log.step_times[k] - t_gt) < 1e-9
    np.testing.assert_allclose(log.true_poses[k] - ref.true_poses[k], [0.1, 0.0, 0.05], atol=1e-7)
    # the same in metrics.json (the replay writes info as "log")
    json.dumps(log.info)


def test_mrclam_same_time_odometry_is_a_zero_length_interval(tmp_path: Path) -> None:
    """Two different odometry rows at one time: the first is held for zero seconds, the last from there."""
    files = write_mrclam(tmp_path)
    odo = files["Robot1_Odometry.dat"].read_text().splitlines()
    # from line 3 on (t = 1000.000 ...): make t = 1000.50 carry (9, 9) then (0.4, 0.1): 0.4 is held
    i = next(n for n, row in enumerate(odo) if row.startswith("1000.500"))
    odo[i] = "1000.500 \t 9.000 \t 9.000"
    odo.insert(i + 1, "1000.500 \t 0.400 \t 0.100")
    odo[i + 2] = "1000.510 \t 0.200 \t 0.100"  # back to the constant command after 0.01 s
    files["Robot1_Odometry.dat"].write_text("\n".join(odo) + "\n")
    log = load_mrclam(tmp_path, "Robot1", max_period=0.1)
    total = float(log.controls[:, 0].sum())
    assert total == pytest.approx(V * 10.0 + (0.4 - V) * 0.01, abs=1e-9)
    assert log.info["files"]["Robot1_Odometry.dat"]["same_time_rows"] == 1


def test_mrclam_backwards_timestamp_still_fails(tmp_path: Path) -> None:
    files = write_mrclam(tmp_path)
    odo = files["Robot1_Odometry.dat"].read_text().splitlines()
    odo[30] = odo[28]  # line 31 repeats line 29's time, after line 30's: backwards
    files["Robot1_Odometry.dat"].write_text("\n".join(odo) + "\n")
    with pytest.raises(LogFormatError) as err:
        load_mrclam(tmp_path)
    assert str(err.value).startswith(f"{files['Robot1_Odometry.dat']}, line 31: non-monotonic timestamp")
    assert "is before the previous" in str(err.value) and "(line 30)" in str(err.value)


def test_mrclam_dataset6_parse() -> None:
    if not DATASET6.is_dir():
        pytest.skip(f"MRCLAM dataset 6 not found at {DATASET6}")
    with pytest.raises(LogFormatError) as err:
        load_mrclam(DATASET6, "Robot1", unknown_barcode="error")
    assert err.value.line == 1098 and "unknown barcode 43" in str(err.value)
    log = load_mrclam(DATASET6, "Robot1", unknown_barcode="skip")
    assert log.info["skipped"] == {"other_robot": 407, "unknown_barcode": 1, "outside_window": 0}
    assert log.num_measurements == 1534 and log.num_landmarks == 15
    assert log.landmark_ids.tolist() == list(range(6, 21))
    assert np.isfinite(log.true_landmarks).all() and np.isfinite(log.true_poses).all()
    assert np.diff(log.step_times).max() <= 0.1 + 1e-9
    assert 750 < log.step_times[-1] < 770  # the window where odometry and Vicon overlap [s]


# the five shared logs: (dataset, robot) -> odometry (duplicates dropped, same-time rows), measurement rows
# at an already logged time, unknown barcodes (docs/datasets.md)
SHARED_COUNTS = {
    ("dataset6", "Robot1"): (0, 0, 708, 1),
    ("dataset6", "Robot2"): (1, 0, 1678, 0),
    ("dataset6", "Robot4"): (7, 3, 940, 3),
    ("dataset7", "Robot1"): (0, 0, 1196, 0),
    ("dataset7", "Robot3"): (4, 3, 2680, 9),
}


@pytest.mark.parametrize(("dataset", "robot"), list(SHARED_COUNTS), ids=[" ".join(k) for k in SHARED_COUNTS])
def test_mrclam_shared_logs_load(dataset: str, robot: str) -> None:
    """Every shared log loads from its dataset folder (its own barcodes and landmarks), counts as documented."""
    root = SHARED / "data" / "mrclam" / dataset
    if not root.is_dir():
        pytest.skip(f"MRCLAM {dataset} not found at {root}")
    log = load_mrclam(root, robot, unknown_barcode="skip")
    files = log.info["files"]
    dup, same, meas_same, unknown = SHARED_COUNTS[(dataset, robot)]
    assert files[f"{robot}_Odometry.dat"]["duplicates_dropped"] == dup
    assert files[f"{robot}_Odometry.dat"]["same_time_rows"] == same
    assert files[f"{robot}_Measurement.dat"]["same_time_rows"] == meas_same
    assert files[f"{robot}_Measurement.dat"]["duplicates_dropped"] == 0
    assert (
        files[f"{robot}_Groundtruth.dat"]["duplicates_dropped"]
        == files[f"{robot}_Groundtruth.dat"]["same_time_rows"]
        == 0
    )
    assert log.info["skipped"]["unknown_barcode"] == unknown
    assert log.info["measurements_in_file"] == log.info["measurements_kept"] + sum(
        log.info["skipped"].values()
    )
    assert log.num_landmarks == 15 and np.isfinite(log.true_landmarks).all()
    if dataset == "dataset6" and robot == "Robot2":  # the line of the report
        assert files["Robot2_Odometry.dat"]["duplicate_lines"] == [51866]
