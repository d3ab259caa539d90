# Local parallel multirun (hydra-joblib-launcher, `pip install -e .[sweep]`):
#   python train/psdp.py -m hydra/launcher=parallel noise.sigma_theta=0.05,0.5
# Each job is a process of its own with num_threads=1 (the scripts' default), so n_jobs jobs use n_jobs
# cores; raise n_jobs to the machine's cores.
defaults:
  - joblib

n_jobs: 2
prefer: processes
