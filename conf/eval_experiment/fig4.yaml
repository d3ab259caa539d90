# @package _global_
# Fig. 4 / claim C8: a 4-waypoint trial, learned (true four-step policy) vs hand, with covariance ellipses.
# The trials are those of fig5b (same seed and count), so example_trial.png shows trial plot.example_trial
# of the Fig. 5b evaluation.
#   python train/evaluate.py eval_experiment=fig4 checkpoint=logs/paper/four_step seed=1 plot.example_trial=0 \
#       hydra.run.dir=logs/paper/eval_fig4
#   python train/figures.py figure=fig4 checkpoint=logs/paper/four_step seed=1 trial=0 out=docs/figures/fig4.png
eval:
  trials: 300
  waypoints: 4
plot:
  enabled: true
  ellipse_every: 8
  landmark_ellipses: true
  dpi: 150
