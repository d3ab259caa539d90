# The pre-calibration world, restored exactly: the values before the calibration (docs/calibration.md).
defaults:
  - /schema/noise/noise@_here_
sigma_trans: 0.05   # [m/m]
sigma_theta: 0.3    # [rad/rad]
floor_trans: 0.0    # [m] per control step
floor_theta: 0.0    # [rad] per control step
