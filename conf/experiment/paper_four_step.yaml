# @package _global_
# Paper scale, true four-step policy (Sec. V-B/C): m1 = 1000, m2 = 1, 160 actions.
horizon: 4
psdp:
  m1: 1000
  m2: 1
  num_actions: 160
