"""Range-bearing landmark sensor with known data association.

.. math::

    h(x, m) = \\begin{bmatrix} \\sqrt{\\Delta_x^2 + \\Delta_y^2} \\\\
              \\operatorname{atan2}(\\Delta_y, \\Delta_x) - \\theta \\end{bmatrix},
    \\qquad \\Delta = m - (x, y), \\qquad z = h(x, m) + \\mathcal N(0, R), \\; R = \\operatorname{diag}(\\sigma_r^2, \\sigma_b^2)

Noise models (``noise_model``), with ``r`` the range [m] of the measurement:

* ``"constant"`` (default): ``R = diag(sigma_range^2, sigma_bearing^2)``, ``sigma_range`` in m;
* ``"proportional"``: ``R(r) = diag((sigma_range r)^2, sigma_bearing^2)``, ``sigma_range`` in m/m (the range
  std grows with the distance, the bearing std does not).

Where the proportional ``r`` comes from: the *true* range when the truth is sampled (:meth:`sample`); in
the filter (:mod:`torchslam.ekf`) the *predicted* range ``|m_hat - x_hat|`` in the update (standard EKF
practice: ``R`` is evaluated at the linearisation point and ``dR/dx`` is not part of ``H``) and the
*measured* range in the landmark initialisation (the inverse sensor model has nothing else).

Inverse model (landmark initialisation): ``m = (x + r cos(theta + b), y + r sin(theta + b))``.

A landmark is visible when ``min_range <= r <= max_range`` and ``|b| <= fov / 2``. The minimum range
keeps the bearing well defined (robot on top of a landmark).

Example:
    >>> import torch
    >>> from torchslam.sensor import RangeBearingSensor
    >>> sensor = RangeBearingSensor(max_range=6.0)
    >>> sensor(torch.zeros(1, 3), torch.tensor([[[3.0, 4.0]]]))[0, 0, 0]
    tensor(5.)
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from .geometry import sqrt_bound, wrap_angle
from .types import Landmarks, Measurement, Pose

_EPS_SQ = 1e-12  # [m^2] keeps sqrt/atan2 differentiable for a robot exactly on a landmark
NOISE_MODELS = ("constant", "proportional")


class RangeBearingSensor(nn.Module):
    """Range-bearing sensor.

    Args:
        sigma_range: range noise std [m] (``noise_model="constant"``) or std per metre of range [m/m]
            (``"proportional"``).
        sigma_bearing: bearing noise std [rad].
        max_range: maximum sensing range [m].
        fov: full field of view [rad]; ``2 pi`` means omnidirectional.
        min_range: minimum sensing range [m].
        noise_model: ``"constant"`` or ``"proportional"`` (module docstring).
    """

    sigma_range: Tensor
    sigma_bearing: Tensor

    def __init__(
        self,
        sigma_range: float | Tensor = 0.1,
        sigma_bearing: float | Tensor = 0.035,
        max_range: float = 6.0,
        fov: float = 2 * math.pi,
        min_range: float = 0.05,
        noise_model: str = "constant",
    ) -> None:
        super().__init__()
        if noise_model not in NOISE_MODELS:
            raise ValueError(
                f"noise_model: must be one of {', '.join(map(repr, NOISE_MODELS))}, got {noise_model!r}"
            )
        for name, value in (("sigma_range", sigma_range), ("sigma_bearing", sigma_bearing)):
            buf = value if isinstance(value, Tensor) else torch.tensor(float(value), dtype=torch.float64)
            if not torch.isfinite(buf).all() or (buf <= 0).any():
                raise ValueError(f"{name}: must be finite and > 0, got {float(buf)}")
            self.register_buffer(name, buf)
        for name, value in (("max_range", max_range), ("fov", fov), ("min_range", min_range)):
            if not math.isfinite(value) or value < 0:
                raise ValueError(f"{name}: must be finite and >= 0, got {value}")
        if min_range > max_range:
            raise ValueError(f"min_range: must be <= max_range={max_range}, got {min_range}")
        self.max_range = float(max_range)  # [m]
        self.fov = float(fov)  # [rad]
        self.min_range = float(min_range)  # [m]
        self.noise_model = noise_model

    @property
    def proportional(self) -> bool:
        """The range std is ``sigma_range * r`` (``noise_model="proportional"``)."""
        return self.noise_model == "proportional"

    def unit_cov(self, like: Tensor) -> Tensor:
        """``(2, 2)`` ``diag(sigma_range^2, sigma_bearing^2)`` in the dtype/device of ``like``: the constant
        model's R; the proportional model's R at a range of 1 m (``R(r) = D R(1) D``, ``D = diag(r, 1)``)."""
        return torch.diag(torch.stack((self.sigma_range, self.sigma_bearing)).square()).to(like)

    def noise_cov(self, like: Tensor, ranges: Tensor | None = None) -> Tensor:
        """Measurement noise covariance R in the dtype/device of ``like``.

        Args:
            like: any tensor of the wanted dtype/device.
            ranges: ``(...)`` ranges [m] the noise is evaluated at; required by the proportional model.

        Returns:
            ``(2, 2)`` without ``ranges`` (constant model); ``(..., 2, 2)`` ``diag(s_r^2, sigma_bearing^2)``
            with ``s_r = sigma_range`` (constant) or ``sigma_range * r`` (proportional) otherwise.
        """
        if ranges is None:
            if self.proportional:
                raise ValueError("ranges: the proportional noise model needs the ranges (...) [m]")
            return self.unit_cov(like)
        R = self.unit_cov(like)
        if not self.proportional:
            return R.expand(*ranges.shape, 2, 2)
        std_r = self.sigma_range.to(like) * ranges.to(like)
        var = torch.stack((std_r.square(), R[1, 1].expand_as(std_r)), dim=-1)
        return torch.diag_embed(var)

    def forward(self, pose: Pose, landmarks: Landmarks) -> Measurement:
        """Expected measurement h(x, m).

        Args:
            pose: ``(B, 3)``.
            landmarks: ``(B, L, 2)``.

        Returns:
            ``(B, L, 2)`` (range [m], bearing [rad] in ``(-pi, pi]``).
        """
        d = landmarks - pose[:, None, :2]
        q = (d.square().sum(-1)).clamp_min(_EPS_SQ)
        r = q.sqrt()
        b = wrap_angle(torch.atan2(d[..., 1], d[..., 0]) - pose[:, None, 2])
        return torch.stack((r, b), dim=-1)

    def jacobians(self, pose: Pose, landmarks: Landmarks) -> tuple[Tensor, Tensor]:
        """Jacobians of h.

        Returns:
            Hx: ``(B, L, 2, 3)`` d h / d pose.
            Hm: ``(B, L, 2, 2)`` d h / d landmark (equals ``-Hx[..., :2]``).
        """
        d = landmarks - pose[:, None, :2]
        dx, dy = d.unbind(-1)
        q = (dx.square() + dy.square()).clamp_min(_EPS_SQ)
        r = q.sqrt()
        zero = torch.zeros_like(dx)
        Hx = torch.stack(
            (
                torch.stack((-dx / r, -dy / r, zero), -1),
                torch.stack((dy / q, -dx / q, -torch.ones_like(dx)), -1),
            ),
            dim=-2,
        )
        Hm = -Hx[..., :2]
        return Hx, Hm

    def visible(self, pose: Pose, landmarks: Landmarks) -> Tensor:
        """``(B, L)`` bool: inside ``[min_range, max_range]`` and the field of view.

        The range test compares the squared range with :func:`~torchslam.geometry.sqrt_bound` thresholds
        (no ``sqrt``): the same selection as comparing the range ``r = sqrt(max(q, eps))`` of
        :meth:`forward`, ties included.
        The bearing (``atan2``) is computed only for a field of view narrower than the full circle.
        """
        if self.fov < 2 * math.pi or pose.dtype not in (torch.float32, torch.float64):
            z = self(pose, landmarks)
            vis = (z[..., 0] <= self.max_range) & (z[..., 0] >= self.min_range)
            if self.fov < 2 * math.pi:
                vis = vis & (z[..., 1].abs() <= 0.5 * self.fov)
            return vis
        # r <= max  <=>  max(q, eps) <= c_hi;   r >= min  <=>  max(q, eps) >= c_lo
        dx = landmarks[..., 0] - pose[:, None, 0]
        dy = landmarks[..., 1] - pose[:, None, 1]
        q = dx * dx + dy * dy  # == d.square().sum(-1) of forward(), bit for bit
        c_hi = sqrt_bound(self.max_range, pose.dtype, upper=True)
        c_lo = sqrt_bound(self.min_range, pose.dtype, upper=False)
        eps = float(torch.tensor(_EPS_SQ, dtype=pose.dtype))  # the clamp value as forward() rounds it
        if eps > c_hi:  # every clamped range exceeds max_range
            return torch.zeros_like(q, dtype=torch.bool)
        vis = q <= c_hi
        return vis if eps >= c_lo else vis & (q >= c_lo)

    def sample(self, pose: Pose, landmarks: Landmarks, eps: Tensor) -> Measurement:
        """Noisy measurement ``h(x, m) + R^{1/2} eps`` with caller-held standard normals ``eps (B, L, 2)``;
        the proportional model's range std is ``sigma_range`` times the true range ``r = |h(x, m)|``.

        Range and bearing are computed on contiguous ``(B, L)`` planes: the float operations of
        :meth:`forward` plus the noise, without its strided ``(B, L, 2)`` intermediates (several times
        faster). ``atan2`` then runs vectorised, which can differ from :meth:`forward`'s strided, scalar
        evaluation in the last bit.
        """
        dx = landmarks[..., 0] - pose[:, None, 0]
        dy = landmarks[..., 1] - pose[:, None, 1]
        r = (dx * dx + dy * dy).clamp_min(_EPS_SQ).sqrt()
        b = wrap_angle(torch.atan2(dy, dx) - pose[:, None, 2])
        if self.proportional:
            r = r + (self.sigma_range.to(pose) * r) * eps[..., 0]
        else:
            r = r + self.sigma_range.to(pose) * eps[..., 0]
        b = wrap_angle(b + self.sigma_bearing.to(pose) * eps[..., 1])
        return torch.stack((r, b), dim=-1)

    def inverse(self, pose: Pose, z: Measurement) -> Landmarks:
        """Inverse sensor model: landmark positions ``(B, L, 2)`` from measurements ``(B, L, 2)``."""
        ang = pose[:, None, 2] + z[..., 1]
        return pose[:, None, :2] + z[..., :1] * torch.stack((torch.cos(ang), torch.sin(ang)), -1)

    def inverse_jacobians(self, pose: Pose, z: Measurement) -> tuple[Tensor, Tensor]:
        """Jacobians of the inverse model.

        Returns:
            Gx: ``(B, L, 2, 3)`` d m / d pose.
            Gz: ``(B, L, 2, 2)`` d m / d (range, bearing).
        """
        r = z[..., 0]
        ang = pose[:, None, 2] + z[..., 1]
        c, s = torch.cos(ang), torch.sin(ang)
        one, zero = torch.ones_like(c), torch.zeros_like(c)
        Gx = torch.stack((torch.stack((one, zero, -r * s), -1), torch.stack((zero, one, r * c), -1)), dim=-2)
        Gz = torch.stack((torch.stack((c, -r * s), -1), torch.stack((s, r * c), -1)), dim=-2)
        return Gx, Gz
