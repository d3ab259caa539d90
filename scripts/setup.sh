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
# Build the optional compiled kernels (torchslam/csrc) now, so that the first training run does not pay
# for it (~30 s per kernel; the two build in parallel); they land in a cache directory keyed by this
# environment (see torchslam/csrc/__init__.py). Without a compiler or ninja the library falls back to
# torch: reported here, never fatal.
for kind in ekf svm; do
  .venv/bin/python -c "from torchslam import csrc; csrc.${kind}_extension()" >/dev/null 2>&1 &
done
wait
.venv/bin/python -c "
from torchslam import csrc
failed = []
for kind, get, why in (('ekf', csrc.ekf_extension, csrc.ekf_extension_error), ('svm', csrc.svm_extension, csrc.svm_extension_error)):
    if get() is None:
        failed.append(f'{kind}: {why()}')
if failed:
    print('compiled kernels: not available, falling back to torch:', '; '.join(failed))
else:
    print('compiled kernels: built, in', csrc.build_dir('ekf').parent.parent)
" || echo "compiled kernels: not available, falling back to torch (the build check itself failed)"
