# Cost-sensitive PSDP: a torch MLP regressing the value of every action (MSE on per-state-centred,
# scaled values), acting by its argmax; runs on `device`. docs/training.md, "Value policies".
defaults:
  - /schema/policy/value_mlp@_here_
name: value_mlp
hidden: [128, 128]
epochs: 50
lr: 0.003
batch_size: 256
weight_decay: 0.0001
