# @package _global_
# The gradient actor fine-tuned from PSDP-SVM's decisions by the sign-shaped zeroth-order estimator, as
# residual actors around PSDP-SVM (each adds an offset to its action; fresh ones play it exactly): the
# candidate R2 chosen by docs/research/2026-12-25-gradient-residual.md, which replaced the fallback at 2.8 rad
# of the first choice (Z2, docs/research/2026-12-25-gradient-zo-fallback.md); test evaluations and what they
# give: there and in docs/differentiable.md. About 15 s per one-leg run on one core, 60 x 256 x 8 legs plus
# validations.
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
  residual: true        # the actors add offsets to the PSDP run's actions (no distillation)
  fallback_bearing: null
  # gradient.init_policy=<PSDP run of the same world and horizon> is required (the reference)
