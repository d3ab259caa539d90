"""Optional compiled kernels, built on first use with ``torch.utils.cpp_extension`` (JIT, ninja + a C++
compiler) into a cache directory of their own per environment.

:func:`ekf_extension` returns the EKF-SLAM kernels of ``ekf_update.cpp`` (``step``: prediction and
sequential update of each filter in one pass, used by ``EKFSLAM.step``; ``sequential_update`` and
``predict_cov``, used by ``EKFSLAM.update`` and ``EKFSLAM.predict``; when each applies: see
:mod:`torchslam.ekf` and :class:`torchslam.ekf.EKFSLAM`, ``backend``) and :func:`svm_extension` the SVM
inference of ``svm_predict.cpp`` (see :class:`torchslam.policy.SVMClassifier`) and :func:`leg_extension`
the whole-leg forward pass of ``leg_pass.cpp`` (see :meth:`torchslam.rollout.Simulator.leg`), or ``None``
when they cannot be built; :func:`ekf_extension_error` / :func:`svm_extension_error` /
:func:`leg_extension_error` then say why.
``TORCHSLAM_NO_EXT=1`` disables them without trying. The build runs at most once per process.

Cache location (:func:`build_dir`): ``$TORCHSLAM_EXTENSIONS_DIR/<key>/<name>`` if that variable is set,
else ``<root>/torchslam/<key>/<name>`` with ``<root>`` torch's extension root (``$TORCH_EXTENSIONS_DIR``,
default ``~/.cache/torch_extensions``, i.e. ``$XDG_CACHE_HOME/torch_extensions``). ``<name>`` is
``torchslam_ekf_update``, ``torchslam_svm_predict`` or ``torchslam_leg_pass``; ``<key>`` (:func:`cache_key`)
is a 16-digit hash of the torch version, torch's git version and CUDA / ROCm versions, the Python version
and ``sys.prefix`` (the environment), the compiler (``$CXX``) and flags, and the source file's content (with
the sources it includes) and path. The module is
loaded as ``<name>_<key>``, so two environments, two torch builds or two versions of a source never
reuse or overwrite each other's ``.so``; each builds once (the three in parallel: about 22 s on 2 cores) and
later processes load it in about a second. Each source is a library of torch operators (``TORCH_LIBRARY``
under its keyed name, ``torch.ops.<name>_<key>``; the module objects returned here hold those operators),
which needs ATen and the operator registry only, not the C++ API and pybind11 of ``<torch/extension.h>``. Directories of old keys are not removed;
deleting them is always safe.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
from pathlib import Path
from types import ModuleType

_SOURCES = {
    "ekf": ("torchslam_ekf_update", "ekf_update.cpp"),
    "svm": ("torchslam_svm_predict", "svm_predict.cpp"),
    "leg": ("torchslam_leg_pass", "leg_pass.cpp"),
}
# the torch operators each library registers (TORCH_LIBRARY in its source)
_OPS = {
    "ekf": ("sequential_update", "predict_cov", "step"),
    "svm": ("svm_predict",),
    "leg": ("leg_run",),
}
# sources a kernel's source #includes (hashed into its cache key with it)
_INCLUDES = {"leg": ("ekf_update.cpp",)}
# -fopenmp: at::parallel_for (OpenMP in torch's CPU builds) splits the batch over
# torch.get_num_threads() threads; without it the loops run on one thread
_CFLAGS = ("-O3", "-fno-math-errno", "-fopenmp")
_LDFLAGS = ("-fopenmp",)
_states: dict[str, dict[str, object]] = {name: {} for name in _SOURCES}  # "module" or "error", once tried


def disabled() -> bool:
    """``TORCHSLAM_NO_EXT`` set to anything but ``""`` / ``"0"``: compiled kernels are not used."""
    return os.environ.get("TORCHSLAM_NO_EXT", "") not in ("", "0")


def source_path(kind: str) -> Path:
    """The C++ source of ``kind`` (``"ekf"``, ``"svm"`` or ``"leg"``)."""
    return Path(__file__).with_name(_SOURCES[kind][1])


def cache_key(kind: str) -> str:
    """16 hex digits naming the build of ``kind`` for this environment; computed without compiling.

    Hashes the torch version, git version and CUDA / ROCm versions, the Python version, implementation and
    ``sys.prefix``, the compiler (``$CXX``) and flags, the content of the source (empty if missing) and its
    resolved path.
    """
    import torch

    source = source_path(kind)
    content = source.read_bytes() if source.is_file() else b""
    for name in _INCLUDES.get(kind, ()):
        dep = source.with_name(name)
        content += b"\0" + (dep.read_bytes() if dep.is_file() else b"")
    parts = [
        "torchslam-csrc-1",  # bump to invalidate every cache when the build itself changes
        _SOURCES[kind][0],
        f"torch={torch.__version__}",
        f"git={getattr(torch.version, 'git_version', None)}",
        f"cuda={torch.version.cuda}",
        f"hip={getattr(torch.version, 'hip', None)}",
        f"python={sys.version}",
        f"impl={sys.implementation.cache_tag}{getattr(sys, 'abiflags', '')}",
        f"prefix={os.path.realpath(sys.prefix)}",
        f"cxx={os.environ.get('CXX', '')}",
        f"cflags={' '.join(_CFLAGS)}",
        f"ldflags={' '.join(_LDFLAGS)}",
        f"source={hashlib.sha256(content).hexdigest()}",
        # torch's build.ninja records the absolute source path: without it in the key, two checkouts
        # sharing one cache (one venv) would rebuild each other's kernel at every switch
        f"path={os.path.realpath(source)}",
    ]
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:16]


def module_name(kind: str) -> str:
    """The name the module of ``kind`` is built and loaded as: ``<name>_<cache_key(kind)>``."""
    return f"{_SOURCES[kind][0]}_{cache_key(kind)}"


def build_dir(kind: str) -> Path:
    """Where ``kind`` is built (not created here): see the module docstring for the rule."""
    own = os.environ.get("TORCHSLAM_EXTENSIONS_DIR", "")
    if own:
        root = Path(own).expanduser()
    else:
        torch_root = os.environ.get("TORCH_EXTENSIONS_DIR", "")
        if not torch_root:
            from torch.utils.cpp_extension import get_default_build_root

            torch_root = get_default_build_root()
        root = Path(torch_root).expanduser() / "torchslam"
    return root / cache_key(kind) / _SOURCES[kind][0]


def _extension(kind: str) -> ModuleType | None:
    if disabled():
        return None
    state = _states[kind]
    if not state:
        source = source_path(kind)
        try:
            from torch.utils.cpp_extension import load

            if not source.is_file():
                raise FileNotFoundError(f"{source} is missing from this installation")
            # `pip install ninja` puts ninja beside the interpreter, which is not on PATH when a
            # virtualenv's python is run without activating it; torch looks for ninja on PATH
            bin_dir = str(Path(sys.executable).parent)
            if shutil.which("ninja") is None and shutil.which("ninja", path=bin_dir) is not None:
                os.environ["PATH"] = bin_dir + os.pathsep + os.environ.get("PATH", "")
            directory = build_dir(kind)
            directory.mkdir(parents=True, exist_ok=True)
            load(
                name=module_name(kind),
                sources=[str(source)],
                extra_cflags=list(_CFLAGS),
                extra_ldflags=list(_LDFLAGS),
                build_directory=str(directory),
                verbose=False,
                is_python_module=False,  # a library of torch operators, loaded into the process
            )
            state["module"] = _operators(kind)
        except Exception as exc:  # no compiler, no ninja, read-only cache, ...: the caller falls back
            msg = " ".join(str(exc).split())
            state["error"] = f"{type(exc).__name__}: {msg[:300]}"
    return state.get("module")  # type: ignore[return-value]


def _operators(kind: str) -> ModuleType:
    """The operators the loaded library of ``kind`` registered (``torch.ops.<module_name>``), as attributes
    of a module object (each an ``OpOverload``: called directly, without the overload resolution)."""
    import torch

    namespace = getattr(torch.ops, module_name(kind))
    module = ModuleType(module_name(kind))
    for op in _OPS[kind]:
        setattr(module, op, getattr(namespace, op).default)
    return module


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


def leg_extension() -> ModuleType | None:
    """The whole-leg forward pass of ``leg_pass.cpp`` (see :meth:`torchslam.rollout.Simulator.leg`; it
    includes the filter of ``ekf_update.cpp``), or ``None`` if disabled or unbuildable."""
    return _extension("leg")


def leg_extension_error() -> str | None:
    """Why :func:`leg_extension` returned ``None``."""
    return _error("leg")
