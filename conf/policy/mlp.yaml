# Small torch MLP classifier, cross-entropy (the SVM's swap-in); runs on `device`.
defaults:
  - /schema/policy/mlp@_here_
name: mlp
hidden: [128, 128]
epochs: 200
lr: 0.003
batch_size: 256
weight_decay: 0.0001
soft_labels: false
temperature: 0.5
