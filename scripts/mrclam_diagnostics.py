"""What the MRCLAM logs say against Vicon: odometry execution, reading residuals, and an estimate's map rotation.

    .venv/bin/python scripts/mrclam_diagnostics.py                        # the five shared logs
    .venv/bin/python scripts/mrclam_diagnostics.py --estimates logs/replay_table/*/   # + map rotation of runs

Prints the Markdown tables of docs/datasets.md ("How the MRCLAM robots execute their commands") and
the measurements of docs/research/2026-12-17-mrclam-execution-model.md:

1. the execution model (:mod:`torchslam.datasets.mrclam_odometry`) fitted on each log alone and on all;
2. commanded -> executed velocity for the commands held longest (constant-command stretches of at least
   0.8 s, the first 0.3 s after the 0.2 s delay left out, path length and heading change from Vicon);
3. the readings against the true pose (Vicon interpolated at the reading time) and the true landmark:
   range and bearing residuals, robust std (1.4826 MAD), outliers, and the bearing residual with the
   reading times shifted;
   then the range distortion (:mod:`torchslam.datasets.mrclam_sensor`): the relative range error by
   bearing, and the range residual corrected by the fit on the other logs;
4. when the first landmarks are first seen (seconds after the replay starts);
5. with ``--estimates``: for each run directory's ``estimate.npz`` (the smoother's and the filter's map
   with ``estimator=gtsam``), the rigid transform that best aligns the map to the true one (its rotation
   angle), and the landmark and pose RMSE before and after applying it.

``--probes`` prints instead the table "Probes of what is left" of docs/research/2026-12-17-replay-lolo.md: run 4's replay defaults
(:data:`RUN4`, the noise values and gate the probes were made around; the odometry model from ``conf/``)
on each log, with the motion floor per second (a probe, not an option of the replay), with the
replay's ``init_noise_scale`` and ``heading_bias`` options, and with both (about 5 min on one core).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from torchslam import EKFSLAM, MotionModel, RangeBearingSensor
from torchslam.alignment import align_points
from torchslam.datasets import load_mrclam
from torchslam.datasets.mrclam import corrected_ranges
from torchslam.datasets.mrclam_odometry import fit_odometry_model, read_log
from torchslam.datasets.mrclam_sensor import fit_range_residuals, reading_residuals, robust_std

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "mrclam"
LOGS = [("dataset6", "Robot1"), ("dataset6", "Robot2"), ("dataset6", "Robot4"), ("dataset7", "Robot1"),
        ("dataset7", "Robot3")]  # fmt: skip
DELAY = 0.2  # [s] the fitted delay on every log


def _wrap(a: np.ndarray) -> np.ndarray:
    return np.arctan2(np.sin(a), np.cos(a))


def fits(roots: list[tuple[Path, str]]) -> str:
    out = ["| fitted on | delay [s] | s_v | s_w | k [m/rad] | c [rad/m] | rms distance / heading per 5 s |"]
    out.append("| --- | --- | --- | --- | --- | --- | --- |")
    for name, logs in [*((f"{p.name} {r}", [(p, r)]) for p, r in roots), ("all five", roots)]:
        f = fit_odometry_model(logs)
        out.append(
            f"| {name} | {f.delay:.2f} | {f.scale[0]:.3f} | {f.scale[1]:.3f} | {f.turn_slowdown:.4f} | "
            f"{f.drift:.4f} | {f.rms_trans:.4f} m / {f.rms_theta:.4f} rad |"
        )
    return "\n".join(out)


def commands(roots: list[tuple[Path, str]], top: int = 6) -> str:
    held: dict[tuple[float, float], list[tuple[float, float, float]]] = {}
    for p, r in roots:
        odo, gt = read_log(p, r)
        th = np.unwrap(gt[:, 3])
        change = np.flatnonzero(np.any(np.diff(odo[:, 1:], axis=0) != 0, axis=1)) + 1
        for s, e in zip(np.r_[0, change], np.r_[change, len(odo) - 1]):
            ta, tb = odo[s, 0] + DELAY + 0.3, odo[e, 0] + DELAY
            if tb - ta < 0.5 or ta < gt[0, 0] or tb > gt[-1, 0]:
                continue
            i, j = np.searchsorted(gt[:, 0], [ta, tb])
            if j - i < 5 or np.diff(gt[max(i - 1, 0) : j + 1, 0]).max() > 0.1:
                continue
            fine = np.linspace(ta, tb, max(2, int((tb - ta) / 0.1) + 1))
            h = np.interp(fine, gt[:, 0], th)
            dx, dy = (
                np.diff(np.interp(fine, gt[:, 0], gt[:, 1])),
                np.diff(np.interp(fine, gt[:, 0], gt[:, 2])),
            )
            mid = h[:-1] + 0.5 * np.diff(h)
            dist = np.sum(dx * np.cos(mid) + dy * np.sin(mid))
            key = (round(float(odo[s, 1]), 3), round(float(odo[s, 2]), 3))
            held.setdefault(key, []).append((dist / (tb - ta), (h[-1] - h[0]) / (tb - ta), tb - ta))
    out = ["| commanded v [m/s], ω [rad/s] | executed v, ω (median) | stretches | seconds |"]
    out.append("| --- | --- | --- | --- |")
    for key in sorted(held, key=lambda k: -sum(x[2] for x in held[k]))[:top]:
        a = np.array(held[key])
        out.append(
            f"| {key[0]:.3f}, {key[1]:+.3f} | {np.median(a[:, 0]):.4f}, {np.median(a[:, 1]):+.4f} | "
            f"{len(a)} | {a[:, 2].sum():.0f} |"
        )
    return "\n".join(out)


def readings(roots: list[tuple[Path, str]]) -> str:
    out = [
        "| log | readings | range residual mean / std / robust std [m] | > 0.5 m | "
        "bearing mean / std / robust std [rad] | > 0.1 rad | bearing rms, times -0.1 / 0 / +0.1 s |"
    ]
    out.append("| --- | --- | --- | --- | --- | --- | --- |")
    for p, r in roots:
        res = reading_residuals(p, r)
        er, eb = res["range"] - res["true_range"], _wrap(res["bearing"] - res["true_bearing"])
        rob = [robust_std(e) for e in (er, eb)]
        shifted = []
        for s in (-0.1, 0.0, 0.1):
            x = res if s == 0.0 else reading_residuals(p, r, shift=s)
            shifted.append(np.sqrt(np.mean(_wrap(x["bearing"] - x["true_bearing"]) ** 2)))
        out.append(
            f"| {p.name} {r} | {len(er)} | {er.mean():+.3f} / {er.std():.3f} / {rob[0]:.3f} | "
            f"{np.mean(np.abs(er) > 0.5):.1%} | {eb.mean():+.4f} / {eb.std():.4f} / {rob[1]:.4f} | "
            f"{np.mean(np.abs(eb) > 0.1):.1%} | " + " / ".join(f"{v:.4f}" for v in shifted) + " |"
        )
    return "\n".join(out)


BEARING_BINS = (0.0, 0.15, 0.3, 0.45, 0.6)  # [rad] |bearing| bins of the range table


def lag_correlation(res: dict[str, np.ndarray], err: np.ndarray, within: float = 2.0) -> float:
    """Correlation of the residuals ``err`` of consecutive readings of one landmark less than ``within``
    seconds apart (both within 0.5 m: misreadings left out)."""
    a, b = [], []
    for s in np.unique(res["subject"]):
        i = np.flatnonzero(res["subject"] == s)
        dt = np.diff(res["time"][i])
        ok = (dt > 0) & (dt < within) & (np.abs(err[i][:-1]) < 0.5) & (np.abs(err[i][1:]) < 0.5)
        a.append(err[i][:-1][ok])
        b.append(err[i][1:][ok])
    return float(np.corrcoef(np.concatenate(a), np.concatenate(b))[0, 1])


def ranges(roots: list[tuple[Path, str]]) -> str:
    """The range distortion: per log, the median relative range error by |bearing| (readings within 25 %
    and 0.1 rad of the truth), and the range residual (its spread and its correlation in time) with the
    distortion fitted on the other logs."""
    bins = list(zip(BEARING_BINS[:-1], BEARING_BINS[1:]))
    head = " / ".join(f"{lo:.2f}-{hi:.2f}" for lo, hi in bins)
    out = [
        f"| log | median (r / r_true - 1) by abs(bearing) [rad]: {head} | fitted on the other logs: a, b | "
        "range residual robust std / std [m], logged -> corrected | "
        "correlation of consecutive readings (< 2 s), logged -> corrected | > 0.5 m off, logged -> corrected |"
    ]
    out.append("| --- | --- | --- | --- | --- | --- |")
    every = [reading_residuals(p, r) for p, r in roots]  # each log read once
    for i, ((p, r), res) in enumerate(zip(roots, every)):
        rel = res["range"] / res["true_range"] - 1.0
        inl = (np.abs(rel) < 0.25) & (np.abs(_wrap(res["bearing"] - res["true_bearing"])) < 0.1)
        beta = np.abs(res["bearing"])
        cells = []
        for lo, hi in bins:
            m = inl & (beta >= lo) & (beta < hi)
            cells.append(f"{np.median(rel[m]):+.3f}" if m.any() else "-")
        fit = fit_range_residuals([x for j, x in enumerate(every) if j != i]) if len(roots) > 1 else None
        if fit is None:
            out.append(f"| {p.name} {r} | " + " / ".join(cells) + " | - | - | - | - |")
            continue
        err = res["range"] - res["true_range"]
        cor = corrected_ranges(res["range"], res["bearing"], offset=fit.offset, bearing_sq=fit.bearing_sq)
        cor = cor - res["true_range"]
        out.append(
            f"| {p.name} {r} | " + " / ".join(cells) + f" | {fit.offset:+.4f}, {fit.bearing_sq:+.3f} | "
            f"{robust_std(err):.3f} / {err.std():.3f} -> {robust_std(cor):.3f} / {cor.std():.3f} | "
            f"{lag_correlation(res, err):.2f} -> {lag_correlation(res, cor):.2f} | "
            f"{np.mean(np.abs(err) > 0.5):.1%} -> {np.mean(np.abs(cor) > 0.5):.1%} |"
        )
    if len(roots) > 1:
        f = fit_range_residuals(every)
        out.append(f"| all five (the fit) | | {f.offset:+.4f}, {f.bearing_sq:+.3f} | | | |")
    return "\n".join(out)


def first_sightings(roots: list[tuple[Path, str]], n: int = 4) -> str:
    out = [
        f"| log | first sightings of the first {n} landmarks [s after the replay starts] |",
        "| --- | --- |",
    ]
    for p, r in roots:
        log = load_mrclam(p, r, odometry_delay=DELAY, unknown_barcode="skip")
        first: dict[int, int] = {}
        for k, j in zip(log.meas_step.tolist(), log.meas_landmark.tolist()):
            first.setdefault(j, k)
        times = sorted(log.step_times[k] for k in first.values())[:n]
        out.append(f"| {p.name} {r} | " + ", ".join(f"{t:.1f}" for t in times) + " |")
    return "\n".join(out)


def _rms(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, 1))))


def rotations(dirs: list[Path]) -> str:
    out = [
        "| run | estimator | map rotation [rad] | landmark RMSE raw / aligned [m] | pose RMSE raw / map-aligned [m] |"
    ]
    out.append("| --- | --- | --- | --- | --- |")
    for d in dirs:
        e = np.load(d / "estimate.npz")
        found = [("smoother", e["landmarks"], e["initialized"], e["poses"])] if "landmarks" in e else []
        for pre in ("ekf_", ""):  # the filter's arrays: ekf_* next to the smoother's, else the plain keys
            if f"{pre}final_mean" in e:
                mean = e[f"{pre}final_mean"]
                found.append(("EKF", mean[3:].reshape(-1, 2), e[f"{pre}initialized"], e[f"{pre}poses"]))
                break
        for name, lmk, seen, poses in found:
            ok = seen & np.isfinite(e["true_landmarks"]).all(1)
            A, B = lmk[ok], e["true_landmarks"][ok]
            fit = align_points(A, B)  # Kabsch on the landmarks: rotation and translation, no reflection
            tp, P = e["true_poses"][:, :2], poses[:, :2]
            out.append(
                f"| {d.parent.name}/{d.name} | {name} | {fit.rotation:+.3f} | "
                f"{_rms(A, B):.3f} / {_rms(fit.apply(A), B):.3f} | {_rms(P, tp):.3f} / {_rms(fit.apply(P), tp):.3f} |"
            )
    return "\n".join(out)


class _FloorPerSecond(MotionModel):
    """The probe (c): the floors times ``sqrt(dt_k / ref)`` at step ``k`` (a floor per second, today's at
    steps of ``ref``). It counts its calls: ``replay`` calls ``control_cov`` once per prediction, in order."""

    def __init__(self, dts: np.ndarray, ref: float, **noise: float) -> None:
        super().__init__(**noise)
        self.factors, self.calls = np.sqrt(np.asarray(dts) / ref), 0

    def noise_std(self, control):
        sigma = np.array([float(self.sigma_trans), float(self.sigma_theta)])
        floor = np.array([float(self.floor_trans), float(self.floor_theta)]) * self.factors[self.calls]
        self.calls += 1
        return control.abs() * control.new_tensor(sigma) + control.new_tensor(floor)


# the replay defaults the probes were made around (run 4 of docs/research/2026-12-17-replay-lolo.md; run 5 changed them)
RUN4 = {
    "motion": {"sigma_trans": 0.045, "sigma_theta": 0.381, "floor_trans": 0.0017, "floor_theta": 0.00116},
    "sensor": {"sigma_range": 0.218, "sigma_bearing": 0.00504},  # [m], [rad]
    "gate_prob": 0.999,
}
PROBES = [  # (name, per-second floor ref [s], init_noise_scale, heading_bias (initial_std, walk))
    ("defaults (run 4)", None, 1.0, None),
    *((f"(c) floor per second, `f sqrt(dt / {r:g} s)`", r, 1.0, None) for r in (0.1, 0.05, 0.025)),
    *((f"(b) `init_noise_scale={s:g}`", None, s, None) for s in (1.5, 2.0, 2.5, 3.0)),
    *(
        (f"(a) bias {p:g} / {q:g}", None, 1.0, (p, q))
        for p, q in (
            (1e-3, 3e-5),
            (1e-3, 1e-4),
            (3e-3, 3e-5),
            (3e-3, 1e-4),
            (3e-3, 3e-4),
            (1e-2, 1e-3),
            (1e-2, 3e-3),
        )
    ),
    *(
        (f"(a) + (b) bias {p:g} / {q:g}, scale 2", None, 2.0, (p, q))
        for p, q in ((1e-3, 3e-5), (1e-3, 1e-4), (3e-3, 3e-5), (3e-3, 1e-4), (3e-3, 3e-4))
    ),
]


def probes(roots: list[tuple[Path, str]]) -> str:
    import torch
    from omegaconf import OmegaConf

    from torchslam.replay import HeadingBias, replay, replay_metrics

    conf = Path(__file__).resolve().parents[1] / "conf"
    ds = OmegaConf.load(conf / "dataset" / "mrclam.yaml")
    logs = [
        load_mrclam(p, r, max_period=ds.max_period, odometry_delay=ds.odometry_delay,
                    odometry_scale=list(ds.odometry_scale), odometry_turn_slowdown=ds.odometry_turn_slowdown,
                    odometry_drift=ds.odometry_drift, initial_pose_std=list(ds.initial_pose_std),
                    unknown_barcode=ds.unknown_barcode)
        for p, r in roots
    ]  # fmt: skip
    head = " | ".join(f"{p.name.replace('dataset', 'd')} {r}" for p, r in roots)
    out = [f"| probe | {head} | worst | median pose / landmark |", "| --- " * (len(roots) + 3) + "|"]
    for name, ref, scale, bias in PROBES:
        cells = []
        for log in logs:
            noise = dict(RUN4["motion"])
            motion = (
                MotionModel(**noise)
                if ref is None
                else _FloorPerSecond(np.diff(log.step_times), ref, **noise)
            )
            ekf = EKFSLAM(motion, RangeBearingSensor(**RUN4["sensor"]), gate_prob=RUN4["gate_prob"])
            hb = None if bias is None else HeadingBias(*bias)
            with torch.inference_mode():
                m = replay_metrics(log, replay(log, ekf, heading_bias=hb, init_noise_scale=scale))
            cells.append((m["pose_rmse_m"], m["landmark_rmse_m"]))
        c = np.array(cells)
        out.append(
            f"| {name} | " + " | ".join(f"{a:.3f} / {b:.3f}" for a, b in cells)
            + f" | {c.max():.3f} | {np.median(c[:, 0]):.3f} / {np.median(c[:, 1]):.3f} |"
        )  # fmt: skip
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", type=Path, default=SHARED, help="folder holding dataset6/, dataset7/")
    ap.add_argument("--estimates", type=Path, nargs="*", default=[], help="replay run directories")
    ap.add_argument("--probes", action="store_true", help="only the table of the probes of what is left")
    a = ap.parse_args()
    roots = [(a.root / d, r) for d, r in LOGS]
    missing = [str(p) for p, _ in roots if not p.is_dir()]
    if missing:
        raise SystemExit(f"error: --root: dataset folder not found: {missing[0]}")
    if a.probes:
        print("Probes of what is left (docs/replay.md):\n\n" + probes(roots) + "\n")
        return
    print("Execution model fitted per log:\n\n" + fits(roots) + "\n")
    print("Commanded -> executed, the commands held longest (all five logs):\n\n" + commands(roots) + "\n")
    print("Readings against Vicon:\n\n" + readings(roots) + "\n")
    print("The range distortion:\n\n" + ranges(roots) + "\n")
    print("First landmark sightings:\n\n" + first_sightings(roots) + "\n")
    if a.estimates:
        print("Map rotation of the estimates:\n\n" + rotations(a.estimates) + "\n")


if __name__ == "__main__":
    main()
