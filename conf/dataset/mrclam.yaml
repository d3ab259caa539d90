# UTIAS MRCLAM dataset (Leung et al., IJRR 2011), one robot. One set of settings for every log, structure and
# values chosen by the nested leave-one-log-out over the five shared logs, each fold scored by an inner one
# (train/replay_lolo.py protocol=nested_inner; the reason for each value: docs/replay.md, "MRCLAM defaults").
#   python train/replay.py dataset=mrclam dataset.path=<dir> dataset.robot=Robot1
defaults:
  - /schema/dataset/mrclam@_here_
name: mrclam
path: ../shared/data/mrclam/dataset6  # relative paths: against the launch directory (the repository root)
robot: Robot1
max_period: 0.1  # [s] longest control period; steps also end at every measurement time
# what the robot executes for the logged (commanded) velocities, fitted against Vicon on all five logs:
#   v' = max(0, s_v v - k |omega|) while driving forward, omega' = s_w omega + c v', delayed by odometry_delay
odometry_delay: 0.2  # [s] the robots follow their commands 0.2 s late (step response and fit)
odometry_scale: [1.04, 0.948]  # (s_v, s_w)
odometry_turn_slowdown: 0.0927  # k [m/rad]: an arc commanded at (0.086 m/s, 0.40 rad/s) is driven at ~0.050 m/s
odometry_drift: -0.0454  # c [rad/m]: commanded straight, the robots turn slowly clockwise
# the camera's range distortion, each range / (1 + a + b min(|bearing|, range_max_bearing)^2) (docs/datasets.md,
# "How the MRCLAM robots execute their commands"); a = b = 0: the logged ranges (the corrected ones did worse on the worst held-out log)
range_offset: 0.0  # a
range_bearing_sq: 0.0  # b [1/rad^2]
range_max_bearing: 0.6  # [rad] the edge of the cameras' field of view (every logged bearing is within 0.58)
initial_pose_std: [0.01, 0.01, 0.01]  # [m, m, rad] around the ground truth at the first step (fixed)
unknown_barcode: skip  # misread barcodes (dataset 6 Robot1 line 1098, Robot4, dataset 7 Robot3); "error" refuses
clip_to_groundtruth: true
motion:  # std = sigma * |command| + floor, per control step (<= 0.1 s); chosen by leave-one-log-out
  sigma_trans: 0.57  # [m/m]
  sigma_theta: 0.24  # [rad/rad]
  floor_trans: 0.0058  # [m] per step
  floor_theta: 0.0023  # [rad] per step
sensor:  # chosen by leave-one-log-out; range ~1.3-3.6x the robust residual std against Vicon, bearing ~3-8x
  sigma_range: 0.24  # [m]
  sigma_bearing: 0.056  # [rad]
heading_bias:  # a heading-rate bias [rad/s] as one more filter state, a random walk
  initial_std: 0.01  # [rad/s] prior std; null: no bias state
  walk: 0.0007  # [rad/s per sqrt(s)]
  turn_scale_std: null  # the logged turn's relative error as a second state; null: off (worse on the worst held-out log)
  turn_scale_walk: 0.0  # [1/sqrt(s)]
recovery:  # the lost-lock rule; lost lock is detected and counted either way (docs/replay.md, "Losing lock")
  gated_run: 10  # readings of initialised landmarks gated in a row before each recovery; null: off. On: chosen by the nested search with the safety tie-break (docs/research/2026-12-25-replay-safety-rule.md)
  position_std: 0.5  # [m] added to the pose's x and y std per recovery
  heading_std: 0.2  # [rad] added to the heading std per recovery
error: invariant  # the filter's error: additive (the standard EKF) or invariant (torchslam/ekf.py)
retraction: additive  # invariant error: additive (first-order) or exponential mean correction
init_noise_scale: 2.2  # reading noise std x this when the reading initialises a landmark
