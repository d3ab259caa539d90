"""Optional compiled kernels, built on first use with ``torch.utils.cpp_extension`` (JIT, ninja + a C++
compiler) into torch's per-user extension cache (``$TORCH_EXTENSIONS_DIR``, default
``~/.cache/torch_extensions``).

:func:`ekf_extension` returns the EKF-SLAM kernels of ``ekf_update.cpp`` (``step``: prediction and
sequential update of each filter in one pass, used by ``EKFSLAM.step``; ``sequential_update`` and
``predict_cov``, used by ``EKFSLAM.update`` and ``EKFSLAM.predict``; when each applies: see
:mod:`torchslam.ekf` and :class:`torchslam.ekf.EKFSLAM`, ``backend``) and :func:`svm_extension` the SVM
inference of ``svm_predict.cpp`` (see :class:`torchslam.policy.SVMClassifier`), or ``None`` when they
cannot be built; :func:`ekf_extension_error` / :func:`svm_extension_error` then say why.
``TORCHSLAM_NO_EXT=1`` disables them without trying. The build runs at most once per process.
"""

from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path
from types import ModuleType

_SOURCES = {
    "ekf": ("torchslam_ekf_update", "ekf_update.cpp"),
    "svm": ("torchslam_svm_predict", "svm_predict.cpp"),
}
_states: dict[str, dict[str, object]] = {name: {} for name in _SOURCES}  # "module" or "error", once tried


def disabled() -> bool:
    """``TORCHSLAM_NO_EXT`` set to anything but ``""`` / ``"0"``: compiled kernels are not used."""
    return os.environ.get("TORCHSLAM_NO_EXT", "") not in ("", "0")


def _extension(kind: str) -> ModuleType | None:
    if disabled():
        return None
    state = _states[kind]
    if not state:
        name, file = _SOURCES[kind]
        source = Path(__file__).with_name(file)
        try:
            from torch.utils.cpp_extension import load

            if not source.is_file():
                raise FileNotFoundError(f"{source} is missing from this installation")
            # `pip install ninja` puts ninja beside the interpreter, which is not on PATH when a
            # virtualenv's python is run without activating it; torch looks for ninja on PATH
            bin_dir = str(Path(sys.executable).parent)
            if shutil.which("ninja") is None and shutil.which("ninja", path=bin_dir) is not None:
                os.environ["PATH"] = bin_dir + os.pathsep + os.environ.get("PATH", "")
            # -fopenmp: at::parallel_for (OpenMP in torch's CPU builds) splits the batch over
            # torch.get_num_threads() threads; without it the loops run on one thread
            state["module"] = load(
                name=name,
                sources=[str(source)],
                extra_cflags=["-O3", "-fno-math-errno", "-fopenmp"],
                extra_ldflags=["-fopenmp"],
                verbose=False,
            )
        except Exception as exc:  # no compiler, no ninja, read-only cache, ...: the caller falls back
            msg = " ".join(str(exc).split())
            state["error"] = f"{type(exc).__name__}: {msg[:300]}"
    return state.get("module")  # type: ignore[return-value]


def _error(kind: str) -> str | None:
    if disabled():
        return "disabled by TORCHSLAM_NO_EXT"
    return _states[kind].get("error")  # type: ignore[return-value]


def ekf_extension() -> ModuleType | None:
    """The compiled EKF module (building it on the first call), or ``None`` if disabled or unbuildable."""
    return _extension("ekf")


def ekf_extension_error() -> str | None:
    """Why :func:`ekf_extension` returned ``None`` (``None`` if it was built or not tried yet)."""
    return _error("ekf")


def svm_extension() -> ModuleType | None:
    """The compiled SVM inference of ``svm_predict.cpp`` (see :class:`torchslam.policy.SVMClassifier`)."""
    return _extension("svm")


def svm_extension_error() -> str | None:
    """Why :func:`svm_extension` returned ``None``."""
    return _error("svm")
