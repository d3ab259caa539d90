# @package _global_
# The gradient actor fine-tuned from PSDP-SVM's decisions by the sign-shaped zeroth-order estimator, with
# the fallback to PSDP-SVM behind the robot: the candidate Z2 chosen by the registered study
# docs/research/2026-12-25-gradient-zo-fallback.md (its test evaluation and what it gives: there and in
# docs/differentiable.md). About 40 s per one-leg run on one core, 60 x 256 x 8 legs plus validations.
#   python train/psdp.py policy=svm horizon=1 seed=S hydra.run.dir=<psdp run>
#   python train/gradient.py horizon=1 seed=S gradient_experiment=psdp_sign gradient.init_policy=<psdp run>
gradient:
  estimator: zeroth_order
  objective: return     # the zeroth-order estimator scores returns
  zo_shaping: sign
  batch: 256
  iterations: 60
  lr: 0.001
  validate_every: 5
  validation_states: 1024
  fallback_bearing: 2.8  # [rad] beyond it the PSDP run's action is played
  # gradient.init_policy=<PSDP run of the same world and horizon> is required (the warm start and the fallback)
