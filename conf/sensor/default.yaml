# Range-bearing sensor (paper: not specified): the calibrated default world (docs/calibration.md).
# The pre-calibration sensor is sensor=short_range. docs/model.md.
defaults:
  - /schema/sensor/sensor@_here_
sigma_range: 0.1    # [m/m] under proportional: 10 % of the range (calibrated; pre-calibration 0.1 m, constant)
sigma_bearing: 0.035  # [rad] (2 deg)
max_range: 10.0  # [m] (calibrated; pre-calibration 6.0)
min_range: 0.05     # [m]
fov: 6.283185307179586  # [rad] omnidirectional
# range noise model: constant (range std sigma_range [m]) or proportional (range std sigma_range [m/m]
# x the range; the filter evaluates it at the predicted range); the bearing std is constant in both
noise_model: proportional  # (calibrated; pre-calibration constant)
