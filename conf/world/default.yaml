# World of the paper's experiments (Sec. V). Reasons for every value: docs/model.md.
defaults:
  - /schema/world/world@_here_
size: 35.0          # [m] side of the square world (paper: 35 x 35)
num_landmarks: 10   # [-] uniform point landmarks (paper: varied, counts not given)
min_travel: 7.0     # [m] nearest next waypoint (paper Fig. 3: >= 7 m)
max_travel: 15.0    # [m] farthest next waypoint
start_margin: 2.0   # [m] start positions keep off the walls
