"""Replay a recorded log through EKF-SLAM and score it against ground truth.

    python train/replay.py dataset=mrclam dataset.path=<dir> dataset.robot=Robot1
    python train/replay.py dataset=npz dataset.path=<file.npz> [gate_prob=0.999]
    python train/replay.py estimator=gtsam      # the batch smoother (GTSAM extra): the accuracy reference

Reads top to bottom: config -> load the log -> build the filter -> replay -> metrics and files. Writes to
the Hydra run directory (``logs/replay/<date>_<time>`` unless ``hydra.run.dir=...``):

- ``metrics.json``: errors against ground truth, bookkeeping, the noise values used, run times;
- ``estimate.npz``: ``final_mean (3 + 2L,)``, ``final_cov (3 + 2L, 3 + 2L)`` (state ``[x, y, theta]`` then
  landmarks by ascending id), ``landmark_ids (L,)``, ``initialized (L,)``, the pose trajectory and more;
- ``estimate.txt``, ``groundtruth.txt``, ``dead_reckoning.txt``: the trajectories in TUM format
  (``timestamp x y z qx qy qz qw``, the log's own time), so that ``evo_ape tum groundtruth.txt estimate.txt``
  scores the estimate;
- ``replay.png`` (``estimator=ekf``): true, estimated and dead-reckoning trajectories with the map.

With ``estimator=gtsam`` the EKF runs first (its trajectory and map start the smoother, its metrics go to
``metrics.json`` under ``ekf``), then :func:`torchslam.replay.smoother.smooth` with the same noise values; the
top-level metrics, ``estimate.txt`` and ``estimate.npz`` are then the smoother's. With
``smoother.optimizer=isam2`` the smoother's online estimate (each pose from the data up to it: what a
causal estimator with the same model could report) is scored too, under ``online`` in ``metrics.json``,
and saved as ``online_poses``.

A malformed log is reported as one line (file and line) on stderr, exit status 2. See docs/replay.md.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import sys
import time
from pathlib import Path

import hydra
import numpy as np
import torch
from hydra.core.hydra_config import HydraConfig
from hydra.utils import to_absolute_path
from omegaconf import DictConfig, OmegaConf

from torchslam.config import build, cli
from torchslam.config.replay import MrclamDatasetConfig, ReplayConfig, register
from torchslam.datasets import LogFormatError, SlamLog, load_mrclam, load_npz_log
from torchslam.datasets.tum import write_tum
from torchslam.replay import GATED, replay, replay_metrics, trajectory_metrics
from torchslam.replay.smoother import OPTIMIZERS, MotionNoise, SensorNoise, gtsam_available, smooth

log = logging.getLogger(__name__)
register()
ESTIMATORS = ("ekf", "gtsam")
SMOOTHER_READINGS = ("kept", "all")  # smoother.readings: those the filter did not gate, or every one
# the EKF's headline metrics, kept under "ekf" in metrics.json when the smoother is the estimator
EKF_KEYS = ("pose_rmse_m", "landmark_rmse_m", "heading_rmse_rad", "pose_nees_mean", "mean_nis",
            "pose_max_error_m", "landmarks_seen", "measurements_gated", "map_rotation_rad",
            "landmark_rmse_aligned_m", "pose_rmse_map_aligned_m", "recovery_triggers", "lost_lock_detections",
            "worse_than_dead_reckoning")  # fmt: skip
# smoother.optimizer=isam2: the pose errors of its online (causal) estimate, kept under "online"
ONLINE_KEYS = ("pose_rmse_m", "heading_rmse_rad", "pose_max_error_m", "pose_rmse_time_weighted_m")


def load_log(cfg: ReplayConfig) -> SlamLog:
    """The dataset adapter named by ``cfg.dataset.name``; relative paths against the launch directory."""
    ds = cfg.dataset
    path = str(Path(to_absolute_path(ds.path)).resolve())
    if ds.name == "mrclam":
        try:
            return load_mrclam(
                path,
                ds.robot,
                max_period=ds.max_period,
                odometry_delay=ds.odometry_delay,
                odometry_scale=list(ds.odometry_scale),
                odometry_turn_slowdown=ds.odometry_turn_slowdown,
                odometry_drift=ds.odometry_drift,
                range_offset=ds.range_offset,
                range_bearing_sq=ds.range_bearing_sq,
                range_max_bearing=ds.range_max_bearing,
                initial_pose_std=list(ds.initial_pose_std),
                unknown_barcode=ds.unknown_barcode,
                clip_to_groundtruth=ds.clip_to_groundtruth,
            )
        except LogFormatError:
            raise  # a malformed file: it names the file and line
        except ValueError as e:  # a bad argument: the loader names its parameter, the error its key
            names = {f.name: f"dataset.{f.name}" for f in dataclasses.fields(MrclamDatasetConfig)}
            with build.keys("dataset", names):
                raise e from None
    if ds.name == "npz":
        return load_npz_log(path)
    raise ValueError(f"dataset.name: expected 'mrclam' or 'npz', got {ds.name!r}")


@hydra.main(version_base="1.3", config_path="../conf", config_name="replay")
def main(cfg: DictConfig) -> None:
    t_start = time.perf_counter()
    out_dir = Path(HydraConfig.get().runtime.output_dir)
    # 1. the config (converted once), the log and the filter with the dataset's noise model; a bad value
    # or a malformed log is one line on stderr (file and line), exit status 2
    with cli.one_line_errors(out_dir):  # a LogFormatError is a ValueError: one line, exit 2
        if OmegaConf.is_missing(cfg.dataset, "path"):
            raise build.ConfigError(
                f"dataset.path: required for dataset={cfg.dataset.name} (a directory or file), got ???"
            )
        c: ReplayConfig = OmegaConf.to_object(cfg)
        dtype = build.dtype(c.dtype)
        build.num_threads(c.num_threads)
        ekf, bias, init_scale = build.replay_filter(c)
        recovery = build.replay_recovery(c)
        hb = c.dataset.heading_bias
        if c.estimator not in ESTIMATORS:
            raise build.ConfigError(
                f"estimator: expected one of {', '.join(ESTIMATORS)}, got {c.estimator!r}"
            )
        if c.estimator == "gtsam":
            if c.smoother.optimizer not in OPTIMIZERS:
                raise build.ConfigError(
                    f"smoother.optimizer: expected one of {', '.join(OPTIMIZERS)}, got {c.smoother.optimizer!r}"
                )
            if c.smoother.readings not in SMOOTHER_READINGS:
                raise build.ConfigError(
                    f"smoother.readings: expected one of {', '.join(SMOOTHER_READINGS)}, got {c.smoother.readings!r}"
                )
            if not c.smoother.lateral_std > 0:
                raise build.ConfigError(
                    f"smoother.lateral_std: must be > 0 [m], got {c.smoother.lateral_std}"
                )
            if bias is not None and c.smoother.heading_bias and c.smoother.optimizer != "lm":
                raise build.ConfigError(
                    "smoother.heading_bias: the bias state needs smoother.optimizer=lm, got "
                    f"{c.smoother.optimizer!r} (smoother.heading_bias=false smooths without it)"
                )
            if not gtsam_available():
                raise build.ConfigError("estimator=gtsam: GTSAM is not installed (pip install -e '.[gtsam]')")
        data = load_log(c)
        if bias is not None and data.step_times is None:
            raise build.ConfigError(
                "dataset.heading_bias.initial_std: the bias is per second and the log has no step_times, "
                f"got {hb.initial_std}"
            )
    t_loaded = time.perf_counter()

    # 3. replay (the filter), then with estimator=gtsam the smoother from the filter's trajectory and map
    with torch.inference_mode():
        result = replay(
            data, ekf, heading_bias=bias, init_noise_scale=init_scale, recovery=recovery, dtype=dtype
        )
    t_replayed = time.perf_counter()
    metrics = replay_metrics(data, result)
    if result.heading_bias is not None:
        metrics["heading_bias_final"] = float(result.heading_bias[-1, 0])  # [rad/s]
        metrics["heading_bias_final_std"] = float(result.heading_bias[-1, 1])
    if result.turn_scale is not None:
        metrics["turn_scale_final"] = float(result.turn_scale[-1, 0])  # the logged turn's relative error
        metrics["turn_scale_final_std"] = float(result.turn_scale[-1, 1])
    poses = result.poses.cpu().numpy()
    if c.estimator == "gtsam":
        seen = result.final.initialized[0].cpu().numpy()
        keep = None if c.smoother.readings == "all" else result.status.cpu().numpy() != GATED
        sm_bias = bias is not None and c.smoother.heading_bias  # the filter's bias state in the graph too
        if sm_bias and bias.turn_scale_std is not None:  # the smoother's graph has no turn-scale state
            log.info("smoother: the heading-rate bias state only (the graph has no turn-scale state)")
            bias = dataclasses.replace(bias, turn_scale_std=None, turn_scale_walk=0.0)
        sm = smooth(
            data,
            MotionNoise(**dataclasses.asdict(c.dataset.motion)),
            SensorNoise(**dataclasses.asdict(c.dataset.sensor)),
            lateral_std=c.smoother.lateral_std,
            optimizer=c.smoother.optimizer,
            initial_poses=poses,
            initial_landmarks=np.where(seen[:, None], result.final.landmarks[0].cpu().numpy(), np.nan),
            max_iterations=c.smoother.max_iterations,
            marginals=c.smoother.marginals,
            readings=keep,
            heading_bias=bias if sm_bias else None,
            initial_bias=result.heading_bias[:, 0].cpu().numpy() if sm_bias else None,
        )
        ekf_metrics, poses = metrics, sm.poses
        metrics = {
            "steps": data.num_steps,
            "measurements": data.num_measurements,
            "landmarks_total": data.num_landmarks,
            "landmarks_seen": int(sm.seen.sum()),
            **trajectory_metrics(
                data,
                poses=sm.poses,
                pose_covs=sm.pose_covs,
                landmarks=sm.landmarks,
                seen=sm.seen,
                dead_reckoning=result.dead_reckoning.cpu().numpy(),
            ),
            "ekf": {k: ekf_metrics[k] for k in EKF_KEYS if k in ekf_metrics},
            "smoother": {
                **dataclasses.asdict(c.smoother),
                "readings_used": data.num_measurements if keep is None else int(keep.sum()),
                "heading_bias_state": sm_bias,
                "turn_scale_state": False,  # the filter's turn-scale state is not in the graph
                "initial_error": sm.initial_error,
                "final_error": sm.final_error,
                "iterations": sm.iterations,
                "time_s": time.perf_counter() - t_replayed,
            },
        }
        if sm.online_poses is not None:  # iSAM2: the causal estimate at each step (torchslam.replay.smoother)
            online = trajectory_metrics(
                data, poses=sm.online_poses, pose_covs=None, landmarks=sm.landmarks, seen=sm.seen
            )
            metrics["online"] = {k: v for k, v in online.items() if k in ONLINE_KEYS}

    # 4. metrics and files
    metrics.update(
        estimator=c.estimator,
        dataset=c.dataset.name,
        log=data.info,
        noise={
            "motion": dataclasses.asdict(c.dataset.motion),
            "sensor": dataclasses.asdict(c.dataset.sensor),
        },
        gate_prob=c.gate_prob,
        heading_bias=dataclasses.asdict(c.dataset.heading_bias),
        recovery=dataclasses.asdict(c.dataset.recovery),
        init_noise_scale=c.dataset.init_noise_scale,
        error=c.dataset.error,
        retraction=c.dataset.retraction,
        update_iterations=c.dataset.update_iterations,
        dtype=c.dtype,
        load_time_s=t_loaded - t_start,
        replay_time_s=t_replayed - t_loaded,
    )
    # the trajectories in TUM format, at the log's own times (step index where it has none)
    times = data.step_times if data.step_times is not None else np.arange(data.num_steps + 1, dtype=float)
    times = times + float(data.info.get("t0", 0.0))
    write_tum(out_dir / "estimate.txt", times, poses, header=f"{c.estimator} estimate of {data.source}")
    write_tum(
        out_dir / "dead_reckoning.txt", times, result.dead_reckoning.cpu().numpy(), header="dead reckoning"
    )
    if data.true_poses is not None:
        write_tum(
            out_dir / "groundtruth.txt", times, data.true_poses, header=f"ground truth of {data.source}"
        )
    final = result.final
    arrays = {
        "final_mean": final.mean[0].cpu().numpy(),
        "final_cov": final.cov[0].cpu().numpy(),
        "landmark_ids": data.landmark_ids,
        "initialized": final.initialized[0].cpu().numpy(),
        "poses": result.poses.cpu().numpy(),
        "pose_covs": result.pose_covs.cpu().numpy(),
        "dead_reckoning": result.dead_reckoning.cpu().numpy(),
        "nis": result.nis.cpu().numpy(),
        "status": result.status.cpu().numpy(),
        "recoveries": result.recoveries.cpu().numpy(),  # (T + 1,) lost-lock recoveries per step
        "lost_lock": result.lost_lock.cpu().numpy(),  # (T + 1,) lost-lock detections per step
    }
    if result.heading_bias is not None:
        arrays["heading_bias"] = result.heading_bias.cpu().numpy()  # (T + 1, 2) mean, std [rad/s]
    if result.turn_scale is not None:
        arrays["turn_scale"] = result.turn_scale.cpu().numpy()  # (T + 1, 2) mean, std
    if c.estimator == "gtsam":  # the smoother's trajectory and map; the filter's under ekf_
        arrays = {f"ekf_{k}": v for k, v in arrays.items() if k != "landmark_ids"}
        arrays.update(
            landmark_ids=data.landmark_ids,
            poses=sm.poses,
            landmarks=sm.landmarks,
            initialized=sm.seen,
            dead_reckoning=result.dead_reckoning.cpu().numpy(),
        )
        if sm.pose_covs is not None:
            arrays["pose_covs"] = sm.pose_covs
        if sm.online_poses is not None:
            arrays["online_poses"] = sm.online_poses
        if sm.heading_bias is not None:
            arrays["heading_bias"] = sm.heading_bias  # (T + 1,) the smoothed bias [rad/s]; the filter's: ekf_
    for key in ("step_times", "true_poses", "true_landmarks"):
        if getattr(data, key) is not None:
            arrays[key] = getattr(data, key)
    np.savez(out_dir / "estimate.npz", **arrays)
    if c.plot and c.estimator == "ekf":
        from torchslam.plotting.replay import plot_replay  # matplotlib only when a figure is wanted

        title = f"{c.dataset.name}: {Path(data.source).name}" + (
            f" {c.dataset.robot}" if c.dataset.name == "mrclam" else ""
        )
        plot_replay(data, result, title=title).savefig(out_dir / "replay.png", dpi=150)
    metrics["wall_time_s"] = time.perf_counter() - t_start
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")

    log.info(summary_line(metrics, out_dir))


def summary_line(metrics: dict, out_dir: Path) -> str:
    """The run's one-line summary: errors, the filter's gated readings and lost-lock triggers, and a
    warning when the estimate is worse than dead reckoning (with ground truth)."""
    ekf = metrics.get("ekf", metrics)  # estimator=gtsam: the filter's own under "ekf"
    errors = ", ".join(
        f"{k}={metrics[k]:.3f}"
        for k in ("pose_rmse_m", "landmark_rmse_m", "dead_reckoning_pose_rmse_m")
        if metrics.get(k) is not None
    )
    line = (
        f"replayed {metrics['steps']} steps, {metrics['measurements']} readings, "
        f"{metrics['landmarks_seen']}/{metrics['landmarks_total']} landmarks seen in "
        f"{metrics['wall_time_s']:.1f} s: {errors or 'no ground truth'}; "
        f"gated={ekf.get('measurements_gated', 0)}, lost_lock={ekf.get('lost_lock_detections', 0)}, "
        f"recoveries={ekf.get('recovery_triggers', 0)}"
    )
    unrecovered = ekf.get("lost_lock_detections", 0) - ekf.get("recovery_triggers", 0)
    if unrecovered > 0:
        line += (
            f"; WARNING: the filter lost lock {unrecovered} times without recovery "
            "(dataset.recovery.gated_run=10 turns the recovery on)"
        )
    pose, dead = metrics.get("pose_rmse_m"), metrics.get("dead_reckoning_pose_rmse_m")
    if pose is not None and dead is not None and pose > dead:
        line += f"; WARNING: pose RMSE {pose:.3f} m is worse than dead reckoning's {dead:.3f} m"
    return f"{line} -> {out_dir}"


if __name__ == "__main__":
    cli.refuse_bad_choices(sys.argv[1:], Path(__file__).resolve().parents[1] / "conf", "replay")
    main()
