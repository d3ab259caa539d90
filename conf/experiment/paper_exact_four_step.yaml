# @package _global_
# The paper's numbers, not its procedure (docs/research/2026-12-21-psdp-procedure.md): the four-step policy
# of Sec. V-B/C, otherwise paper_exact_one_step (C = 5, gamma = 0.2 on raw features, no per-step search,
# every step seeing the next 4 waypoints, no constant-action fallback; m1 = 1000, m2 = 1, 160 actions; the
# torch loop). With psdp.waypoint_stream=leg it writes the step files of the code before the procedure
# (2026-12-21) bit for bit on a CPU of the same ATen capability (tests/test_psdp_procedure.py).
defaults:
  - paper_exact_one_step
  - _self_
horizon: 4
