# Multi-class RBF SVM (paper: Gaussian kernel, C = 5, gamma = 0.2).
defaults:
  - /schema/policy/svm@_here_
name: svm
C: 5.0
gamma: 0.2
standardize: false  # features as given: waypoint range [m], bearing [rad] in the robot frame
