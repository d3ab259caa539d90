# Multi-class RBF SVM (paper: Gaussian kernel, C = 5, gamma = 0.2).
defaults:
  - /schema/policy/svm@_here_
name: svm
C: 5.0
gamma: 0.2
standardize: false  # features as given: waypoint range [m], bearing [rad] in the robot frame
search:             # per-step grid, each point scored by its cross-validated policy value (psdp.search_folds);
  C: []             # an empty list keeps the value above (no search: the paper's fixed numbers)
  gamma: []
