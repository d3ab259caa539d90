# @package _global_
# The paper's one-step scale in the pre-calibration world: a 6 m sensor, constant sensor noise,
# sigma_theta = 0.3, 0.5 s control step, the spline box [0.05, 1.5] x [-pi/2, pi/2] x [0.05, 1.5]. These are
# the values before the calibration, restored exactly (docs/calibration.md).
defaults:
  - paper_one_step
  - override /sensor: short_range
  - override /noise: short_range
  - override /controller: short_range
  - override /actions: short_range
  - _self_
