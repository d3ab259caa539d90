#!/usr/bin/env bash
# One set-up command for a fresh machine: creates (or reuses) .venv, installs the pinned CPU torch build
# (constraints.txt) without pulling a CUDA build, then the package in editable mode with its dev extras,
# then builds the optional compiled kernels. Needs Python >= 3.10 and, for the kernels, a C++ compiler.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install --quiet --upgrade pip
# torch: the build pinned in constraints.txt. A plain `pip install torch` on Linux resolves to the CUDA
# build (several GB), so the CPU build is chosen explicitly: a CPU wheel already on this machine's
# find-links (installed without network, then its dependencies), else PyTorch's CPU index (its
# 2.13.0+cpu sorts above PyPI's 2.13.0). For a GPU, name the index of your CUDA version, e.g.
#   TORCH_INDEX_URL=https://download.pytorch.org/whl/cu124 bash scripts/setup.sh
if [ -n "${TORCH_INDEX_URL:-}" ]; then
  .venv/bin/python -m pip install --quiet -c constraints.txt --extra-index-url "$TORCH_INDEX_URL" torch
elif .venv/bin/python -m pip install --quiet --no-index --no-deps -c constraints.txt torch 2>/dev/null; then
  .venv/bin/python -m pip install --quiet -c constraints.txt torch  # its dependencies
else
  .venv/bin/python -m pip install --quiet -c constraints.txt --extra-index-url https://download.pytorch.org/whl/cpu torch
fi
.venv/bin/python -m pip install --quiet -c constraints.txt -e ".[dev]"
.venv/bin/python -c "import torch, torchslam; print('torchslam', torchslam.__version__, 'torch', torch.__version__)"
# Build the optional compiled kernels (torchslam/csrc) now, so that the first training run does not pay
# for it (about 22 s for the three, built in parallel on 2 cores); they land in a cache directory keyed by this
# environment (see torchslam/csrc/__init__.py). Without a compiler or ninja the library falls back to
# torch: reported here, never fatal.
for kind in ekf svm leg; do
  .venv/bin/python -c "from torchslam import csrc; csrc.${kind}_extension()" >/dev/null 2>&1 &
done
wait
.venv/bin/python -c "
from torchslam import csrc
failed = []
for kind, get, why in (('ekf', csrc.ekf_extension, csrc.ekf_extension_error), ('svm', csrc.svm_extension, csrc.svm_extension_error), ('leg', csrc.leg_extension, csrc.leg_extension_error)):
    if get() is None:
        failed.append(f'{kind}: {why()}')
if failed:
    print('compiled kernels: not available, falling back to torch:', '; '.join(failed))
else:
    print('compiled kernels: built, in', csrc.build_dir('ekf').parent.parent)
" || echo "compiled kernels: not available, falling back to torch (the build check itself failed)"
