# @package _global_
# A sensitivity variant, not a paper setting: the paper's true four-step scale in a world where every landmark
# is measured at every step (the paper's z_t lists all n landmarks), with a noisy sensor and a rotation
# noise of 2x the translation noise. Chosen on training-state win-rate bounds (docs/studies.md,
# "What the missing wins depend on"); the defaults stay those of docs/model.md.
defaults:
  - paper_four_step
  - _self_
sensor:
  max_range: 50.0     # [m] > the 35 x 35 world's diagonal: every landmark is in range
  sigma_range: 1.0    # [m]
  sigma_bearing: 0.1  # [rad]
noise:
  sigma_theta: 0.1    # [rad/rad] (ratio 2 to sigma_trans = 0.05)
