# EKF-SLAM options. docs/model.md.
defaults:
  - /schema/filter/filter@_here_
initial_pose_std: [0.1, 0.1, 0.05]  # [m, m, rad] pose std at the start of an episode
gate_prob: null                     # chi-square innovation gate (e.g. 0.999); null disables
update: sequential                  # sequential: one landmark at a time (reference); joint: all visible
                                    # landmarks of a step in one stacked update (docs/model.md)
backend: auto                       # sequential filter on CPU: auto (compiled C++ loop if it builds, else
                                    # torch), torch (the reference), cpp (error if it cannot be built)
whole_leg: true                     # forward-only CPU legs as one compiled loop per filter (controller,
                                    # truth, filter, metrics; torchslam/leg_pass.py) where it applies;
                                    # false: the torch loop (same results to rounding)
