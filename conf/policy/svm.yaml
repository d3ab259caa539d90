# Multi-class RBF SVM (paper: Gaussian kernel; its C = 5, gamma = 0.2 were the output of a parameter search,
# which this config repeats per step: docs/research/2026-12-21-psdp-procedure.md).
# The paper's numbers: experiment=paper_exact_one_step / paper_exact_four_step.
defaults:
  - /schema/policy/svm@_here_
name: svm
C: 5.0              # used only where search.C is empty
gamma: 0.2          # used only where search.gamma is empty
standardize: true   # centre and scale by the step's training mean and std (saved in the step file)
weights: none       # per-state fit weights: none (the paper's) or regret (max_a V - mean_a V, mean 1: cost-sensitive)
search:             # per-step grid, each point scored by its cross-validated policy value (psdp.search_folds);
  C: [0.5, 2.0, 8.0, 32.0]        # an empty list keeps the value above (the registered grid, not tuned)
  gamma: [0.03, 0.1, 0.3, 1.0]
