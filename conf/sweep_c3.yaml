# Fig. 1 / claim C3: the noise-ratio sweep (train/sweep_c3.py); schema: torchslam/config/tools.py.
#   python train/sweep_c3.py stage=all dir=logs/paper/c3 out=docs/figures/c3.png
#   python train/sweep_c3.py stage=train dir=logs/paper/c3 dry_run=true      # print the commands only
defaults:
  - sweep_c3_schema
  - _self_

stage: all                        # train, evaluate, collect or all
dir: logs/c3                      # root of the sweep
sigma_theta: "0.01,0.03,0.1,0.3,1.0"   # [rad/rad] the training noise values (a Hydra sweep)
sigma_trans: null                 # [m/m] comma-separated; null: the training world's own (0.05 short-range)
train_preset: paper_one_step      # training preset (conf/experiment/)
seed: 1                           # eval seed
train_args: []                    # extra overrides for train/psdp.py, e.g. ['psdp.m1=100']
eval_args: []                     # extra overrides for train/evaluate.py
out: null                         # PNG of the figure
dpi: 150
dry_run: false

hydra:
  run:
    dir: ${dir}
  output_subdir: .hydra/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
