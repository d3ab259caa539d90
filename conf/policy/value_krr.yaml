# Cost-sensitive PSDP: RBF kernel ridge regression of the value of every action (per-state-centred,
# scaled values), acting by its argmax; fitted and evaluated in torch. docs/training.md, "Value policies".
defaults:
  - /schema/policy/value_krr@_here_
name: value_krr
gamma: 0.1          # RBF width exp(-gamma |z - z'|^2) on standardised features z
alpha: 10.0         # ridge penalty (the kernel's diagonal is 1)
max_centers: 2000   # at most this many kernel centres (seeded random training states above it)
search:             # per-step grid scored by cross-validated policy value (empty: not searched)
  gamma: []
  alpha: []
