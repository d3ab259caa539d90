#!/usr/bin/env bash
# Every claim of docs/results.md in one world: train the one- and four-step policies at the paper's scale,
# evaluate them on the test trials (eval seed 1), draw the figures, and print each claim's numbers.
#
#   bash scripts/claims.sh paper       logs/claims/default      # the default world (experiment=paper_*)
#   bash scripts/claims.sh short_range logs/claims/short_range  # the pre-calibration world
#   bash scripts/claims.sh full_range  logs/claims/full_range   # every landmark in range, noisy sensor
#
# Extra arguments go to every training run (e.g. policy=value_krr); EVAL_ARGS (space-separated overrides,
# e.g. EVAL_ARGS="eval.trials=30") to every evaluation. A step whose output is complete is
# skipped, so an interrupted run continues where it stopped (training resumes from its last step).
# PYTHON overrides the interpreter (default .venv/bin/python). Cost in the pre-calibration world: about
# 15 min on 2 cores, most of it the C3 sweep (5 trainings) and the four-step training.
set -euo pipefail
cd "$(dirname "$0")/.."

world=${1:-}
out=${2:-}
if [[ -z $world || -z $out ]]; then
    echo "usage: bash scripts/claims.sh <paper|short_range|full_range> <output dir> [training overrides...]" >&2
    exit 2
fi
shift 2
case $world in
    paper | short_range | full_range) ;;
    *)
        echo "error: world: no option '$world' (options: paper, short_range, full_range)" >&2
        exit 2
        ;;
esac
py=${PYTHON:-.venv/bin/python}
read -r -a eval_args <<<"${EVAL_ARGS:-}"
one=${world}_one_step
four=${world}_four_step

hydra_list() {  # its arguments as a Hydra list of quoted strings: ['a=1','b=2']
    local out="" a
    for a in "$@"; do out+="${out:+,}'$a'"; done
    echo "[$out]"
}

train() {  # <run dir> <preset> [overrides]: fresh, or resumed when a manifest exists
    local dir=$1 preset=$2
    shift 2
    if [[ -f $dir/policy/manifest.json ]]; then
        "$py" train/psdp.py resume=true "hydra.run.dir=$dir"
    else
        "$py" train/psdp.py "experiment=$preset" "$@" "hydra.run.dir=$dir"
    fi
}

evaluate() {  # <run dir> [evaluate.py args]: skipped when its metrics.json exists
    local dir=$1
    shift
    [[ -f $dir/metrics.json ]] || "$py" train/evaluate.py "$@" "${eval_args[@]}" seed=1 "hydra.run.dir=$dir"
}

mkdir -p "$out"
# the command that fills this directory, for the claims table (train/figures.py figure=claims)
{
    [[ -z ${EVAL_ARGS:-} ]] || printf 'EVAL_ARGS=%q ' "$EVAL_ARGS"
    printf 'bash scripts/claims.sh %s %s' "$world" "$out"
    [[ $# -eq 0 ]] || printf ' %q' "$@"
    echo
} >"$out/command.txt"
train "$out/one_step" "$one" "$@"
train "$out/four_step" "$four" "$@"
# C1, C2 (Fig. 3): one leg, 300 trials per landmark count 5, 10, 20, 40 (the preset's sweep)
if [[ ! -f $out/eval_fig3/3/metrics.json ]]; then
    "$py" train/evaluate.py -m eval_experiment=fig3 "checkpoint=$out/one_step" seed=1 \
        "hydra.sweep.dir=$out/eval_fig3" 'hydra.sweep.subdir=${hydra.job.num}' overwrite=true "${eval_args[@]}"
fi
evaluate "$out/eval_fig5a" eval_experiment=fig5a "checkpoint=$out/one_step"  # C4
evaluate "$out/eval_fig5b" eval_experiment=fig5b "checkpoint=$out/four_step"  # C5
evaluate "$out/eval_c6" eval_experiment=c6 "checkpoint=$out/four_step" "baseline=$out/one_step"  # C6
# C3 (Fig. 1): one one-step policy per rotation noise, each evaluated with its own noise
if [[ ! -f $out/c3/eval/4/metrics.json ]]; then
    "$py" train/sweep_c3.py stage=all "dir=$out/c3" "train_preset=$one" "out=$out/c3.png" \
        "train_args=$(hydra_list "$@")" "eval_args=$(hydra_list "${eval_args[@]}")"
fi

stale() {  # <png> <inputs...>: true unless the png exists and is newer than every input
    local png=$1 f
    shift
    [[ -f $png ]] || return 0
    for f in "$@"; do [[ $f -nt $png ]] && return 0; done
    return 1
}
if stale "$out/fig3.png" "$out"/eval_fig3/*/metrics.json; then
    "$py" train/figures.py figure=fig3 "sweep=$out/eval_fig3" "out=$out/fig3.png"
fi
for f in fig5a fig5b; do
    if stale "$out/$f.png" "$out/eval_$f/metrics.json"; then
        "$py" train/figures.py figure=summary "run=$out/eval_$f" "out=$out/$f.png"
    fi
done
if stale "$out/c6.png" "$out/eval_c6/metrics.json"; then
    "$py" train/figures.py figure=c6 "run=$out/eval_c6" "out=$out/c6.png"
fi
# every claim's numbers and verdict, one line each (the claims table of docs/results.md, one column)
"$py" train/figures.py figure=claims "runs=[$out]" "out=$out/claims.md"
echo "claims of world '$world': $out (table: $out/claims.md)"
