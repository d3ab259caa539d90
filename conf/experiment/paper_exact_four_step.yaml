# @package _global_
# The paper's numbers, not its procedure (docs/research/2026-12-21-psdp-procedure.md): the four-step policy of Sec. V-B/C with the SVM's
# C = 5, gamma = 0.2 on raw features (no per-step search), every step seeing the next 4 waypoints, no
# constant-action fallback; m1 = 1000, m2 = 1, 160 actions. With psdp.waypoint_stream=leg it writes the
# step files of the code before the procedure (2026-12-21) bit for bit on a CPU of the same ATen
# capability (tests/test_psdp_procedure.py); so it runs the torch loop, not the whole-leg pass, which
# equals it to float round-off only (docs/model.md).
defaults:
  - override /policy: svm
horizon: 4
policy:
  C: 5.0
  gamma: 0.2
  standardize: false
  search:
    C: []
    gamma: []
psdp:
  m1: 1000
  m2: 1
  num_actions: 160
  features: all
  constant_fallback: false
  warmup: none
  labels: argmax
filter:
  whole_leg: false  # the torch loop: bit for bit the code before (the pass differs by round-off)
