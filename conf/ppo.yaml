# PPO (Stable-Baselines3) on the Gymnasium environment torchslam/Exploration-v0 (torchslam/rl/).
# Schema: torchslam/config/ppo.py; the environment, its conventions and the defaults: docs/rl.md.
#   python train/ppo.py horizon=1
#   python train/ppo.py horizon=4 env.action=discrete
#   python train/ppo.py resume=true hydra.run.dir=<run>
defaults:
  - ppo_schema
  - _self_
  - world: default
  - noise: default
  - sensor: default
  - controller: default
  - actions: default
  - filter: default

horizon: 1
seed: 0
device: cpu
dtype: float32
num_threads: 1
resume: false        # true: continue the run in hydra.run.dir from its last checkpoint
example_episodes: 4
log_every_s: 10.0
env:
  action: box        # box: Box(3) in [-1, 1] over the spline box; discrete: Discrete(160) on PSDP's action set
  observation: waypoints  # or belief (an ablation: the pose and map belief too; not exportable as a Policy)
  num_actions: 160
ppo:
  total_legs: null   # null: PSDP's paper-scale budget, 161,000 T (T + 1) / 2 legs (161,000 at T = 1)
  n_envs: 256
  n_steps: 8         # x n_envs = 2048 legs per update
  batch_size: 256
  n_epochs: 10
  learning_rate: 0.0003
  gamma: 1.0         # the undiscounted T-leg return of the MDP
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  log_std_init: 0.0
  net_arch: [64, 64]
  activation: tanh
  checkpoint_every: 16384  # [legs]
reward:
  metric: trace
  corridor_width: null
  corridor_penalty: 100.0
  corridor_softness: 0.02  # unused by PPO (the exact penalty); kept so that runs share the reward group

hydra:
  run:
    dir: logs/ppo/${now:%Y-%m-%d_%H-%M-%S}_${env.action}_h${horizon}
  sweep:
    dir: logs/ppo_multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}_${hydra.job.override_dirname}
  job:
    chdir: false
    config:
      override_dirname:
        kv_sep: "-"
        item_sep: "+"
  output_subdir: .hydra/${launch_id:}
