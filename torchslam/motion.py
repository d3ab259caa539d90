"""Odometry motion model of Kollar & Roy (ICRA 2006), eqs. (5)-(9).

A control ``u = (d_trans, d_theta)`` moves the robot forward along its *current* heading, then turns it:

.. math::

    \\delta'_{trans} = \\delta_{trans} + \\mathcal N(0, \\sigma_{\\delta_{trans}}^2),\\quad
    \\sigma_{\\delta_{trans}} = \\sigma_{trans} |\\delta_{trans}| + f_{trans}            \\quad (5)

    \\delta'_{\\theta} = \\delta_{\\theta} + \\mathcal N(0, \\sigma_{\\delta_\\theta}^2),\\quad
    \\sigma_{\\delta_\\theta} = \\sigma_{\\theta} |\\delta_{\\theta}| + f_{\\theta}      \\quad (6)

    x' = x + \\delta'_{trans} \\cos\\theta \\quad (7) \\qquad
    y' = y + \\delta'_{trans} \\sin\\theta \\quad (8) \\qquad
    \\theta' = \\theta + \\delta'_{\\theta} \\quad (9)

The paper writes ``N(0, d * sigma)`` and states that the *standard deviation* is proportional to the
commanded amount; we follow the text. ``f_trans`` and ``f_theta`` are an optional additive noise floor
(default 0, i.e. exactly the paper's model), see ``docs/model.md``.

Example:
    >>> import torch
    >>> from torchslam.motion import MotionModel
    >>> model = MotionModel(sigma_trans=0.05, sigma_theta=0.3)
    >>> pose = torch.zeros(1, 3)
    >>> model(pose, torch.tensor([[1.0, 0.5]]))
    tensor([[1.0000, 0.0000, 0.5000]])
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from .geometry import wrap_angle
from .types import Control, Pose


def _buffer(value: float | Tensor) -> Tensor:
    # a tensor is kept as given (not detached) so that gradients flow back to the caller's parameter
    return value if isinstance(value, Tensor) else torch.tensor(float(value), dtype=torch.float64)


class MotionModel(nn.Module):
    """Translate-then-rotate odometry model with noise std proportional to the command.

    Args:
        sigma_trans: translational noise per metre commanded [m/m].
        sigma_theta: rotational noise per radian commanded [rad/rad].
        floor_trans: additive translational noise std per control step [m].
        floor_theta: additive rotational noise std per control step [rad].

    The four parameters are registered buffers (scalars); they follow the dtype and device of the inputs
    at call time. To differentiate with respect to them, pass tensors that require grad (they are kept,
    not copied) or call ``requires_grad_()`` on the buffers.
    """

    sigma_trans: Tensor
    sigma_theta: Tensor
    floor_trans: Tensor
    floor_theta: Tensor

    def __init__(
        self,
        sigma_trans: float | Tensor = 0.05,
        sigma_theta: float | Tensor = 0.3,
        floor_trans: float | Tensor = 0.0,
        floor_theta: float | Tensor = 0.0,
    ) -> None:
        super().__init__()
        for name, value in (
            ("sigma_trans", sigma_trans),
            ("sigma_theta", sigma_theta),
            ("floor_trans", floor_trans),
            ("floor_theta", floor_theta),
        ):
            buf = _buffer(value)
            if not torch.isfinite(buf).all() or (buf < 0).any():
                raise ValueError(f"{name}: must be finite and >= 0, got {float(buf)}")
            self.register_buffer(name, buf)

    def forward(self, pose: Pose, control: Control) -> Pose:
        """Noise-free motion g(x, u), eqs. (7)-(9).

        Args:
            pose: ``(B, 3)`` [m, m, rad].
            control: ``(B, 2)`` (d_trans [m], d_theta [rad]).

        Returns:
            ``(B, 3)`` pose after the motion; heading wrapped to ``(-pi, pi]``.
        """
        x, y, th = pose.unbind(-1)
        dt, dth = control.unbind(-1)
        return torch.stack((x + dt * torch.cos(th), y + dt * torch.sin(th), wrap_angle(th + dth)), dim=-1)

    def jacobians(self, pose: Pose, control: Control) -> tuple[Tensor, Tensor]:
        """Jacobians of eqs. (7)-(9) at the *prior* pose.

        Returns:
            G: ``(B, 3, 3)`` d g / d pose.
            V: ``(B, 3, 2)`` d g / d control.
        """
        th = pose[..., 2]
        dt = control[..., 0]
        c, s = torch.cos(th), torch.sin(th)
        one, zero = torch.ones_like(th), torch.zeros_like(th)
        G = torch.stack(
            (
                torch.stack((one, zero, -dt * s), -1),
                torch.stack((zero, one, dt * c), -1),
                torch.stack((zero, zero, one), -1),
            ),
            dim=-2,
        )
        V = torch.stack(
            (torch.stack((c, zero), -1), torch.stack((s, zero), -1), torch.stack((zero, one), -1)), dim=-2
        )
        return G, V

    def noise_std(self, control: Control) -> Tensor:
        """Standard deviation of the realised control, eqs. (5)-(6).

        Args:
            control: ``(B, 2)``.

        Returns:
            ``(B, 2)`` std of (d_trans, d_theta).
        """
        sigma = torch.stack((self.sigma_trans, self.sigma_theta)).to(control)
        floor = torch.stack((self.floor_trans, self.floor_theta)).to(control)
        return sigma * control.abs() + floor

    def control_cov(self, control: Control) -> Tensor:
        """``(B, 2, 2)`` diagonal covariance M of the realised control."""
        return torch.diag_embed(self.noise_std(control).square())

    def process_cov(self, pose: Pose, control: Control) -> Tensor:
        """``(B, 3, 3)`` process noise in pose space, ``Q = V M V^T``."""
        _, V = self.jacobians(pose, control)
        return V @ self.control_cov(control) @ V.mT

    def sample(self, pose: Pose, control: Control, eps: Tensor) -> tuple[Pose, Control]:
        """Noisy motion with the standard-normal draws ``eps`` held by the caller.

        Args:
            pose: ``(B, 3)`` true pose.
            control: ``(B, 2)`` commanded control.
            eps: ``(B, 2)`` standard-normal draws (common random numbers are the caller's choice).

        Returns:
            The new true pose ``(B, 3)`` and the realised control ``(B, 2)``.
        """
        realised = control + self.noise_std(control) * eps
        return self(pose, realised), realised
