# The pre-registered calibration of the paper-silent world (docs/calibration.md, torchslam/calibration.py;
# the registration: docs/research/2026-12-17-calibration.md).
# Schema: torchslam/config/psdp.py (CalibrateRunConfig: the bounds' config plus `calibrate`).
#   python train/calibrate.py                                    # stage 1: 64 design worlds + 2 anchors
#   python train/calibrate.py calibrate.stage=confirm calibrate.screen_dir=logs/calibrate/<stage-1 run>
#   python train/calibrate.py calibrate.stage=landmarks calibrate.confirm_dir=logs/calibrate/<stage-2 run>
# Every candidate world is the config below with the family's values replaced: the pre-calibration world
# (the short_range groups), whatever the defaults are now.
defaults:
  - calibrate_schema
  - _self_
  - policy: svm
  - world: default
  - noise: short_range
  - sensor: short_range
  - controller: short_range
  - actions: short_range
  - filter: default

num_threads: 1       # per worker process
calibrate:
  stage: screen
  worlds: 64
  design_seed: 20261215
  horizon: 4
  top: 8
  screen_dir: null
  confirm_dir: null
  jobs: 2
  screen: {seed: 2, one_step_states: 96, one_step_draws: 8, multi_step_states: 48, multi_step_draws: 8}
  confirm: {seed: 3, one_step_states: 400, one_step_draws: 16, multi_step_states: 200, multi_step_draws: 8}
  landmarks:         # stage 3: one paper-scale one-step run per level, all scored on the same 10-landmark states
    levels: [5, 10, 20]
    default: 10
    score_landmarks: 10
    seed: 4
    states: 400
    draws: 8
    train: [experiment=paper_one_step]

hydra:
  run:
    dir: logs/calibrate/${now:%Y-%m-%d_%H-%M-%S}_${calibrate.stage}
  job:
    chdir: false
