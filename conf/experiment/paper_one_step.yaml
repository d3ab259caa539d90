# @package _global_
# Paper scale, one-step policy (Sec. V-A): m1 = 1000, m2 = 1, 160 actions.
horizon: 1
psdp:
  m1: 1000
  m2: 1
  num_actions: 160
