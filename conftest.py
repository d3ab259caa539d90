"""Repository-wide pytest setup.

Tests run torch single-threaded: their tensors are small, where intra-op threading only adds overhead
(and oversubscribes a shared 2-core machine badly); it also keeps floating-point reductions in one order.
"""

import torch


def pytest_configure(config):
    torch.set_num_threads(1)
