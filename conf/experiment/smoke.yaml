# @package _global_
# A tiny run that finishes in well under a minute on two cores (CI, first try).
horizon: 2
psdp:
  m1: 64
  m2: 1
  num_actions: 16
  cv_folds: 2
example_episodes: 2
