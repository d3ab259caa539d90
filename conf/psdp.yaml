# PSDP training (Kollar & Roy Fig. 2); schema: torchslam/config/psdp.py, choices: docs/model.md.
#   python train/psdp.py policy=svm horizon=4
#   python train/psdp.py -m noise.sigma_theta=0.05,0.5 horizon=1
defaults:
  - psdp_schema
  - _self_
  - policy: svm
  - world: default
  - noise: default
  - sensor: default
  - controller: default
  - actions: default
  - filter: default
  - experiment: null  # last, so that a preset overrides the values above (a mistyped name fails)

horizon: 1
seed: 0
device: cpu
dtype: float32
num_threads: 1       # torch intra-op threads (0: torch default); more threads were slower on the shared 2-core machine (docs/performance.md)
resume: false       # true: continue the run in hydra.run.dir from its last completed step
example_episodes: 4
log_every_s: 10.0
psdp:
  m1: 500              # x m2 = the paper's 1,000 (state, rollout) pairs per step (paper: m1 = 1000, m2 = 1)
  m2: 2                # rollouts per (state, action) on common random numbers (the registered selection: docs/research/2026-12-21-psdp-procedure.md)
  num_actions: 160
  chunk_size: 20000
  cv_folds: 3
  labels: argmax       # argmax: the paper's best-action labels; smoothed: kernel-smoothed values (docs/training.md)
  label_bandwidth: 0.0 # smoothed labels only: kernel width in feature std units; 0 = leave-one-out choice per step
  bagging: 0           # M > 0: each step's classifier is M copies on bootstrap resamples, by plurality vote
  label_top_k: 0       # k > 0: labels among the k actions of the best mean value over the step's states (0: all 160)
  save_data: true      # write policy/data_<t>.npz (features, action values, hand values, labels) per step
  warmup: none         # start states of step t: none (paper: a fresh belief) or hand (after t - 1 hand legs)
  warmup_extra: 0      # hand legs added before every step's start states
  features: remaining  # the state of pi_t: remaining (waypoints t..T, the paper's) or all (the next T, the paper-exact presets')
  constant_fallback: true  # a step whose cv policy value is below the best constant action's plays that action
  search_folds: 3      # k of the per-step search over policy.search (scored by cv policy value) and of the fallback
  search_repeats: 1    # r > 1: the search's values averaged over r independent splits into folds (repeated cross-validation)
  fallback_margin_se: 0.0  # > 0: a classifier replaces the constant action only if its cv value is higher by more than this many SE
  waypoint_stream: keyed  # new waypoints from their own keyed stream (leg: the leg's generator, the paper-exact presets')
reward:
  metric: trace
  corridor_width: null    # [m] Sec. IV-D's corridor (off): a leg farther than width/2 from its start-goal line
  corridor_penalty: 100.0 # costs this much (exactly, in PSDP's values)
  corridor_softness: 0.02 # [m] the smooth penalty of train/gradient.py only

hydra:
  callbacks:
    summary:  # at the end of a multirun: one table of its jobs, and aggregate.csv
      _target_: torchslam.config.callbacks.SweepSummary
  run:
    dir: logs/psdp/${now:%Y-%m-%d_%H-%M-%S}_${policy.name}_h${horizon}
  sweep:
    dir: logs/psdp_multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}_${hydra.job.override_dirname}
  job:
    chdir: false
    config:
      # job directories such as 0_horizon-1+noise.sigma_theta-0.05: no ',' or '=', so a job directory
      # can be passed back as checkpoint=<dir> without quoting
      override_dirname:
        kv_sep: "-"
        item_sep: "+"
  # one snapshot per launch: resuming (or a refused relaunch) never overwrites an earlier launch's record
  output_subdir: .hydra/${launch_id:}
