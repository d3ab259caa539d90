# Leave-one-log-out choice of the MRCLAM replay settings (train/replay_lolo.py; docs/replay.md, "MRCLAM defaults").
# protocol=search: each fold fits the odometry model on its training logs and searches the noise values
# (the record: docs/research/2026-12-17-replay-lolo.md); protocol=nested: docs/research/2026-12-21-nested-lolo.md;
# protocol=nested_inner: docs/research/2026-12-25-nested-lolo-inner.md.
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
stage1: 256      # random candidates from torchslam.replay_tuning.SEARCH_SPACE; every fold scores them on every log (the size the search ran at: docs/research/2026-12-17-replay-lolo.md)
neighbours: 32   # stage 2: perturbations around each fold's stage-1 winner
seed: 0
chunk: 256       # filters per batched replay (one batch per log and fold: the cost is mostly per step, not per filter; 256 take 1.4 x the time of 128)
workers: 1       # processes sharing the batched replays (the results do not depend on chunk or workers)
check: 16        # perturbations of the chosen defaults (x/÷ up to 1.2) scored on every log
initial_pose_std: [0.01, 0.01, 0.01]  # [m, m, rad], as in conf/dataset/mrclam.yaml
unknown_barcode: skip
fit_range: false  # true: each fold also fits the cameras' range distortion on its training logs
num_threads: 1
protocol: search  # search (the noise search of docs/research/2026-12-17-replay-lolo.md), nested (structure and values chosen in each fold: docs/research/2026-12-21-nested-lolo.md) or nested_inner (each fold's objective by an inner leave-one-log-out: docs/research/2026-12-25-nested-lolo-inner.md)
tie_break: simpler  # protocol=nested_inner: among candidates tied within noise, simpler (the simpler structure: the registration's rule) or recovery (the lost-lock rule on first: docs/research/2026-12-25-replay-safety-rule.md)
groups: inner  # protocol=nested_inner: the candidates, inner (docs/research/2026-12-25-nested-lolo-inner.md) or inner_additive (with the additive error under every fitted execution level: docs/research/2026-12-25-replay-additive-fitted.md)

hydra:
  run:
    dir: logs/replay_lolo/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
