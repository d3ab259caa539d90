# The pre-calibration world, restored exactly: the values before the calibration (docs/calibration.md).
defaults:
  - /schema/sensor/sensor@_here_
sigma_range: 0.1    # [m]
sigma_bearing: 0.035  # [rad] (2 deg)
max_range: 6.0      # [m]
min_range: 0.05     # [m]
fov: 6.283185307179586  # [rad] omnidirectional
# range noise model: constant (range std sigma_range [m]) or proportional (range std sigma_range [m/m]
# x the range; the filter evaluates it at the predicted range); the bearing std is constant in both
noise_model: constant
