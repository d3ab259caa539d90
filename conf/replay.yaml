# Replay of a recorded log through EKF-SLAM (known data association); schema: torchslam/config/replay.py.
#   python train/replay.py dataset=mrclam dataset.path=<dir> dataset.robot=Robot1
#   python train/replay.py dataset=npz dataset.path=<file.npz>
# Writes metrics.json, estimate.npz and replay.png to the run directory.
defaults:
  - replay_schema
  - dataset: mrclam
  - _self_

gate_prob: null  # chi-square innovation gate probability (e.g. 0.999); null disables gating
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
