# Ranges of the sampled spline actions (paper: 160 sampled splines, ranges not given). docs/model.md.
# Calibrated default world (docs/calibration.md); the pre-calibration values are actions=short_range.
defaults:
  - /schema/actions/actions@_here_
start_scale: [0.05, 2.5]  # s_0 / D (calibrated; pre-calibration [0.05, 1.5])
arrival_angle: [-2.356194490192345, 2.356194490192345]  # [rad] relative to the start-goal bearing (calibrated; pre-calibration [-pi/2, pi/2])
end_scale: [0.05, 2.5]  # s_1 / D (calibrated; pre-calibration [0.05, 1.5])
seed: 0
