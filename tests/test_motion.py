"""Tests of the odometry motion model, eqs. (5)-(9): Jacobians, gradients, noise statistics, validation."""

from __future__ import annotations

import math

import pytest
import torch
from torch.func import jacrev, vmap

from torchslam import MotionModel

F64 = torch.float64


def _random_inputs(B: int, dtype: torch.dtype, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)
    pose = torch.randn(B, 3, generator=gen, dtype=dtype) * torch.tensor([2.0, 2.0, 1.0], dtype=dtype)
    # commands away from 0 (|.| in the noise std has a kink there), both signs
    sign = torch.where(torch.rand(B, 2, generator=gen, dtype=dtype) < 0.5, -1.0, 1.0).to(dtype)
    control = sign * (0.1 + torch.rand(B, 2, generator=gen, dtype=dtype))
    return pose, control


def test_move_then_turn() -> None:
    """Eqs. (7)-(9): translate along the *prior* heading, then turn."""
    model = MotionModel()
    pose = torch.tensor([[1.0, 2.0, math.pi / 2]], dtype=F64)
    out = model(pose, torch.tensor([[3.0, -math.pi / 2]], dtype=F64))
    torch.testing.assert_close(out, torch.tensor([[1.0, 5.0, 0.0]], dtype=F64), rtol=0, atol=1e-12)


def test_heading_is_wrapped() -> None:
    model = MotionModel()
    pose = torch.tensor([[0.0, 0.0, 3.0]], dtype=F64)
    out = model(pose, torch.tensor([[0.0, 0.5]], dtype=F64))
    assert -math.pi < out[0, 2] <= math.pi
    torch.testing.assert_close(out[0, 2], torch.tensor(3.5 - 2 * math.pi, dtype=F64), rtol=0, atol=1e-12)


@pytest.mark.parametrize("dtype, tol", [(torch.float64, 1e-12), (torch.float32, 1e-5)])
def test_jacobians_match_autograd(dtype: torch.dtype, tol: float) -> None:
    model = MotionModel(sigma_trans=0.1, sigma_theta=0.2)
    pose, control = _random_inputs(64, dtype)

    def g(p: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        return model(p[None], u[None])[0]

    G_auto, V_auto = vmap(jacrev(g, argnums=(0, 1)))(pose, control)
    G, V = model.jacobians(pose, control)
    assert G.shape == (64, 3, 3) and V.shape == (64, 3, 2)
    assert G.dtype == dtype and V.dtype == dtype
    torch.testing.assert_close(G, G_auto, rtol=tol, atol=tol)
    torch.testing.assert_close(V, V_auto, rtol=tol, atol=tol)


def test_process_cov_is_V_M_Vt() -> None:
    model = MotionModel(sigma_trans=0.1, sigma_theta=0.2, floor_trans=0.01, floor_theta=0.02)
    pose, control = _random_inputs(16, F64)
    _, V = model.jacobians(pose, control)
    std = torch.stack((0.1 * control[:, 0].abs() + 0.01, 0.2 * control[:, 1].abs() + 0.02), dim=-1)
    M = torch.diag_embed(std.square())
    torch.testing.assert_close(model.control_cov(control), M, rtol=1e-6, atol=0)
    torch.testing.assert_close(model.process_cov(pose, control), V @ M @ V.mT, rtol=1e-6, atol=0)


def test_noise_parameters_keep_float64_precision() -> None:
    """The noise parameters are documented as float64 buffers: a float64 caller must get exactly
    ``sigma * |u| + floor`` with the Python floats it passed, not their float32 roundings."""
    model = MotionModel(sigma_trans=0.05, sigma_theta=0.3, floor_trans=0.01, floor_theta=0.002)
    control = torch.tensor([[1.0, -0.7]], dtype=F64)
    expected = torch.tensor([[0.05 * 1.0 + 0.01, 0.3 * 0.7 + 0.002]], dtype=F64)
    torch.testing.assert_close(model.noise_std(control), expected, rtol=1e-15, atol=0)
    for name in ("sigma_trans", "sigma_theta", "floor_trans", "floor_theta"):
        assert getattr(model, name).dtype == torch.float64, name


def test_gradcheck_sample_wrt_pose_control_and_noise_parameters() -> None:
    """``sample`` with fixed eps is differentiable in pose, control and the four noise buffers."""
    pose, control = _random_inputs(4, F64, seed=1)
    eps = torch.randn(4, 2, generator=torch.Generator().manual_seed(2), dtype=F64)
    params = [torch.tensor(v, dtype=F64) for v in (0.1, 0.2, 0.03, 0.04)]
    model = MotionModel()

    def f(p, u, s_t, s_th, f_t, f_th):
        model.sigma_trans, model.sigma_theta = s_t, s_th
        model.floor_trans, model.floor_theta = f_t, f_th
        return model.sample(p, u, eps)

    inputs = tuple(t.clone().requires_grad_() for t in (pose, control, *params))
    assert torch.autograd.gradcheck(f, inputs, eps=1e-6, atol=1e-8, rtol=1e-6)


def test_gradcheck_forward_wrt_pose_and_control() -> None:
    pose, control = _random_inputs(4, F64, seed=3)
    model = MotionModel()
    inputs = (pose.requires_grad_(), control.requires_grad_())
    assert torch.autograd.gradcheck(model, inputs, eps=1e-6, atol=1e-8, rtol=1e-6)


def test_noise_statistics_match_eqs_5_to_9() -> None:
    """Moments of 200k noisy steps from one pose and control equal eqs. (5)-(9).

    Tolerances are 5 standard errors: mean SE = std / sqrt(n); for a (co)variance
    C_ab = cov(a, b) of normals the SE of the sample estimate is sqrt((C_aa C_bb + C_ab^2) / n).
    """
    n = 200_000
    s_t, s_th, f_t, f_th = 0.1, 0.2, 0.02, 0.01
    model = MotionModel(sigma_trans=s_t, sigma_theta=s_th, floor_trans=f_t, floor_theta=f_th)
    x0, y0, th0 = 1.0, -2.0, 0.4  # [m, m, rad]
    d_t, d_th = 1.5, -0.5  # [m, rad]; a negative turn checks the |.| in eq. (6)
    pose = torch.tensor([[x0, y0, th0]], dtype=F64).expand(n, 3)
    control = torch.tensor([[d_t, d_th]], dtype=F64).expand(n, 2)
    eps = torch.randn(n, 2, generator=torch.Generator().manual_seed(1234), dtype=F64)
    new_pose, realised = model.sample(pose, control, eps)

    std_t = s_t * abs(d_t) + f_t  # eq. (5) [m]
    std_th = s_th * abs(d_th) + f_th  # eq. (6) [rad]
    c, s = math.cos(th0), math.sin(th0)
    # eqs. (7)-(9) are linear in the realised control for a fixed prior pose: exact Gaussian moments
    mean = torch.tensor([x0 + d_t * c, y0 + d_t * s, th0 + d_th], dtype=F64)
    cov = torch.tensor(
        [
            [c * c * std_t**2, c * s * std_t**2, 0.0],
            [c * s * std_t**2, s * s * std_t**2, 0.0],
            [0.0, 0.0, std_th**2],
        ],
        dtype=F64,
    )
    k = 5.0  # standard errors

    def check(samples: torch.Tensor, mean: torch.Tensor, cov: torch.Tensor) -> None:
        m_hat = samples.mean(0)
        centred = samples - m_hat
        c_hat = centred.mT @ centred / (n - 1)
        se_mean = (cov.diagonal() / n).sqrt()
        var = cov.diagonal()
        se_cov = ((var[:, None] * var[None, :] + cov.square()) / n).sqrt()
        assert ((m_hat - mean).abs() <= k * se_mean).all(), (m_hat, mean)
        assert ((c_hat - cov).abs() <= k * se_cov).all(), (c_hat, cov)

    # the realised control, eqs. (5)-(6)
    check(
        realised,
        torch.tensor([d_t, d_th], dtype=F64),
        torch.diag(torch.tensor([std_t, std_th], dtype=F64) ** 2),
    )
    # the pose after the motion, eqs. (7)-(9); no sample crosses the +-pi cut here
    assert new_pose[:, 2].abs().max() < 3.0
    check(new_pose, mean, cov)
    # the filter's process noise Q = V M V^T is exact for this model (linear in the control)
    torch.testing.assert_close(model.process_cov(pose[:1], control[:1])[0], cov, rtol=1e-6, atol=1e-12)


def test_noise_std_is_proportional_to_command_without_floor() -> None:
    """Paper model (floors 0): no noise for a zero command, std linear in |command|."""
    model = MotionModel(sigma_trans=0.05, sigma_theta=0.3)
    control = torch.tensor([[0.0, 0.0], [2.0, -1.0], [-4.0, 2.0]], dtype=F64)
    std = model.noise_std(control)
    torch.testing.assert_close(std[0], torch.zeros(2, dtype=F64), rtol=0, atol=0)
    torch.testing.assert_close(std[2], 2.0 * std[1], rtol=1e-12, atol=0)
    pose = torch.zeros(3, 3, dtype=F64)
    new_pose, realised = model.sample(pose, control, torch.ones(3, 2, dtype=F64))
    torch.testing.assert_close(realised[0], control[0], rtol=0, atol=0)


@pytest.mark.parametrize("field", ["sigma_trans", "sigma_theta", "floor_trans", "floor_theta"])
@pytest.mark.parametrize("bad", [-0.1, float("nan"), float("inf")])
def test_invalid_parameters_raise_naming_the_field(field: str, bad: float) -> None:
    with pytest.raises(ValueError, match=field):
        MotionModel(**{field: bad})
    with pytest.raises(ValueError, match=field):
        MotionModel(**{field: torch.tensor(bad, dtype=F64)})


def test_zero_parameters_are_valid() -> None:
    MotionModel(sigma_trans=0.0, sigma_theta=0.0, floor_trans=0.0, floor_theta=0.0)
