# @package _global_
# Fig. 5b / claim C5: the true four-step policy (m1 = 1000) vs the hand controller, 300 trials of 4 steps.
#   python train/evaluate.py eval_experiment=fig5b checkpoint=logs/paper/four_step seed=1 \
#       hydra.run.dir=logs/paper/eval_fig5b
#   python train/figures.py figure=summary run=logs/paper/eval_fig5b out=docs/figures/fig5b.png
eval:
  trials: 300
  waypoints: 4
