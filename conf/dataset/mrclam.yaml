# UTIAS MRCLAM dataset (Leung et al., IJRR 2011), one robot. The defaults suit dataset 6, Robot1; how
# they were chosen (residual statistics against Vicon, then a documented search): docs/replay.md.
#   python train/replay.py dataset=mrclam dataset.path=<dir> dataset.robot=Robot1
defaults:
  - /schema/dataset/mrclam@_here_
name: mrclam
path: ../shared/data/mrclam/dataset6  # relative paths: against the launch directory (the repository root)
robot: Robot1
max_period: 0.2  # [s] longest control period; steps also end at every measurement time
odometry_delay: 0.2  # [s] logged (commanded) velocities reach the wheels ~0.2 s later (vs Vicon rate)
initial_pose_std: [0.01, 0.01, 0.01]  # [m, m, rad] around the ground truth at the first step
unknown_barcode: skip  # dataset 6 Robot1 holds one misread barcode (43, line 1098); "error" refuses it
clip_to_groundtruth: true
motion:  # std = sigma * |command| + floor, per control step (<= 0.2 s)
  sigma_trans: 0.1  # [m/m]
  sigma_theta: 0.06  # [rad/rad]
  floor_trans: 0.0005  # [m] per step
  floor_theta: 0.007  # [rad] per step
sensor:  # ~3x the per-reading residual std (0.12 m, 0.019 rad): consecutive readings share their errors
  sigma_range: 0.4  # [m]
  sigma_bearing: 0.05  # [rad]
