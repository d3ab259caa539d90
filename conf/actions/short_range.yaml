# The pre-calibration world, restored exactly: the values before the calibration (docs/calibration.md).
defaults:
  - /schema/actions/actions@_here_
start_scale: [0.05, 1.5]      # s_0 / D
arrival_angle: [-1.5707963267948966, 1.5707963267948966]  # [rad] relative to the start-goal bearing
end_scale: [0.05, 1.5]        # s_1 / D
seed: 0
