# Re-fit a PSDP run's classifiers from its saved step data (train/refit.py); schema: torchslam/config/tools.py.
#   python train/refit.py run=logs/psdp/<run> labels=[argmax,smoothed] classifiers=[svm,svm_std,mlp_soft]
defaults:
  - refit_schema
  - _self_

run: ???                      # a train/psdp.py run directory (trained with psdp.save_data=true)
steps: null                   # steps t to study, e.g. [1,2] (null: every saved step)
labels: [argmax, smoothed]    # labellings to compare
bandwidth: 0.0                # smoothed labels: h (0 = leave-one-out choice)
classifiers: [svm, svm_std]   # svm (the paper's), svm_std (standardised features), mlp, mlp_soft
gamma: [0.2]                  # RBF widths of svm_std
folds: 3
seed: 0
win_bound: false              # also the win-indicator bound

hydra:
  run:
    dir: logs/refit/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false
