"""Optional compiled kernels, built on first use with ``torch.utils.cpp_extension`` (JIT, ninja + a C++
compiler) into torch's per-user extension cache (``$TORCH_EXTENSIONS_DIR``, default
``~/.cache/torch_extensions``).

:func:`ekf_extension` returns the fused sequential EKF-SLAM update of ``ekf_update.cpp`` (see
:class:`torchslam.ekf.EKFSLAM`, ``backend``), or ``None`` when it cannot be built; :func:`ekf_extension_error`
then says why. ``TORCHSLAM_NO_EXT=1`` disables it without trying. The build runs at most once per process.
"""

from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path
from types import ModuleType

_SOURCE = Path(__file__).with_name("ekf_update.cpp")
_NAME = "torchslam_ekf_update"
_state: dict[str, object] = {}  # "module" or "error", once tried


def disabled() -> bool:
    """``TORCHSLAM_NO_EXT`` set to anything but ``""`` / ``"0"``: compiled kernels are not used."""
    return os.environ.get("TORCHSLAM_NO_EXT", "") not in ("", "0")


def ekf_extension() -> ModuleType | None:
    """The compiled module (building it on the first call), or ``None`` if disabled or unbuildable."""
    if disabled():
        return None
    if not _state:
        try:
            from torch.utils.cpp_extension import load

            if not _SOURCE.is_file():
                raise FileNotFoundError(f"{_SOURCE} is missing from this installation")
            # `pip install ninja` puts ninja beside the interpreter, which is not on PATH when a
            # virtualenv's python is run without activating it; torch looks for ninja on PATH
            bin_dir = str(Path(sys.executable).parent)
            if shutil.which("ninja") is None and shutil.which("ninja", path=bin_dir) is not None:
                os.environ["PATH"] = bin_dir + os.pathsep + os.environ.get("PATH", "")
            _state["module"] = load(
                name=_NAME, sources=[str(_SOURCE)], extra_cflags=["-O3", "-fno-math-errno"], verbose=False
            )
        except Exception as exc:  # no compiler, no ninja, read-only cache, ...: the caller falls back
            msg = " ".join(str(exc).split())
            _state["error"] = f"{type(exc).__name__}: {msg[:300]}"
    return _state.get("module")  # type: ignore[return-value]


def ekf_extension_error() -> str | None:
    """Why :func:`ekf_extension` returned ``None`` (``None`` if it was built or not tried yet)."""
    if disabled():
        return "disabled by TORCHSLAM_NO_EXT"
    return _state.get("error")  # type: ignore[return-value]
