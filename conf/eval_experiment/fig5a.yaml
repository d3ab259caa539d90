# @package _global_
# Fig. 5a / claim C4: the one-step policy iterated over 6 waypoints vs the hand controller.
# (For a one-step policy eval.iterate=receding and restart are the same: pi_1 drives every leg.)
#   python train/evaluate.py eval_experiment=fig5a checkpoint=logs/paper/one_step seed=1 \
#       hydra.run.dir=logs/paper/eval_fig5a
#   python train/figures.py figure=summary run=logs/paper/eval_fig5a out=docs/figures/fig5a.png
eval:
  trials: 300
  waypoints: 6
  iterate: receding
