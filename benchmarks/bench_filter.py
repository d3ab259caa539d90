#!/usr/bin/env python
"""EKF-SLAM filter steps per second: the batched filter against a per-filter NumPy loop.

    .venv/bin/python benchmarks/bench_filter.py            # full table, updates docs/performance.md
    .venv/bin/python benchmarks/bench_filter.py --quick    # seconds (CI)

One *filter step* is one predict plus the measurement updates (or initialisations) of the landmarks
visible at that step, for one filter. ``B`` robots drive circles (0.25 m per step, a constant turn of
0.05-0.15 rad per step, noisy odometry) among ``L`` landmarks; the pre-calibration world's odometry
noise and sensor (the ``short_range`` groups: 6 m range, constant range noise, omnidirectional; pinned,
since the NumPy loop below models constant range noise only, and the table in ``docs/performance.md`` was
measured in it; docs/calibration.md) sees

* ``sparse``: landmarks uniform over the paper's 35 x 35 m world (about one landmark in view at L = 10),
* ``dense``: landmarks uniform over 15 x 15 m (several in view at every step).

The truth (odometry, measurements, visibility) is generated outside the timed region; only the filter
(``EKFSLAM.step``, i.e. predict + update, under ``torch.no_grad``) is timed. The comparison is the same
work written as a typical user would write it: one filter at a time in NumPy, dense ``(d, d)``
Jacobians, ``np.linalg.inv`` of the innovation covariance and the textbook Joseph-form update per
visible landmark (Thrun et al., Probabilistic Robotics, Table 10.1 with the paper's odometry model). It
runs on at most ``--loop-filters`` filters and is reported per filter step; both are measured side by
side for every row. Before timing, the two are checked to give the same beliefs on a small case.
"""

from __future__ import annotations

import inspect
import math
import os
import time

import common
import numpy as np
import torch

from torchslam import EKFSLAM, Belief, MotionModel, RangeBearingSensor, initial_belief
from torchslam.config import build
from torchslam.config.sim import FilterConfig

SETTINGS = {"sparse": 35.0, "dense": 15.0}  # [m] side of the square the landmarks are drawn from
STEP_LENGTH = 0.25  # [m] per control step (controller.speed * controller.dt of the short_range world)


# scenario -----------------------------------------------------------------------------------------------
class Drive:
    """``B`` robots driving circles among ``L`` landmarks; :meth:`next` yields one step of truth."""

    def __init__(
        self, B: int, L: int, size: float, motion: MotionModel, sensor: RangeBearingSensor, seed: int
    ):
        self.g = torch.Generator().manual_seed(seed)
        g, f64 = self.g, torch.float64
        self.motion, self.sensor = motion, sensor
        self.landmarks = size * torch.rand(B, L, 2, generator=g, dtype=f64)
        xy = 2.0 + (size - 4.0) * torch.rand(B, 2, generator=g, dtype=f64)
        th = math.pi * (2.0 * torch.rand(B, 1, generator=g, dtype=f64) - 1.0)
        self.pose = torch.cat((xy, th), -1)
        sign = torch.where(torch.rand(B, generator=g, dtype=f64) < 0.5, -1.0, 1.0)
        turn = sign * (0.05 + 0.1 * torch.rand(B, generator=g, dtype=f64))  # [rad] per step
        self.control = torch.stack((torch.full_like(turn, STEP_LENGTH), turn), -1)

    def next(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(B, 2)`` commanded odometry, ``(B, L, 2)`` measurements, ``(B, L)`` visibility (float64)."""
        B, L = self.landmarks.shape[:2]
        eps_m = torch.randn(B, 2, generator=self.g, dtype=torch.float64)
        eps_z = torch.randn(B, L, 2, generator=self.g, dtype=torch.float64)
        self.pose, _ = self.motion.sample(self.pose, self.control, eps_m)
        z = self.sensor.sample(self.pose, self.landmarks, eps_z)
        return self.control, z, self.sensor.visible(self.pose, self.landmarks)


def models() -> tuple[MotionModel, RangeBearingSensor, torch.Tensor]:
    """The pre-calibration world's noise and sensor (``conf/{noise,sensor}/short_range.yaml``: constant
    range noise, which the NumPy loop's fixed ``R`` assumes) and the initial pose covariance."""
    w = common.world("short_range")
    n, s = w["noise"], w["sensor"]
    assert s.noise_model == "constant"
    motion = MotionModel(n.sigma_trans, n.sigma_theta, n.floor_trans, n.floor_theta)
    sensor = RangeBearingSensor(s.sigma_range, s.sigma_bearing, s.max_range, s.fov, s.min_range)
    return motion, sensor, build.pose_cov(FilterConfig())


# the per-filter NumPy loop a user would write -----------------------------------------------------------
def wrap(a):
    return math.atan2(math.sin(a), math.cos(a))


def numpy_filter_step(mu, S, init, u, z, vis, R, sigma, floor):
    """One predict + sequential textbook updates for one filter (dense matrices, in place on ``init``).

    ``mu (d,)``, ``S (d, d)``, ``init (L,)`` bool, ``u (2,)``, ``z (L, 2)``, ``vis (L,)`` bool.
    """
    d = mu.shape[0]
    L = (d - 3) // 2
    dt = mu.dtype
    # predict: mu' = g(mu, u), S' = G S G^T + Fx^T V M V^T Fx
    th = mu[2]
    c, s = math.cos(th), math.sin(th)
    Fx = np.hstack((np.eye(3, dtype=dt), np.zeros((3, 2 * L), dtype=dt)))
    jG = np.array([[0.0, 0.0, -u[0] * s], [0.0, 0.0, u[0] * c], [0.0, 0.0, 0.0]], dtype=dt)
    G = np.eye(d, dtype=dt) + Fx.T @ jG @ Fx
    V = np.array([[c, 0.0], [s, 0.0], [0.0, 1.0]], dtype=dt)
    M = np.diag((sigma * np.abs(u) + floor) ** 2).astype(dt)
    mu = mu.copy()
    mu[0] += u[0] * c
    mu[1] += u[0] * s
    mu[2] = wrap(th + u[1])
    S = G @ S @ G.T + Fx.T @ (V @ M @ V.T) @ Fx
    # update, one visible landmark at a time
    for j in range(L):
        if not vis[j]:
            continue
        i = 3 + 2 * j
        if not init[j]:  # initialise from the inverse sensor model, with the full cross-covariance
            r, b = z[j]
            ang = mu[2] + b
            ca, sa = math.cos(ang), math.sin(ang)
            mu[i] = mu[0] + r * ca
            mu[i + 1] = mu[1] + r * sa
            Gx = np.array([[1.0, 0.0, -r * sa], [0.0, 1.0, r * ca]], dtype=dt)
            Gz = np.array([[ca, -r * sa], [sa, r * ca]], dtype=dt)
            rows = Gx @ S[:3, :]
            S[i : i + 2, :] = rows
            S[:, i : i + 2] = rows.T
            Smm = Gx @ S[:3, :3] @ Gx.T + Gz @ R @ Gz.T
            S[i : i + 2, i : i + 2] = 0.5 * (Smm + Smm.T)
            init[j] = True
            continue
        delta = mu[i : i + 2] - mu[:2]
        q = max(float(delta @ delta), 1e-12)
        r = math.sqrt(q)
        zhat = np.array([r, wrap(math.atan2(delta[1], delta[0]) - mu[2])], dtype=dt)
        H = np.zeros((2, d), dtype=dt)
        H[:, :3] = [[-delta[0] / r, -delta[1] / r, 0.0], [delta[1] / q, -delta[0] / q, -1.0]]
        H[:, i : i + 2] = [[delta[0] / r, delta[1] / r], [-delta[1] / q, delta[0] / q]]
        Sin = H @ S @ H.T + R
        K = S @ H.T @ np.linalg.inv(Sin)
        nu = z[j] - zhat
        nu[1] = wrap(nu[1])
        mu = mu + K @ nu
        IKH = np.eye(d, dtype=dt) - K @ H
        S = IKH @ S @ IKH.T + K @ R @ K.T
        S = 0.5 * (S + S.T)
    mu[2] = wrap(mu[2])
    return mu, S


def numpy_run(bel: Belief, steps: list, R: np.ndarray, sigma: np.ndarray, floor: np.ndarray):
    """Every filter of ``bel`` through ``steps`` (numpy tuples), one filter at a time; returns the
    final means, covariances and masks and the seconds spent filtering."""
    means, covs, inits = bel.mean.numpy().copy(), bel.cov.numpy().copy(), bel.initialized.numpy().copy()
    t0 = time.perf_counter()
    for b in range(means.shape[0]):
        mu, S, init = means[b], covs[b], inits[b]
        for u, z, vis in steps:
            mu, S = numpy_filter_step(mu, S, init, u[b], z[b], vis[b], R, sigma, floor)
        means[b], covs[b] = mu, S
    return means, covs, inits, time.perf_counter() - t0


def numpy_params(motion: MotionModel, sensor: RangeBearingSensor, dtype: torch.dtype):
    R = sensor.noise_cov(torch.zeros((), dtype=dtype)).numpy()
    sigma = torch.stack((motion.sigma_trans, motion.sigma_theta)).to(dtype).numpy()
    floor = torch.stack((motion.floor_trans, motion.floor_theta)).to(dtype).numpy()
    return R, sigma, floor


def start_belief(drive: Drive, L: int, P0: torch.Tensor, dtype: torch.dtype, device: str) -> Belief:
    bel = initial_belief(drive.pose.clone(), P0, L)
    return Belief(bel.mean.to(device, dtype), bel.cov.to(device, dtype), bel.initialized.to(device))


def check_equal(ekf: EKFSLAM, motion, sensor, P0) -> float:
    """Batched filter == NumPy loop on 6 filters, L = 10, 60 steps, dense map, float64 (asserted)."""
    L, steps = 10, 60
    drive = Drive(6, L, SETTINGS["dense"], motion, sensor, seed=123)
    bel = start_belief(drive, L, P0, torch.float64, "cpu")
    rec = []
    with torch.no_grad():
        out = bel
        for _ in range(steps):
            u, z, vis = drive.next()
            rec.append((u.numpy(), z.numpy(), vis.numpy()))
            out, _ = ekf.step(out, u, z, vis)
    means, covs, inits, _ = numpy_run(bel, rec, *numpy_params(motion, sensor, torch.float64))
    assert inits.sum() > 0 and (inits == out.initialized.numpy()).all(), "landmark masks differ"
    np.testing.assert_allclose(out.mean.numpy(), means, rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(out.cov.numpy(), covs, rtol=1e-6, atol=1e-10)
    return float(np.abs(out.cov.numpy() - covs).max())


# measurement --------------------------------------------------------------------------------------------
def predict_in_place(ekf: EKFSLAM) -> bool:
    """Whether this version of ``EKFSLAM.predict`` can update a belief it is handed in place."""
    return "overwrite" in inspect.signature(ekf.predict).parameters


def step_in_place(ekf: EKFSLAM) -> bool:
    """Whether this version of ``EKFSLAM.step`` can update a belief it is handed in place (and, with the
    compiled backend, runs the fused predict + update kernel)."""
    return "overwrite" in inspect.signature(ekf.step).parameters


def bench_batched(
    ekf, motion, sensor, P0, *, B, L, size, dtype, device, min_time, min_steps, max_steps, in_place
):
    """Filter steps per second of the batched filter, mean visible landmarks per filter step, steps timed
    and mean initialised landmarks per filter over the timed steps (the compiled step skips the others).

    ``in_place``: ``step(..., overwrite=True)`` on a belief this loop owns (what ``Simulator.leg`` does; the
    fused compiled step where it applies), or ``predict(..., overwrite=True)`` + ``update(...,
    overwrite=True)`` in versions whose ``step`` has no ``overwrite``; otherwise ``EKFSLAM.step`` (predict
    returns a fresh copy).
    """
    drive = Drive(B, L, size, motion, sensor, seed=1000 + B + L)
    bel = start_belief(drive, L, P0, dtype, device)
    fused = step_in_place(ekf)

    def step(bel, u, z, vis):
        if in_place and fused:
            return ekf.step(bel, u, z, vis, overwrite=True)
        if in_place:
            return ekf.update(ekf.predict(bel, u, overwrite=True), z, vis, overwrite=True)
        return ekf.step(bel, u, z, vis)

    def data():
        u, z, vis = drive.next()
        return u.to(device, dtype), z.to(device, dtype), vis.to(device)

    timed_s, steps, visible, initialised = 0.0, 0, 0.0, 0.0
    with torch.no_grad():
        bel, _ = step(bel, *data())  # warm-up (first sightings, allocator)
        while steps < max_steps and (steps < min_steps or timed_s < min_time):
            u, z, vis = data()
            if device != "cpu":
                torch.cuda.synchronize()
            t0 = time.perf_counter()
            bel, _ = step(bel, u, z, vis)
            if device != "cpu":
                torch.cuda.synchronize()
            timed_s += time.perf_counter() - t0
            steps += 1
            visible += float(vis.sum()) / B
            initialised += float(bel.initialized.sum()) / B
    assert torch.isfinite(bel.cov).all()
    return B * steps / timed_s, visible / steps, steps, initialised / steps


def bench_loop(motion, sensor, P0, *, n, L, size, dtype, min_time):
    """Filter steps per second of the per-filter NumPy loop on ``n`` filters."""
    drive = Drive(n, L, size, motion, sensor, seed=2000 + n + L)
    bel = start_belief(drive, L, P0, dtype, "cpu")
    params = numpy_params(motion, sensor, dtype)
    with torch.no_grad():
        u, z, vis = drive.next()  # the same warm-up as the batched run
        bel, _ = EKFSLAM(motion, sensor).step(bel, u.to(dtype), z.to(dtype), vis)
    steps, total = 0, 0.0
    while total < min_time or steps == 0:
        rec = []
        for _ in range(5):
            u, z, vis = drive.next()
            rec.append((u.to(dtype).numpy(), z.to(dtype).numpy(), vis.numpy()))
        means, covs, inits, sec = numpy_run(bel, rec, *params)
        bel = Belief(torch.from_numpy(means), torch.from_numpy(covs), torch.from_numpy(inits))
        total += sec
        steps += len(rec)
    return n * steps / total


def main() -> None:
    p = common.parser(__doc__.split("\n")[0])
    p.add_argument("--loop-filters", type=int, default=32, help="filters the NumPy loop runs (max)")
    p.add_argument("--max-gib", type=float, default=4.0, help="skip batches whose working set is larger")
    p.add_argument("--batch", type=int, nargs="+", help="batch sizes B (default 1 .. 100000)")
    p.add_argument("--landmarks", type=int, nargs="+", help="landmark counts L (default 10 30)")
    p.add_argument("--dtypes", nargs="+", choices=["float32", "float64"], help="default both")
    p.add_argument("--maps", nargs="+", choices=list(SETTINGS), help="default sparse dense")
    p.add_argument(
        "--cpp-threads",
        type=int,
        nargs="*",
        default=sorted({1, os.cpu_count() or 1}),
        help="also time the compiled step on these thread counts, B >= 10,000 (default 1 and all cores)",
    )
    args = p.parse_args()
    common.set_threads(args.threads)
    info = common.machine_info(args.threads, args.device)
    motion, sensor, P0 = models()
    # the compiled sequential update (backend="cpp"), where this version has it and it builds; the
    # other columns pin the torch reference
    has_backend = "backend" in inspect.signature(EKFSLAM).parameters
    torch_kw = dict(backend="torch") if has_backend else {}
    ekf = EKFSLAM(motion, sensor, **torch_kw).to(args.device)
    ekf_cpp = None
    if has_backend and args.device == "cpu":
        try:
            ekf_cpp = EKFSLAM(motion, sensor, backend="cpp")
        except RuntimeError as exc:
            print(f"compiled backend unavailable: {exc}")
    in_place = predict_in_place(ekf)
    # the joint (stacked) measurement update, where this version of the library has it
    has_joint = "update" in inspect.signature(EKFSLAM).parameters
    ekf_joint = EKFSLAM(motion, sensor, update="joint", **torch_kw).to(args.device) if has_joint else None

    if args.quick:
        Bs, Ls, dtypes, settings = [1, 100], [10], ["float32"], ["sparse", "dense"]
        min_time, min_steps, max_steps, loop_time = 0.02, 2, 50, 0.02
    else:
        Bs, Ls, dtypes, settings = (
            [1, 100, 1000, 10000, 100000],
            [10, 30],
            ["float32", "float64"],
            list(SETTINGS),
        )
        min_time, min_steps, max_steps, loop_time = 0.25, 2, 400, 0.2
    Bs, Ls = args.batch or Bs, args.landmarks or Ls
    dtypes = [getattr(torch, n) for n in (args.dtypes or dtypes)]
    settings = args.maps or settings

    err = check_equal(EKFSLAM(motion, sensor, **torch_kw), motion, sensor, P0)
    if ekf_cpp is not None:
        err_cpp = check_equal(ekf_cpp, motion, sensor, P0)
        print(f"check: compiled backend == NumPy loop, max |dSigma| {err_cpp:.1e}")
    print(f"check: batched filter == NumPy loop (6 filters, L=10, 60 steps, float64), max |dSigma| {err:.1e}")

    rows, results = [], []
    for setting in settings:
        for L in Ls:
            d = 3 + 2 * L
            for dtype in dtypes:
                item = torch.finfo(dtype).bits // 8
                for B in Bs:
                    name = str(dtype).replace("torch.", "")
                    if 3 * B * d * d * item > args.max_gib * common.GIB:
                        rows.append(
                            [setting, L, name, B, "-", "-", "skipped (working set > --max-gib)"] + ["-"] * 9
                        )
                        continue
                    n_loop = min(B, args.loop_filters)
                    loop = bench_loop(
                        motion,
                        sensor,
                        P0,
                        n=n_loop,
                        L=L,
                        size=SETTINGS[setting],
                        dtype=dtype,
                        min_time=loop_time,
                    )
                    kw = dict(
                        B=B, L=L, size=SETTINGS[setting], dtype=dtype, device=args.device, min_time=min_time,
                        min_steps=min_steps, max_steps=max_steps,
                    )  # fmt: skip
                    rate, vis, steps, n_init = bench_batched(ekf, motion, sensor, P0, in_place=False, **kw)
                    rate_ip = (
                        bench_batched(ekf, motion, sensor, P0, in_place=True, **kw)[0] if in_place else None
                    )
                    rate_joint = (
                        bench_batched(ekf_joint, motion, sensor, P0, in_place=in_place, **kw)[0]
                        if has_joint
                        else None
                    )
                    rate_cpp = (
                        bench_batched(ekf_cpp, motion, sensor, P0, in_place=True, **kw)[0]
                        if ekf_cpp is not None
                        else None
                    )
                    fastest = max(rate, rate_ip or 0.0, rate_cpp or 0.0)
                    results.append(
                        dict(
                            setting=setting,
                            L=L,
                            dtype=name,
                            B=B,
                            rate=fastest,
                            loop=loop,
                            cpp=rate_cpp,
                            init=n_init,
                        )  # fmt: skip
                    )
                    rows.append(
                        [
                            setting,
                            L,
                            name,
                            B,
                            vis,
                            n_init,
                            rate,
                            rate_ip,
                            rate_joint,
                            rate_cpp,
                            loop,
                            rate / loop,
                        ]
                        + [None if rate_ip is None else rate_ip / loop]
                        + [None if rate_joint is None else rate_joint / loop]
                        + [None if rate_cpp is None else rate_cpp / loop, steps]
                    )
                    print(
                        f"  {setting:6s} L={L:2d} {name} B={B:6d}: {rate:12,.0f} filter-steps/s"
                        + ("" if rate_ip is None else f" ({rate_ip:,.0f} in place)")
                        + ("" if rate_joint is None else f", joint {rate_joint:,.0f}")
                        + ("" if rate_cpp is None else f", cpp {rate_cpp:,.0f}")
                        + f", loop {loop:8,.0f}/s, x{fastest / loop:.1f}",
                        flush=True,
                    )
    headers = [
        "map",
        "L",
        "dtype",
        "B",
        "visible / step",
        "initialised / filter",
        "`step` filter-steps/s",
        "in-place filter-steps/s",
        "joint in-place filter-steps/s",
        "cpp in-place filter-steps/s",
        "NumPy loop filter-steps/s",
        "`step` / loop",
        "in place / loop",
        "joint / loop",
        "cpp / loop",
        "steps timed",
    ]
    md = common.print_table("EKF-SLAM filter steps per second", headers, rows)

    # the compiled step on more threads (at::parallel_for over filters), for the large batches; the
    # NumPy loop and the columns above stay on --threads
    thread_rows, multi = [], []
    counts = [n for n in args.cpp_threads if n != args.threads] if ekf_cpp is not None else []
    for r in results:
        if not counts or r["B"] < 10000 or r["cpp"] is None:
            continue
        rates = []
        for n in counts:
            common.set_threads(n)
            kw = dict(
                B=r["B"], L=r["L"], size=SETTINGS[r["setting"]], dtype=getattr(torch, r["dtype"]),
                device=args.device, min_time=min_time, min_steps=min_steps, max_steps=max_steps,
            )  # fmt: skip
            rates.append(bench_batched(ekf_cpp, motion, sensor, P0, in_place=True, **kw)[0])
            multi.append(dict(r, threads=n, rate=rates[-1]))
        common.set_threads(args.threads)
        thread_rows.append(
            [r["setting"], r["L"], r["dtype"], r["B"], r["cpp"], *rates, r["loop"]]
            + [r["cpp"] / r["loop"]]
            + [x / r["loop"] for x in rates]
        )
    md_threads = ""
    if thread_rows:
        th_headers = (
            ["map", "L", "dtype", "B", f"cpp, {args.threads} thread" + ("s" if args.threads > 1 else "")]
            + [f"cpp, {n} threads" for n in counts]
            + ["NumPy loop (1 thread)", f"cpp {args.threads} / loop"]
            + [f"cpp {n} / loop" for n in counts]
        )
        md_threads = common.print_table("compiled step vs threads", th_headers, thread_rows)

    # targets
    big = [r for r in results if r["setting"] == "sparse" and r["L"] == 10 and r["B"] >= 10000]
    ratio = min((r["rate"] / r["loop"] for r in big), default=None)
    dense = [r for r in results if r["setting"] == "dense" and r["L"] == 10 and r["B"] >= 10000]
    ratio_dense = min((r["rate"] / r["loop"] for r in dense), default=None)
    big_multi = [r for r in multi if r["setting"] == "sparse" and r["L"] == 10]
    ratio_multi = min((r["rate"] / r["loop"] for r in big_multi), default=None)
    best_multi = max(big_multi, key=lambda r: r["rate"], default=None)
    l10 = [r for r in results if r["L"] == 10 and r["setting"] == "sparse"]
    best = max(l10, key=lambda r: r["rate"], default=None)
    src = "bench_filter" + (" (--quick)" if args.quick else "")
    targets = [
        [
            "batched filter vs per-filter NumPy loop, L=10, B >= 10,000",
            ">= 50x",
            "not measured"
            if ratio is None
            else f"{ratio:.1f}x (sparse map, {max(r['init'] for r in big):.1f} of 10 landmarks initialised "
            "per filter; lowest over float32/float64 and B = 10^4, 10^5; fastest of `step`, in place and cpp"
            + (
                ""
                if ratio_dense is None
                else f"; dense map, {min(r['init'] for r in dense):.1f} initialised: {ratio_dense:.1f}x"
            )
            + ")",
            common.status(ratio, 50, higher_is_better=True)
            + (
                ""
                if ratio_multi is None
                else f" ({best_multi['threads']} threads: {ratio_multi:.1f}x, "
                + common.status(ratio_multi, 50, higher_is_better=True)
                + ")"
            ),
            src,
        ],
        [
            "stretch: filter-steps/s at L=10",
            ">= 1,000,000",
            ("not measured" if best is None else f"{best['rate']:,.0f} ({best['dtype']}, B={best['B']:,})")
            + (
                ""
                if best_multi is None
                else f"; {best_multi['threads']} threads: {best_multi['rate']:,.0f} "
                f"({best_multi['dtype']}, B={best_multi['B']:,})"
            ),
            common.status(None if best is None else best["rate"], 1e6, higher_is_better=True),
            src,
        ],
    ]
    print("\n" + "\n".join(" | ".join(t) for t in targets))

    if not args.no_write:
        body = (
            "## EKF-SLAM filter throughput (`benchmarks/bench_filter.py`)\n\n"
            + common.info_block(info)
            + "\n\nOne filter step = one predict plus the updates (or initialisations) of the landmarks "
            "visible at that step, per filter; `EKFSLAM.step` (predict + update) under `torch.no_grad`, "
            "truth generated outside the timed region. Robots drive circles (0.25 m/step) with the "
            "pre-calibration world's noise and 6 m omnidirectional sensor (the `short_range` groups, "
            "constant range noise; pinned, [calibration.md](calibration.md)); `sparse`: landmarks uniform over 35 x 35 m "
            "(the paper's world), `dense`: over 15 x 15 m. *`step`*: `EKFSLAM.step` (its predict returns "
            "a fresh copy of the covariance); *in place*: `step(..., overwrite=True)` (predict + update "
            "with `overwrite=True`) on a belief the loop owns, as `Simulator.leg` runs it; "
            '*joint*: the same in place with `EKFSLAM(update="joint")` (all visible, initialised '
            "landmarks of a step in one stacked update); *cpp*: the same in place with "
            '`EKFSLAM(backend="cpp")`, the fused compiled step (prediction and sequential update of each '
            "filter in one pass over its covariance: one C++ loop over filters, torchslam/csrc; the other "
            'columns pin `backend="torch"`). The targets below '
            "use the sequential filter (`step`, in place or cpp, the fastest). "
            "The NumPy loop is the same work one filter at a "
            "time, written as a textbook user would (dense `(d, d)` Jacobians, `np.linalg.inv`, the full "
            f"Joseph form per landmark); it runs on at most {args.loop_filters} filters, right before the "
            "batched run of the same row, and is reported per filter step. The two were asserted to give "
            f"the same beliefs first (6 filters, 60 steps, float64: max covariance difference {err:.1e}).\n\n"
            "Part of the gain is algorithmic, not batching: the library's expanded Joseph update is O(d^2) "
            "per landmark where the textbook dense form is O(d^3), and its predict touches only the pose "
            "rows; at these sizes (d = 23, 63) the loop is dominated by NumPy's per-call overhead "
            "either way.\n\n"
            + md
            + (
                ""
                if not md_threads
                else "\n\nThe compiled step splits the batch over torch's threads (`at::parallel_for`, one "
                "filter per thread at a time, results independent of the thread count). The same rows "
                "on more threads; the NumPy loop is the single-threaded one above:\n\n" + md_threads
            )
        )
        common.write_section(args.out, "bench_filter", body)
        common.update_targets(args.out, targets)


if __name__ == "__main__":
    main()
