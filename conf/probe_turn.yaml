# Filter consistency of the hand controller's point turn (train/probe_turn.py); schema: torchslam/config/tools.py.
#   python train/probe_turn.py trials=2000 landmarks=[0,10] angles=[0.3,1,2,3]
defaults:
  - probe_turn_schema
  - _self_
  - world: default
  - noise: default
  - sensor: default
  - controller: default
  - filter: default

trials: 2000               # legs per (landmarks, angle)
landmarks: [0, 10]         # landmark counts
angles: [0.3, 1.0, 2.0, 3.0]  # [rad] the turn before the straight drive
leg: 10.0                  # [m] the straight drive
seed: 1

hydra:
  run:
    dir: logs/probe_turn/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
