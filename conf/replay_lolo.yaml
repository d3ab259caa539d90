# Leave-one-log-out choice of the MRCLAM replay settings (train/replay_lolo.py; protocol: docs/replay.md).
#   python train/replay_lolo.py
defaults:
  - replay_lolo_schema
  - _self_

logs:  # the five shared logs; relative paths against the launch directory (the repository root)
  - {path: ../shared/data/mrclam/dataset6, robot: Robot1}
  - {path: ../shared/data/mrclam/dataset6, robot: Robot2}
  - {path: ../shared/data/mrclam/dataset6, robot: Robot4}
  - {path: ../shared/data/mrclam/dataset7, robot: Robot1}
  - {path: ../shared/data/mrclam/dataset7, robot: Robot3}
stage1: 256      # (512 registered, 256 by amendment 1 of docs/replay.md) random candidates from torchslam.replay_tuning.SEARCH_SPACE, scored on every log
neighbours: 32   # (64 registered, 32 by amendment 1) stage 2: perturbations around each fold's stage-1 winner
seed: 0
chunk: 64        # filters per batched replay
workers: 2       # processes sharing the batched replays (the results do not depend on chunk or workers)
check: 16        # (32 registered, 16 by amendment 1) perturbations of the chosen defaults (x/÷ up to 1.2) scored on every log
initial_pose_std: [0.01, 0.01, 0.01]  # [m, m, rad], as in conf/dataset/mrclam.yaml
unknown_barcode: skip
num_threads: 1

hydra:
  run:
    dir: logs/replay_lolo/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
