"""Recorded logs for replay: the generic :class:`SlamLog` and the adapters that produce it.

- :mod:`torchslam.datasets.log`: :class:`SlamLog` (validated in-memory log) and :class:`LogFormatError`.
- :mod:`torchslam.datasets.mrclam`: the UTIAS MRCLAM text files -> :class:`SlamLog`.
- :mod:`torchslam.datasets.mrclam_odometry`, :mod:`torchslam.datasets.mrclam_sensor`: how MRCLAM robots
  execute their commands and what their cameras read, fitted against Vicon.
- :mod:`torchslam.datasets.npzlog`: the generic ``.npz`` log format (reader and writer).
"""

from .log import LogFormatError, SlamLog
from .mrclam import load_mrclam
from .npzlog import load_npz_log, save_npz_log

__all__ = ["LogFormatError", "SlamLog", "load_mrclam", "load_npz_log", "save_npz_log"]
