# SLURM multirun (hydra-submitit-launcher, `pip install -e .[sweep]`): one job per sweep point.
#   python train/psdp.py -m hydra/launcher=slurm hydra.launcher.partition=<partition> noise.sigma_theta=0.05,0.5
# One task with one CPU per job (the scripts run torch on num_threads=1); give more with
# hydra.launcher.cpus_per_task=N together with num_threads=N. Logs of each job: <sweep dir>/.submitit/.
defaults:
  - submitit_slurm

timeout_min: 120
cpus_per_task: 1
tasks_per_node: 1
nodes: 1
mem_gb: 8
setup:
  - export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
