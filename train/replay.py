"""Replay a recorded log through EKF-SLAM and score it against ground truth.

    python train/replay.py dataset=mrclam dataset.path=<dir> dataset.robot=Robot1
    python train/replay.py dataset=npz dataset.path=<file.npz> [gate_prob=0.999]

Reads top to bottom: config -> load the log -> build the filter -> replay -> metrics and files. Writes to
the Hydra run directory (``logs/replay/<date>_<time>`` unless ``hydra.run.dir=...``):

- ``metrics.json``: errors against ground truth, bookkeeping, the noise values used, run times;
- ``estimate.npz``: ``final_mean (3 + 2L,)``, ``final_cov (3 + 2L, 3 + 2L)`` (state ``[x, y, theta]`` then
  landmarks by ascending id), ``landmark_ids (L,)``, ``initialized (L,)``, the pose trajectory and more;
- ``replay.png``: true, estimated and dead-reckoning trajectories with the map.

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

from torchslam import EKFSLAM
from torchslam.config import build
from torchslam.config.replay import ReplayConfig, register
from torchslam.datasets import SlamLog, load_mrclam, load_npz_log
from torchslam.replay import replay, replay_metrics

log = logging.getLogger(__name__)
register()


def load_log(cfg: ReplayConfig) -> SlamLog:
    """The dataset adapter named by ``cfg.dataset.name``; relative paths against the launch directory."""
    ds = cfg.dataset
    path = str(Path(to_absolute_path(ds.path)).resolve())
    if ds.name == "mrclam":
        return load_mrclam(
            path,
            ds.robot,
            max_period=ds.max_period,
            odometry_delay=ds.odometry_delay,
            odometry_scale=list(ds.odometry_scale),
            initial_pose_std=list(ds.initial_pose_std),
            unknown_barcode=ds.unknown_barcode,
            clip_to_groundtruth=ds.clip_to_groundtruth,
        )
    if ds.name == "npz":
        return load_npz_log(path)
    raise ValueError(f"dataset.name: expected 'mrclam' or 'npz', got {ds.name!r}")


@hydra.main(version_base="1.3", config_path="../conf", config_name="replay")
def main(cfg: DictConfig) -> None:
    t_start = time.perf_counter()
    out_dir = Path(HydraConfig.get().runtime.output_dir)
    # 1. the config (converted once), the log and the filter with the dataset's noise model; a bad value
    # or a malformed log is one line on stderr (file and line), exit status 2
    with build.one_line_errors(out_dir):  # a LogFormatError is a ValueError: one line, exit 2
        if OmegaConf.is_missing(cfg.dataset, "path"):
            raise build.ConfigError(
                f"dataset.path: required for dataset={cfg.dataset.name} (a directory or file), got ???"
            )
        c: ReplayConfig = OmegaConf.to_object(cfg)
        dtype = build.dtype(c.dtype)
        build.num_threads(c.num_threads)
        motion = build.motion_model(c.dataset.motion, prefix="dataset.motion")
        sensor = build.range_sensor(c.dataset.sensor, prefix="dataset.sensor")
        with build.keys("", {"gate_prob": "gate_prob"}):
            ekf = EKFSLAM(motion, sensor, gate_prob=c.gate_prob)
        data = load_log(c)
    t_loaded = time.perf_counter()

    # 3. replay
    with torch.inference_mode():
        result = replay(data, ekf, dtype=dtype)
    t_replayed = time.perf_counter()

    # 4. metrics and files
    metrics = replay_metrics(data, result)
    metrics.update(
        dataset=c.dataset.name,
        log=data.info,
        noise={
            "motion": dataclasses.asdict(c.dataset.motion),
            "sensor": dataclasses.asdict(c.dataset.sensor),
        },
        gate_prob=c.gate_prob,
        dtype=c.dtype,
        load_time_s=t_loaded - t_start,
        replay_time_s=t_replayed - t_loaded,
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
    }
    for key in ("step_times", "true_poses", "true_landmarks"):
        if getattr(data, key) is not None:
            arrays[key] = getattr(data, key)
    np.savez(out_dir / "estimate.npz", **arrays)
    if c.plot:
        from torchslam.plotting.replay import plot_replay  # matplotlib only when a figure is wanted

        title = f"{c.dataset.name}: {Path(data.source).name}" + (
            f" {c.dataset.robot}" if c.dataset.name == "mrclam" else ""
        )
        plot_replay(data, result, title=title).savefig(out_dir / "replay.png", dpi=150)
    metrics["wall_time_s"] = time.perf_counter() - t_start
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")

    summary = ", ".join(
        f"{k}={metrics[k]:.3f}"
        for k in ("pose_rmse_m", "landmark_rmse_m", "dead_reckoning_pose_rmse_m")
        if metrics.get(k) is not None
    )
    log.info(
        "replayed %d steps, %d readings, %d/%d landmarks seen in %.1f s: %s -> %s",
        metrics["steps"],
        metrics["measurements"],
        metrics["landmarks_seen"],
        metrics["landmarks_total"],
        metrics["wall_time_s"],
        summary or "no ground truth",
        out_dir,
    )


if __name__ == "__main__":
    build.refuse_bad_choices(sys.argv[1:], Path(__file__).resolve().parents[1] / "conf")
    main()
