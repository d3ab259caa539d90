#!/usr/bin/env bash
# One set-up command for a fresh machine: creates (or reuses) .venv, installs the pinned CPU torch build
# (constraints.txt) without pulling a CUDA build, then the package in editable mode with its dev extras.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install --quiet --upgrade pip
.venv/bin/python -m pip install --quiet -c constraints.txt torch
.venv/bin/python -m pip install --quiet -c constraints.txt -e ".[dev]"
.venv/bin/python -c "import torch, torchslam; print('torchslam', torchslam.__version__, 'torch', torch.__version__)"
