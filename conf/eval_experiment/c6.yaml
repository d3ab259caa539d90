# @package _global_
# Claim C6: the true four-step policy vs the iterated one-step policy (and both vs hand) on the same 300
# trials of 4 waypoints. checkpoint = the four-step run, baseline = the one-step run (required).
#   python train/evaluate.py eval_experiment=c6 checkpoint=logs/paper/four_step \
#       baseline=logs/paper/one_step seed=1 hydra.run.dir=logs/paper/eval_c6
#   python train/figures.py figure=summary run=logs/paper/eval_c6 out=docs/figures/c6.png
eval:
  trials: 300
  waypoints: 4
  require_baseline: true  # baseline=<one-step run> must be given
