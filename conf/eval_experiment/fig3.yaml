# @package _global_
# Fig. 3 / claims C1, C2: one-step policy vs the hand controller over landmark counts, destinations >= 7 m.
# Run as a multirun (-m): one job per landmark count (hydra.sweeper.params below).
#   python train/evaluate.py -m eval_experiment=fig3 checkpoint=logs/paper/one_step seed=1 \
#       hydra.sweep.dir=logs/paper/eval_fig3
#   python train/figures.py figure=fig3 sweep=logs/paper/eval_fig3 out=docs/figures/fig3.png
eval:
  trials: 300
  waypoints: 1
world:
  min_travel: 7.0   # [m] paper: "destinations at least 7 meters from the current location"
hydra:
  sweeper:
    params:
      world.num_landmarks: 5,10,20,40
