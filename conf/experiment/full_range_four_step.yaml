# @package _global_
# A sensitivity variant, not a paper setting: the paper's true four-step scale in a world where every landmark
# is measured at every step (the paper's z_t lists all n landmarks), with a noisy sensor and a rotation
# noise of 2x the translation noise. Chosen on training-state win-rate bounds (docs/research/
# 2026-12-14-pre-calibration-studies.md, "What the missing wins depend on"). Every other value is the pre-calibration world's (the short_range
# groups), so the variant stays what it was measured as when the defaults change (docs/calibration.md).
defaults:
  - paper_four_step
  - override /sensor: short_range
  - override /noise: short_range
  - override /controller: short_range
  - override /actions: short_range
  - _self_
sensor:
  max_range: 50.0     # [m] > the 35 x 35 world's diagonal: every landmark is in range
  sigma_range: 1.0    # [m]
  sigma_bearing: 0.1  # [rad]
noise:
  sigma_theta: 0.1    # [rad/rad] (ratio 2 to sigma_trans = 0.05)
