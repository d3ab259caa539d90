# The paper's figures from evaluation runs (train/figures.py); schema: torchslam/config/tools.py.
#   python train/figures.py figure=fig3 sweep=logs/paper/eval_fig3 out=docs/figures/fig3.png
#   python train/figures.py figure=summary run=logs/paper/eval_fig5a out=docs/figures/fig5a.png
#   python train/figures.py figure=timing runs=[logs/paper/one_step,logs/paper/four_step]
defaults:
  - figures_schema
  - _self_

figure: ???          # summary, c6, fig3, fig4, timing or claims
run: null            # summary, c6: an evaluation run directory
sweep: null          # fig3: an evaluation multirun directory
checkpoint: null     # fig4: a PSDP run directory
runs: []             # timing: PSDP run directories; claims: scripts/claims.sh output directories
out: null            # the PNG to write
dpi: 150
title: ""
comparison: null     # summary, c6: e.g. rl_vs_baseline (default: the first)
seed: 1              # fig4: eval seed
trials: 300          # fig4: as evaluate.py eval.trials
waypoints: 4         # fig4
trial: 0             # fig4: the trial drawn
iterate: receding    # fig4
ellipse_every: 8     # fig4
num_threads: 1

hydra:
  run:
    dir: logs/figures/${now:%Y-%m-%d_%H-%M-%S}
  output_subdir: null
  job:
    chdir: false
