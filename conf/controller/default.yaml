# P-D look-ahead tracker and hand controller (paper: not specified). docs/model.md.
# Calibrated default world (docs/calibration.md); the pre-calibration values are controller=short_range.
defaults:
  - /schema/controller/controller@_here_
speed: 0.5          # [m/s]
dt: 1.0  # [s] control and sensing period (calibrated; pre-calibration 0.5)
max_turn_rate: 1.0  # [rad/s]
lookahead: 1.0      # [m] d
kp: 1.5             # [1/s]
kd: 0.1             # [-]
goal_tolerance: 0.3 # [m]
min_speed_fraction: 0.1  # [-]
path_samples: 101   # [-]
carrot_window: 32   # [-] spline samples searched for the look-ahead point per step
max_steps: 400      # [-] per leg, reported when hit
hand_turn: rate     # hand controller's point turn: rate (at max_turn_rate) or single (one odometry command)
