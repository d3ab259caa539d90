"""Repository-wide pytest setup.

Tests run torch single-threaded: their tensors are small, where intra-op threading only adds overhead
(and oversubscribes a shared 2-core machine badly); it also keeps floating-point reductions in one order.
"""

import torch


def pytest_configure(config):
    torch.set_num_threads(1)


def _missing(module: str) -> bool:
    import importlib.util

    return importlib.util.find_spec(module) is None


# doctest collection imports every module of torchslam/: the optional extras' modules are skipped
# cleanly where their package is absent (their tests skip themselves with importorskip)
collect_ignore_glob = ["torchslam/rl/*"] if _missing("gymnasium") else []
if _missing("stable_baselines3"):
    collect_ignore_glob += ["torchslam/rl/sb3.py", "torchslam/rl/export.py"]
