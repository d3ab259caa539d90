# The SLURM launcher's local twin (hydra-submitit-launcher's submitit_local), to try a cluster sweep on
# this machine: the same job layout and .submitit logs, processes instead of SLURM jobs.
#   python train/psdp.py -m hydra/launcher=slurm_local noise.sigma_theta=0.05,0.5
defaults:
  - submitit_local

timeout_min: 120
cpus_per_task: 1
tasks_per_node: 1
nodes: 1
