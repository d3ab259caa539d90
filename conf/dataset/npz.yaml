# Generic .npz log (format: docs/datasets.md, torchslam/datasets/npzlog.py). Pass the file:
#   python train/replay.py dataset=npz dataset.path=my_robot.npz dataset.motion.sigma_trans=0.1 ...
# The noise values below are generic starting points: set them for your robot and control period.
defaults:
  - /schema/dataset/npz@_here_
name: npz
path: ???
motion:
  sigma_trans: 0.1  # [m/m]
  sigma_theta: 0.1  # [rad/rad]
  floor_trans: 0.002  # [m] per control step
  floor_theta: 0.005  # [rad] per control step
sensor:
  sigma_range: 0.1  # [m]
  sigma_bearing: 0.03  # [rad]
