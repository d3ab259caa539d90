# Replay of a recorded log through EKF-SLAM (known data association); schema: torchslam/config/replay.py.
#   python train/replay.py dataset=mrclam dataset.path=<dir> dataset.robot=Robot1
#   python train/replay.py dataset=npz dataset.path=<file.npz>
#   python train/replay.py estimator=gtsam          # the batch smoother (GTSAM extra), the accuracy reference
# Writes metrics.json, estimate.npz, the TUM trajectories (estimate.txt, groundtruth.txt, dead_reckoning.txt)
# and replay.png to the run directory.
defaults:
  - replay_schema
  - dataset: mrclam
  - _self_

estimator: ekf  # ekf (the filter) or gtsam (batch smoother over the whole log: torchslam/smoother.py)
smoother:  # estimator=gtsam only
  optimizer: lm  # lm (Levenberg-Marquardt from the EKF's trajectory and map) or isam2 (incremental)
  lateral_std: 0.001  # [m] per step: sideways std of the between factors (the odometry model has none)
  max_iterations: 100
  marginals: true  # pose covariances, for pose_nees_mean
  readings: kept  # kept (the readings the filter did not gate: the same data as the filter) or all
  heading_bias: true  # the filter's heading-rate bias state (dataset.heading_bias) in the graph too; LM only (isam2: false)
gate_prob: 0.999  # chi-square innovation gate probability (MRCLAM: docs/replay.md, "MRCLAM defaults"); null disables gating
# the filter's two options (heading_bias, init_noise_scale) are dataset keys: conf/dataset/mrclam.yaml
dtype: float64
num_threads: 1
plot: true

hydra:
  run:
    dir: logs/replay/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: logs/replay_multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
