# Evaluate a learned policy against the hand controller on common random numbers (Kollar & Roy Figs. 3, 5).
# Schema: torchslam/config/evaluate.py; metrics: docs/evaluation.md; figures: docs/results.md.
#   python train/evaluate.py checkpoint=logs/psdp/<run> eval.trials=300 eval.waypoints=4 seed=1
#   python train/evaluate.py checkpoint=hand                               # hand vs hand: win rates 0
#   python train/evaluate.py checkpoint=<4-step run> baseline=<1-step run>  # C6: two policies, same trials
#   python train/evaluate.py -m eval_experiment=fig3 checkpoint=<1-step run>
# world/noise/sensor/controller/filter: 'from_checkpoint' leaves every key '???', which means "the value the
# checkpoint was trained with"; a preset or the command line (world.num_landmarks=40) sets single keys;
# 'world=default' takes the repository defaults for the whole group.
defaults:
  - evaluate_schema
  - _self_
  - world: from_checkpoint
  - noise: from_checkpoint
  - sensor: from_checkpoint
  - controller: from_checkpoint
  - filter: from_checkpoint
  - eval_experiment: null  # last, so that a preset overrides the values above (a mistyped name fails)

checkpoint: ???        # PSDP run directory (or its policy/ directory), or 'hand'
baseline: hand         # the other side: 'hand', or a second checkpoint (then the hand controller runs too)
seed: 1                # eval seed (trial and noise seeds derive from it); must differ from the training seed
dtype: float64
device: cpu
num_threads: 1
overwrite: false       # true: replace an evaluation already in hydra.run.dir (otherwise refused)
eval:
  trials: 300
  waypoints: 4
  iterate: receding    # horizon T < waypoints: 'receding' (pi_1 after leg T) or 'restart' (pi_1..pi_T again)
  allow_train_seed: false
  require_baseline: false
  corridor_width: null # [m] count legs leaving the corridor (corridor_violations); null: the checkpoint's reward.corridor_width
refine:                # gradient refinement of the checkpoint's actions at decision time (off: steps 0)
  steps: 0
  lr: 0.05             # box units
  draws: 4             # belief worlds per decision
  method: linesearch   # linesearch (backtracking steepest descent: never a worse step) or adam
  backtrack: 7         # line search: trial steps lr 2^-j, j < backtrack
plot:
  enabled: true
  example_trial: 0
  ellipse_every: 8
  landmark_ellipses: true
  dpi: 150            # [dots/inch] of the figures

hydra:
  callbacks:
    summary:  # at the end of a multirun: one table of its jobs, and aggregate.csv
      _target_: torchslam.config.callbacks.SweepSummary
  run:
    dir: logs/eval/${now:%Y-%m-%d_%H-%M-%S}_${eval_name:}   # e.g. ..._<run>_s1, ..._<run>_vs_<run>_s1
  sweep:
    dir: logs/eval_multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}_${hydra.job.override_dirname}
  job:
    chdir: false
    config:
      # job directories such as 0_eval.trials-300+world.num_landmarks-5: no ',' or '='
      override_dirname:
        kv_sep: "-"
        item_sep: "+"
        exclude_keys: [checkpoint, baseline, eval_experiment]
