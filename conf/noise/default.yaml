# Odometry noise, eqs. (5)-(6): std = sigma * |command| + floor. docs/model.md.
# Calibrated default world (docs/calibration.md); the pre-calibration values are noise=short_range.
defaults:
  - /schema/noise/noise@_here_
sigma_trans: 0.02  # [m/m] (calibrated; pre-calibration 0.05)
sigma_theta: 0.3    # [rad/rad]
floor_trans: 0.0    # [m] per control step
floor_theta: 0.0    # [rad] per control step
