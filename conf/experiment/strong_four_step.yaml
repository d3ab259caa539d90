# @package _global_
# Cost-sensitive four-step PSDP (not a paper setting): a kernel ridge regressor of all A action values,
# acting by its argmax (policy=value_krr), on 3x the paper's (state, rollout) pairs per step. m1 = 5000,
# m2 = 4 would take ~78 min on the 2-core machine (extrapolated); this scale ran in 11.5 min there in the
# pre-calibration world (docs/training.md, "The strong four-step preset"; not re-timed in the calibrated one).
defaults:
  - override /policy: value_krr
horizon: 4
psdp:
  m1: 1500
  m2: 2
  num_actions: 160
