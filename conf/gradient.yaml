# A neural spline policy trained by gradients through the simulator (torchslam/gradient.py).
# Schema: torchslam/config/gradient.py; choices and pitfalls: docs/differentiable.md.
#   python train/gradient.py horizon=1
#   python train/gradient.py horizon=4 gradient.iterations=100 gradient.batch=256
#   python train/gradient.py horizon=4 gradient.init_from=<one-step run>   # start from the iterated one-step actor
#   python train/gradient.py horizon=1 gradient.init_policy=<PSDP run>     # start from PSDP's decisions (distilled)
#   python train/gradient.py gradient_experiment=look_ahead gradient.init_from=<one-step run>   # zeroth-order, sign-shaped
#   python train/gradient.py horizon=1 reward.corridor_width=1.0
defaults:
  - gradient_schema
  - _self_
  - world: default
  - noise: default
  - sensor: default
  - controller: default
  - actions: default
  - filter: default
  - gradient_experiment: null  # last, so that a preset overrides the values above (e.g. look_ahead)

horizon: 1
seed: 0
device: cpu
dtype: float32
num_threads: 1
resume: false        # true: continue the run in hydra.run.dir from its last checkpoint
example_episodes: 4
log_every_s: 10.0
gradient:
  # 30 x 2048 at lr 0.012: the one-step defaults' validation value in a fraction of their time (docs/research/2026-12-25-gradient-speed.md)
  iterations: 30     # x batch x horizon legs: 61,440 legs at T = 1 (PSDP at paper scale: 160,000)
  batch: 2048
  lr: 0.012
  lr_final: 0.1
  warmup_iterations: 2
  grad_clip: 1.0
  truncate: 0        # legs per backpropagation window; 0: the whole T-leg return
  smooth_saturation: true
  hidden: [64, 64]
  validation_states: 128
  validate_every: 2   # a validation (128 states, forward only) costs milliseconds
  keep_best: true
  keep_best_win: null  # with keep_best: save an iterate only if it also beats init_policy on more than this fraction of the validation states
  checkpoint_every: 25
  init_from: null    # a gradient run of the same world: its actors start this run's (e.g. a one-step run for horizon=4)
  # a PSDP run of the same world and horizon: before the iterations the actors are fitted to its decisions
  # (zero simulated legs; torchslam/gradient/distill.py, docs/research/2026-12-25-gradient-warm-start.md)
  init_policy: null
  distill_states: 8192  # training-seed start states of the fit (init_policy only)
  distill_steps: 1000   # full-batch Adam steps per actor
  distill_lr: 0.01      # peak learning rate of the fit (cosine to a tenth)
  # what a leg earns: power: (u_k^p - u_{k+1}^p) / p of u = reward.metric, p = objective_power in (0, 1]
  # (docs/research/2026-12-25-gradient-power-objective.md), between return (the drop, p = 1) and
  # log_ratio (the relative drop, p -> 0; docs/research/2026-12-25-gradient-objective.md)
  objective: power
  objective_power: 0.25  # p of objective=power (refused with any other objective unless 0.25)
  # the paired term: each state also earns paired_weight * sigmoid((log u_ref - log u) / paired_temperature),
  # u its final uncertainty, u_ref init_policy's on the same states and noise (needs init_policy)
  paired_weight: 0.0
  paired_temperature: 0.01  # [log uncertainty] differences of a few % are decided
  # the fallback: where the next waypoint's robot-frame bearing exceeds this [rad], init_policy's action is
  # played (training, validation and the saved policy: torchslam/policy/gated.py); null: off (needs init_policy)
  fallback_bearing: null
  # the residual: each actor adds its offset to init_policy's action (fresh actors play it exactly: no
  # distillation); false: off (needs init_policy)
  residual: false
  estimator: pathwise  # or zeroth_order: antithetic perturbations of one leg's action, scored in the unmodified simulator
  zo_sigma: 0.1      # [box widths] zeroth-order smoothing scale
  zo_pairs: 4        # antithetic pairs per state (zeroth_order)
  zo_shaping: difference  # or sign, or mixed: sign(d) + zo_mix d / mean|d| (zeroth_order)
  zo_mix: 1.0        # kappa of zo_shaping=mixed
  train_legs: null   # e.g. [1, 2, 3]: only these legs' actors are trained, the others stay as they start
reward:
  metric: trace
  corridor_width: null  # [m] e.g. 1.0: penalise leaving the corridor around each start-goal line
  corridor_penalty: 100.0
  corridor_softness: 0.02

hydra:
  run:
    dir: logs/gradient/${now:%Y-%m-%d_%H-%M-%S}_actor_h${horizon}
  sweep:
    dir: logs/gradient_multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}_${hydra.job.override_dirname}
  job:
    chdir: false
    config:
      override_dirname:
        kv_sep: "-"
        item_sep: "+"
  output_subdir: .hydra/${launch_id:}
