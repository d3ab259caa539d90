# One table (and a plot) of a multirun (train/aggregate.py); schema: torchslam/config/tools.py.
#   python train/aggregate.py sweep=logs/psdp_multirun/<date>
#   python train/aggregate.py sweep=logs/eval_multirun/<date> x=world.num_landmarks metrics=[win_rate.pose_trace]
defaults:
  - aggregate_schema
  - _self_

sweep: ???        # the multirun directory (hydra.sweep.dir)
x: null           # the swept key on the x axis (null: the first config key that differs between jobs)
metrics: []       # columns to plot ([]: the win rates of an evaluation, the cv values of a training sweep)
out: null         # where aggregate.csv and aggregate.png go (null: the sweep directory)
dpi: 150

hydra:
  run:
    dir: logs/aggregate/${now:%Y-%m-%d_%H-%M-%S}
  output_subdir: null
  job:
    chdir: false
