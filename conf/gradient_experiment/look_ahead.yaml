# @package _global_
# The four-step actor that beats its iterated one-step version (docs/differentiable.md; its run: docs/research/2026-12-17-gradient-runs.md):
# warm-started from a one-step gradient run (required), legs 1-3 retrained by the sign-shaped
# zeroth-order estimator in the unmodified simulator; 1.37 M legs with its validations (PSDP at paper
# scale: 1.61 M), about 4 min on one core.
#   python train/gradient.py gradient_experiment=look_ahead gradient.init_from=<one-step gradient run>
horizon: 4
gradient:
  estimator: zeroth_order
  objective: return   # the zeroth-order estimator scores returns
  zo_shaping: sign
  train_legs: [1, 2, 3]
  iterations: 200
  batch: 256            # this run's own values, not the one-step defaults
  lr: 0.001
  warmup_iterations: 10
  validate_every: 10
  validation_states: 1024
  # gradient.init_from=<one-step gradient run of the same world> is required: leg 4's actor is not trained
