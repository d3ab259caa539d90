# @package _global_
# Fig. 1 / claim C3: path shape of one-step policies trained at different rotation / translation noise.
# Every job evaluates one checkpoint of the training sweep; noise is inherited from that checkpoint.
# Driven by train/sweep_c3.py (train -> evaluate -> collect); see docs/results.md.
eval:
  trials: 300
  waypoints: 1
