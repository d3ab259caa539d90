"""The compiled backend of :class:`~torchslam.ekf.EKFSLAM`: when a call may use the C++ loops, and the
calls into them.

Compiled backend (``backend="auto"`` or ``"cpp"``): the filter written as one C++ loop over filters
(:mod:`torchslam.csrc`, ``ekf_update.cpp``) that keeps a filter's covariance in cache while it works on
it. It is used only where it computes the same thing as the torch code: CPU, float32/float64, one dtype
and contiguous tensors, no autograd (``torch.is_grad_enabled()`` and an input requiring grad sends the
call to torch), ``joseph="expanded"``, ``update="sequential"`` (the other modes run torch throughout),
``update_iterations=1`` for the updates (the iterated update runs torch; the prediction's writes stay compiled),
either noise model (the kernels scale ``R`` to each landmark's range).
The torch code stays the reference; the two agree to rounding (float64 to ~1e-12, tested). It assumes, as
every step of the filter guarantees, a symmetric covariance. Where it applies:

* :meth:`EKFSLAM.step` runs the prediction and the sequential update of each filter in one pass over its
  covariance (kernel ``step``), provided the motion model is a :class:`MotionModel` whose prediction
  methods are not overridden (eqs. 5-9 are hard-coded) and its four noise parameters can be read as
  plain numbers: scalars that do not require grad while autograd is on (otherwise ``step`` is
  ``predict`` followed by ``update``, each on its own rules below);
* :meth:`EKFSLAM.update` runs the sequential update (fusion and initialisation in slot order) as one loop
  (kernel ``sequential_update``);
* :meth:`EKFSLAM.predict` keeps its pose-block algebra in torch and runs the covariance writes
  (heading-row multiples into the x, y rows, mirrored pose columns, the new pose block) compiled
  (kernel ``predict_cov``).
"""

from __future__ import annotations

import warnings
from typing import TYPE_CHECKING

import torch
from torch import Tensor

from .. import csrc
from ..motion import MotionModel
from ..types import Belief, Control, Measurement
from .belief import UpdateInfo

if TYPE_CHECKING:
    from .filter import EKFSLAM

__all__ = ["extension", "motion_params", "step_compiled", "update_compiled"]

_fallback_warned = False  # "auto" warns once per process when the compiled update cannot be built


def new_info(mean: Tensor, init: Tensor) -> UpdateInfo:
    """Uninitialised :class:`UpdateInfo` tensors for ``B`` filters with ``L`` slots (``mean (B, d)``,
    ``init (B, L)``): the compiled kernels write every entry."""
    B, L = init.shape
    return UpdateInfo(
        mean.new_empty(B, L, 2), mean.new_empty(B, L), torch.empty_like(init), torch.empty_like(init),
        torch.empty_like(init),
    )  # fmt: skip


def extension(ekf: EKFSLAM, mean: Tensor, cov: Tensor, *others: Tensor, updates: bool = True):
    """The compiled module if this call can use it (module docstring), else ``None``. ``others``: the
    call's further tensors (same dtype; none may require grad); ``updates``: the call fuses readings
    (the prediction's covariance writes are the same for either error)."""
    if ekf.backend == "torch" or ekf.update_mode != "sequential" or ekf.joseph != "expanded":
        return None
    if updates and ekf.error != "additive":  # the compiled updates implement the additive error only
        return None
    if updates and getattr(ekf, "update_iterations", 1) > 1:  # and the one-step (EKF) update only
        return None
    if csrc.disabled():
        return None
    if mean.device.type != "cpu" or mean.dtype not in (torch.float32, torch.float64):
        return None
    if any(t.dtype != mean.dtype for t in (cov, *others)):
        return None
    if not (mean.is_contiguous() and cov.is_contiguous()):
        return None
    if torch.is_grad_enabled() and any(t.requires_grad for t in (mean, cov, *others)):
        return None
    global _fallback_warned
    ext = csrc.ekf_extension()
    if ext is None and ekf.backend == "auto" and not _fallback_warned:
        _fallback_warned = True  # once per process
        warnings.warn(
            f"torchslam: compiled EKF update unavailable, using torch ({csrc.ekf_extension_error()})",
            RuntimeWarning,
            stacklevel=5,
        )
    return ext


def update_compiled(
    ekf: EKFSLAM, ext, belief: Belief, z: Measurement, visible: Tensor, R: Tensor, overwrite: bool
) -> tuple[Belief, UpdateInfo]:
    """:meth:`EKFSLAM.update` (``update="sequential"``) by the compiled loop: ``mean``, ``cov`` (copies unless ``overwrite``)
    and the new mask are written in place, the diagnostics into fresh tensors (the kernel writes every
    entry)."""
    mean, cov, init = belief
    if not overwrite:
        mean, cov = mean.clone(), cov.clone()
    new_init = init.clone()
    info = new_info(mean, init)
    with torch.no_grad():  # in place on tensors that need no grad (checked by the caller)
        z, visible, prop = z.contiguous(), visible.contiguous(), ekf.sensor.proportional
        ext.sequential_update(mean, cov, new_init, z, visible, R, prop, ekf.gate_threshold, *info)
    return Belief(mean, cov, new_init), info


def motion_params(m: MotionModel) -> tuple[float, float, float, float] | None:
    """``(sigma_trans, sigma_theta, floor_trans, floor_theta)`` of eqs. (5)-(6) as floats for the compiled
    step, or ``None`` where it must not take them: a motion model whose prediction is not
    :class:`MotionModel`'s (the kernel hard-codes eqs. 5-9), non-scalar parameters, or parameters that
    require grad while autograd is on (their gradients would be lost)."""
    if not isinstance(m, MotionModel) or any(
        getattr(type(m), f) is not getattr(MotionModel, f)
        for f in ("forward", "jacobians", "noise_std", "control_cov")
    ):
        return None
    params = (m.sigma_trans, m.sigma_theta, m.floor_trans, m.floor_theta)
    if any(p.numel() != 1 for p in params):
        return None
    if torch.is_grad_enabled() and any(p.requires_grad for p in params):
        return None
    return tuple(float(p) for p in params)  # type: ignore[return-value]


def step_compiled(
    ekf: EKFSLAM,
    ext,
    belief: Belief,
    control: Control,
    z: Measurement,
    visible: Tensor,
    active: Tensor | None,
    R: Tensor,
    motion: tuple[float, float, float, float],
    overwrite: bool,
) -> tuple[Belief, UpdateInfo]:
    """:meth:`EKFSLAM.step` by the compiled kernel: ``mean``, ``cov`` (copies unless ``overwrite``) and the new
    mask are written in place, the diagnostics into fresh tensors (the kernel writes every entry)."""
    mean, cov, init = belief
    if not overwrite:
        mean, cov = mean.clone(), cov.clone()
    new_init = init.clone()
    info = new_info(mean, init)
    act = None if active is None else active.contiguous()
    with torch.no_grad():  # in place on tensors that need no grad (checked by the caller)
        ext.step(
            mean,
            cov,
            new_init,
            control.contiguous(),
            z.contiguous(),
            visible.contiguous(),
            act,
            R,
            ekf.sensor.proportional,
            *motion,
            ekf.gate_threshold,
            *info,
        )
    return Belief(mean, cov, new_init), info
