# UTIAS MRCLAM dataset (Leung et al., IJRR 2011), one robot. One set of settings for every log: chosen by
# leave-one-log-out over the five shared logs (train/replay_lolo.py; protocol, results and the reason for
# each value: docs/replay.md).
#   python train/replay.py dataset=mrclam dataset.path=<dir> dataset.robot=Robot1
defaults:
  - /schema/dataset/mrclam@_here_
name: mrclam
path: ../shared/data/mrclam/dataset6  # relative paths: against the launch directory (the repository root)
robot: Robot1
max_period: 0.1  # [s] longest control period (chosen from 0.1, 0.2); steps also end at every measurement time
odometry_delay: 0.1  # [s] logged (commanded) velocities reach the wheels later (chosen from 0.1, 0.2, 0.3)
odometry_scale: [0.92, 0.85]  # on the logged (v, omega): the robots cover less distance and turn less than logged
initial_pose_std: [0.01, 0.01, 0.01]  # [m, m, rad] around the ground truth at the first step (fixed)
unknown_barcode: skip  # misread barcodes (dataset 6 Robot1 line 1098, Robot4, dataset 7 Robot3); "error" refuses
clip_to_groundtruth: true
motion:  # std = sigma * |command| + floor, per control step (<= 0.1 s); chosen by leave-one-log-out
  sigma_trans: 0.033  # [m/m]
  sigma_theta: 0.25  # [rad/rad]
  floor_trans: 0.00041  # [m] per step
  floor_theta: 0.022  # [rad] per step
sensor:  # chosen by leave-one-log-out; ~2x the per-reading residual std (0.12-0.19 m) and ~1x (0.011-0.027 rad)
  sigma_range: 0.24  # [m]
  sigma_bearing: 0.013  # [rad]
