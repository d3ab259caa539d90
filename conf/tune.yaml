# An Optuna study over the keys of train/psdp.py, train/gradient.py or train/ppo.py (torchslam/tuning.py),
# scored on training-seed validation states only. Schema: torchslam/config/tune.py; guide: docs/rl.md.
#   python train/tune.py script=ppo trials=20 'overrides=[horizon=1,ppo.total_legs=20000]'
#   python train/tune.py script=psdp 'overrides=[psdp.m1=200]' '~space' '+space={psdp.label_bandwidth: {type: float, low: 0.1, high: 2.0}}'
#   python train/tune.py resume=true hydra.run.dir=<study>
defaults:
  - tune_schema
  - _self_

script: ppo
overrides: []
trials: 20
seed: 0
pruner: median
startup_trials: 5
validation_states: 256
resume: false
num_threads: 1
space:   # a key's dots nest here: ppo.learning_rate is space.ppo.learning_rate
  ppo:
    learning_rate: {type: float, low: 1.0e-4, high: 3.0e-3, log: true}
    ent_coef: {type: float, low: 0.0, high: 0.01}
    n_epochs: {type: int, low: 3, high: 15}

hydra:
  run:
    dir: logs/tune/${now:%Y-%m-%d_%H-%M-%S}_${script}
  job:
    chdir: false
  output_subdir: .hydra/${now:%Y-%m-%d_%H-%M-%S}
