# @package _global_
# The gradient actor fine-tuned from PSDP-SVM's decisions by the zeroth-order estimator, as residual actors
# around PSDP-SVM (each adds an offset to its action; fresh ones play it exactly), each antithetic difference
# d shaped as sign(d) + d / mean|d| (the sign's count of the typical state plus the difference's weight of
# the tail that decides the mean): the candidate M2 chosen by docs/research/2026-12-25-gradient-mixed.md,
# after R2 (the sign alone, 60 x 256 at lr 0.001) of docs/research/2026-12-25-gradient-residual.md and Z2 of
# docs/research/2026-12-25-gradient-zo-fallback.md; test evaluations and what they give: there and in
# docs/differentiable.md. About 50 s per one-leg run and 3 min per four-leg run on one core (240 x 1024 x 8
# legs plus validations: 2.07 M legs at one leg, 5.69 M at four, plus the PSDP run's).
#   python train/psdp.py policy=svm horizon=1 seed=S hydra.run.dir=<psdp run>
#   python train/gradient.py horizon=1 seed=S gradient_experiment=psdp_sign gradient.init_policy=<psdp run>
gradient:
  estimator: zeroth_order
  objective: return     # the zeroth-order estimator scores returns
  zo_shaping: mixed
  zo_mix: 1.0
  batch: 1024
  iterations: 240
  lr: 0.003
  validate_every: 10
  validation_states: 4096
  residual: true        # the actors add offsets to the PSDP run's actions (no distillation)
  fallback_bearing: null
  # gradient.init_policy=<PSDP run of the same world and horizon> is required (the reference)
