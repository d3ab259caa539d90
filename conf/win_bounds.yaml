# How often can any one-step policy beat the hand controller, and can look-ahead at leg 1 beat the
# iterated one-step policy? (torchslam/bounds.py; docs/training.md, docs/studies.md)
# Schema: torchslam/config/psdp.py (BoundsRunConfig: the training config of conf/psdp.yaml plus `bounds`).
#   python train/win_bounds.py bounds.states=1000 bounds.draws=16 experiment=paper_one_step world.num_landmarks=0
#   python train/win_bounds.py bounds.horizon=4 bounds.states=200 bounds.draws=8 psdp.num_actions=160
defaults:
  - win_bounds_schema
  - _self_
  - policy: svm
  - world: default
  - noise: default
  - sensor: default
  - controller: default
  - actions: default
  - filter: default
  - experiment: null  # last, so that a preset overrides the values above (a mistyped name fails)

seed: 2              # the states step 1 of a training run with this seed would sample (not 0 or 1)
bounds:
  states: 1000       # start states N
  draws: 16          # draws R per state (>= 2)
  horizon: 1         # legs T: 1 = one-step bounds over the hand; > 1 = the multi-step bound (claim C6)
  checkpoint: null   # a one-step run directory (same action set): its policy's win fraction beside the bounds

hydra:
  run:
    dir: logs/bounds/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: logs/bounds_multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}_${hydra.job.override_dirname}
  job:
    chdir: false
    config:
      # job directories such as 0_horizon-1+noise.sigma_theta-0.05: no ',' or '=', so a job directory
      # can be passed back as checkpoint=<dir> without quoting
      override_dirname:
        kv_sep: "-"
        item_sep: "+"
