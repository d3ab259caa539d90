"""Tests of the range-bearing sensor: h and its inverse, Jacobians, gradients, visibility, wrapping."""

from __future__ import annotations

import math

import pytest
import torch
from torch.func import jacrev, vmap

from torchslam import RangeBearingSensor

F64 = torch.float64
DTYPES = [(torch.float64, 1e-12), (torch.float32, 1e-4)]


def _scene(B: int, L: int, dtype: torch.dtype, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """Random poses ``(B, 3)`` and landmarks ``(B, L, 2)`` between 0.5 m and 5 m from the robot."""
    gen = torch.Generator().manual_seed(seed)
    pose = torch.randn(B, 3, generator=gen, dtype=dtype) * torch.tensor([2.0, 2.0, 1.5], dtype=dtype)
    r = 0.5 + 4.5 * torch.rand(B, L, generator=gen, dtype=dtype)
    a = (2 * torch.rand(B, L, generator=gen, dtype=dtype) - 1) * math.pi
    landmarks = pose[:, None, :2] + r[..., None] * torch.stack((torch.cos(a), torch.sin(a)), -1)
    return pose, landmarks


def _h_jacobians_autograd(sensor: RangeBearingSensor, pose, landmarks):
    """``(B, L, 2, 3)`` and ``(B, L, 2, 2)`` by jacrev, vmapped over landmarks and the batch."""

    def h(p, m):
        return sensor(p[None], m[None, None])[0, 0]

    per_landmark = vmap(jacrev(h, argnums=(0, 1)), in_dims=(None, 0))
    return vmap(per_landmark)(pose, landmarks)


@pytest.mark.parametrize("dtype, tol", DTYPES)
def test_h_jacobians_match_autograd(dtype: torch.dtype, tol: float) -> None:
    sensor = RangeBearingSensor()
    pose, landmarks = _scene(8, 5, dtype)
    Hx, Hm = sensor.jacobians(pose, landmarks)
    Hx_auto, Hm_auto = _h_jacobians_autograd(sensor, pose, landmarks)
    assert Hx.shape == (8, 5, 2, 3) and Hm.shape == (8, 5, 2, 2)
    torch.testing.assert_close(Hx, Hx_auto, rtol=tol, atol=tol)
    torch.testing.assert_close(Hm, Hm_auto, rtol=tol, atol=tol)


@pytest.mark.parametrize("dtype, tol", DTYPES)
def test_inverse_jacobians_match_autograd(dtype: torch.dtype, tol: float) -> None:
    sensor = RangeBearingSensor()
    pose, landmarks = _scene(8, 5, dtype, seed=1)
    z = sensor(pose, landmarks)

    def f(p, zz):
        return sensor.inverse(p[None], zz[None, None])[0, 0]

    Gx_auto, Gz_auto = vmap(vmap(jacrev(f, argnums=(0, 1)), in_dims=(None, 0)))(pose, z)
    Gx, Gz = sensor.inverse_jacobians(pose, z)
    assert Gx.shape == (8, 5, 2, 3) and Gz.shape == (8, 5, 2, 2)
    torch.testing.assert_close(Gx, Gx_auto, rtol=tol, atol=tol)
    torch.testing.assert_close(Gz, Gz_auto, rtol=tol, atol=tol)


def test_gradcheck_h_and_inverse() -> None:
    sensor = RangeBearingSensor()
    pose, landmarks = _scene(2, 3, F64, seed=2)
    z = sensor(pose, landmarks)
    assert torch.autograd.gradcheck(
        sensor, (pose.clone().requires_grad_(), landmarks.clone().requires_grad_()), eps=1e-6, atol=1e-8
    )
    assert torch.autograd.gradcheck(
        sensor.inverse, (pose.clone().requires_grad_(), z.clone().requires_grad_()), eps=1e-6, atol=1e-8
    )


@pytest.mark.parametrize("dtype, tol", DTYPES)
def test_inverse_of_h_is_identity(dtype: torch.dtype, tol: float) -> None:
    sensor = RangeBearingSensor()
    pose, landmarks = _scene(16, 6, dtype, seed=3)
    z = sensor(pose, landmarks)
    torch.testing.assert_close(sensor.inverse(pose, z), landmarks, rtol=0, atol=10 * tol)
    # and the other way round, for measurements in range with bearings in (-pi, pi]
    torch.testing.assert_close(sensor(pose, sensor.inverse(pose, z)), z, rtol=0, atol=10 * tol)


def test_h_values() -> None:
    sensor = RangeBearingSensor()
    pose = torch.tensor([[1.0, 1.0, math.pi / 2]], dtype=F64)
    lm = torch.tensor([[[4.0, 5.0], [1.0, 3.0], [-1.0, 1.0]]], dtype=F64)
    expected = torch.tensor(
        [[[5.0, math.atan2(4.0, 3.0) - math.pi / 2], [2.0, 0.0], [2.0, math.pi / 2]]], dtype=F64
    )
    torch.testing.assert_close(sensor(pose, lm), expected, rtol=0, atol=1e-12)


def test_noise_cov_keeps_float64_precision() -> None:
    """R in float64 must be built from the Python floats passed, not from their float32 roundings."""
    sensor = RangeBearingSensor(sigma_range=0.1, sigma_bearing=0.035)
    R = sensor.noise_cov(torch.zeros(1, dtype=F64))
    assert R.dtype == F64
    torch.testing.assert_close(R, torch.diag(torch.tensor([0.1**2, 0.035**2], dtype=F64)), rtol=1e-15, atol=0)


def test_sample_statistics() -> None:
    """``sample`` adds N(0, R) (5 standard errors on mean and std) and wraps the bearing."""
    n = 100_000
    sensor = RangeBearingSensor(sigma_range=0.2, sigma_bearing=0.05)
    pose = torch.zeros(n, 3, dtype=F64)
    lm = torch.tensor([3.0, 1.0], dtype=F64).expand(n, 1, 2)
    eps = torch.randn(n, 1, 2, generator=torch.Generator().manual_seed(5), dtype=F64)
    z = sensor.sample(pose, lm, eps)[:, 0]
    std = torch.tensor([0.2, 0.05], dtype=F64)
    zhat = sensor(pose[:1], lm[:1])[0, 0]
    assert ((z.mean(0) - zhat).abs() <= 5 * std / math.sqrt(n)).all()
    assert ((z.std(0) - std).abs() <= 5 * std / math.sqrt(2 * n)).all()


def test_visibility_max_range_min_range_and_fov() -> None:
    sensor = RangeBearingSensor(max_range=5.0, min_range=0.5, fov=math.pi / 2)
    pose = torch.tensor([[0.0, 0.0, 0.0], [1.0, 1.0, math.pi]], dtype=F64)
    # ranges and bearings relative to each pose
    rb = torch.tensor(
        [
            [4.9, 0.0],  # in range, straight ahead
            [5.1, 0.0],  # beyond max range
            [0.4, 0.0],  # inside min range
            [2.0, 0.7],  # inside fov / 2 = 0.785
            [2.0, -0.7],
            [2.0, 0.9],  # outside the fov
            [2.0, -0.9],
            [2.0, math.pi],  # behind
        ],
        dtype=F64,
    )
    lm = sensor.inverse(pose, rb.expand(2, -1, -1))
    expected = torch.tensor([True, False, False, True, True, False, False, False]).expand(2, -1)
    assert torch.equal(sensor.visible(pose, lm), expected)
    # omnidirectional: only the range limits matter
    omni = RangeBearingSensor(max_range=5.0, min_range=0.5)
    expected_omni = torch.tensor([True, False, False, True, True, True, True, True]).expand(2, -1)
    assert torch.equal(omni.visible(pose, lm), expected_omni)


def test_bearing_wraps_near_pi() -> None:
    """Landmarks just either side of the +-pi cut: bearings stay in (-pi, pi], Jacobians are smooth."""
    sensor = RangeBearingSensor()
    delta = 1e-3  # [rad]
    th = 0.3
    pose = torch.tensor([[0.5, -0.5, th]], dtype=F64)
    angles = torch.tensor([th + math.pi - delta, th + math.pi + delta, th - math.pi + delta], dtype=F64)
    lm = pose[:, None, :2] + 2.0 * torch.stack((torch.cos(angles), torch.sin(angles)), -1)
    b = sensor(pose, lm)[0, :, 1]
    torch.testing.assert_close(
        b, torch.tensor([math.pi - delta, -math.pi + delta, -math.pi + delta], dtype=F64)
    )
    assert ((b > -math.pi) & (b <= math.pi)).all()
    Hx, Hm = sensor.jacobians(pose, lm)
    Hx_auto, Hm_auto = _h_jacobians_autograd(sensor, pose, lm)
    torch.testing.assert_close(Hx, Hx_auto, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(Hm, Hm_auto, rtol=1e-12, atol=1e-12)
    # the derivative does not jump across the cut
    torch.testing.assert_close(Hx[0, 0], Hx[0, 1], rtol=0, atol=5e-3)
    # a noisy sample across the cut is wrapped back into (-pi, pi]
    z = sensor.sample(pose, lm[:, :1], torch.tensor([[[0.0, 2 * delta / 0.035]]], dtype=F64))
    torch.testing.assert_close(z[0, 0, 1], torch.tensor(-math.pi + delta, dtype=F64), rtol=0, atol=1e-9)


def test_robot_on_landmark_is_finite() -> None:
    """A landmark exactly at the robot: finite h, Jacobians and autograd gradients; not visible."""
    sensor = RangeBearingSensor()
    pose = torch.tensor([[1.0, 2.0, 0.3]], dtype=F64, requires_grad=True)
    lm = torch.tensor([[[1.0, 2.0], [4.0, 6.0]]], dtype=F64, requires_grad=True)
    z = sensor(pose, lm)
    assert torch.isfinite(z).all()
    Hx, Hm = sensor.jacobians(pose, lm)
    assert torch.isfinite(Hx).all() and torch.isfinite(Hm).all()
    g_pose, g_lm = torch.autograd.grad(z.sum(), (pose, lm), retain_graph=True)
    assert torch.isfinite(g_pose).all() and torch.isfinite(g_lm).all()
    # the far landmark's gradient is the same as without the degenerate one
    g_far = torch.autograd.grad(sensor(pose, lm[:, 1:]).sum(), lm)[0]
    torch.testing.assert_close(g_lm[0, 1], g_far[0, 1], rtol=0, atol=0)
    for J in (Hx, Hm):
        grads = torch.autograd.grad(J.sum(), (pose, lm), retain_graph=True, allow_unused=True)
        assert all(g is None or torch.isfinite(g).all() for g in grads)
    assert sensor.visible(pose, lm).tolist() == [[False, True]]
    # the inverse model at zero range is finite as well
    zero = torch.zeros(1, 1, 2, dtype=F64, requires_grad=True)
    m = sensor.inverse(pose, zero)
    torch.testing.assert_close(m[0, 0], pose[0, :2])
    assert all(torch.isfinite(g).all() for g in torch.autograd.grad(m.sum(), (pose, zero)))


@pytest.mark.parametrize("field", ["sigma_range", "sigma_bearing"])
@pytest.mark.parametrize("bad", [0.0, -0.1, float("nan"), float("inf")])
def test_invalid_noise_raises_naming_the_field(field: str, bad: float) -> None:
    with pytest.raises(ValueError, match=field):
        RangeBearingSensor(**{field: bad})


@pytest.mark.parametrize("field", ["max_range", "fov", "min_range"])
def test_invalid_geometry_raises_naming_the_field(field: str) -> None:
    with pytest.raises(ValueError, match=field):
        RangeBearingSensor(**{field: -1.0})
    with pytest.raises(ValueError, match=field):
        RangeBearingSensor(**{field: float("nan")})


def test_min_range_above_max_range_raises() -> None:
    with pytest.raises(ValueError, match="min_range"):
        RangeBearingSensor(max_range=1.0, min_range=2.0)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("max_range, min_range", [(6.0, 0.05), (0.3, 0.1), (5.0, 0.0), (1e-7, 0.0)])
def test_visible_squared_ranges_match_sqrt_ranges_at_the_boundary(dtype, max_range, min_range) -> None:
    """The omnidirectional ``visible`` (squared ranges vs :func:`sqrt_bound`) selects exactly what the
    ranges of ``forward`` compared with the limits select, for the floats either side of each limit."""
    from torchslam.geometry import sqrt_bound

    sensor = RangeBearingSensor(max_range=max_range, min_range=min_range)
    inf = torch.tensor(math.inf, dtype=dtype)
    qs = [torch.tensor([0.0, 1e-13, 1e-12, 2e-12], dtype=dtype)]
    for v in (max_range, min_range):
        c = torch.tensor(v, dtype=dtype).square().repeat(64)
        up, down = [c], [c]
        for _ in range(63):
            up.append(torch.nextafter(up[-1], inf))
            down.append(torch.nextafter(down[-1], -inf))
        qs += [torch.stack(up)[:, 0], torch.stack(down)[:, 0].clamp_min(0.0)]
    q = torch.cat(qs)
    # landmarks whose squared distance from the origin is exactly q: (x, 0) with x = sqrt(q) is not
    # exact, so compare on the q the sensor itself computes
    lm = torch.stack((q.sqrt(), torch.zeros_like(q)), -1)[None]
    pose = torch.zeros(1, 3, dtype=dtype)
    r = sensor(pose, lm)[..., 0]
    expected = (r <= max_range) & (r >= min_range)
    assert torch.equal(sensor.visible(pose, lm), expected)
    # the bounds themselves: fl(sqrt(c_hi)) <= v < fl(sqrt(next(c_hi))), likewise for c_lo
    v = torch.tensor(max_range, dtype=dtype)
    c_hi = torch.tensor(sqrt_bound(max_range, dtype, upper=True), dtype=dtype)
    assert c_hi.sqrt() <= v < torch.nextafter(c_hi, inf).sqrt()
    v = torch.tensor(min_range, dtype=dtype)
    c_lo = torch.tensor(sqrt_bound(min_range, dtype, upper=False), dtype=dtype)
    assert c_lo.sqrt() >= v and (c_lo == 0 or torch.nextafter(c_lo, -inf).sqrt() < v)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_visible_and_sample_match_forward(dtype) -> None:
    """Random scenes: ``visible`` equals the range test on ``forward``; ``sample`` equals ``forward`` plus
    the scaled noise, the range bit for bit and the bearing to 1 ulp (vectorised ``atan2``)."""
    sensor = RangeBearingSensor(max_range=4.0, min_range=0.7)
    pose, landmarks = _scene(200, 12, dtype, seed=4)
    z = sensor(pose, landmarks)
    assert torch.equal(sensor.visible(pose, landmarks), (z[..., 0] <= 4.0) & (z[..., 0] >= 0.7))
    eps = torch.randn(200, 12, 2, generator=torch.Generator().manual_seed(6), dtype=dtype)
    s = sensor.sample(pose, landmarks, eps)
    std = torch.stack((sensor.sigma_range, sensor.sigma_bearing)).to(dtype)
    ref = z + std * eps
    assert torch.equal(s[..., 0], ref[..., 0])
    ulp = torch.finfo(dtype).eps * math.pi
    torch.testing.assert_close(
        s[..., 1], torch.atan2(ref[..., 1].sin(), ref[..., 1].cos()), rtol=0, atol=2 * ulp
    )


# the range-proportional noise model (noise_model="proportional") -----------------------------------------
def test_proportional_noise_cov_per_measurement_equals_the_formula() -> None:
    """``R(r) = diag((sigma_range r)^2, sigma_bearing^2)`` per range, ``(..., 2, 2)``, in float64 precision;
    the constant model's R does not depend on the ranges; the proportional one needs them."""
    s_r, s_b = 0.03, 0.02  # [m/m, rad]
    sensor = RangeBearingSensor(sigma_range=s_r, sigma_bearing=s_b, noise_model="proportional")
    assert sensor.proportional and sensor.noise_model == "proportional"
    r = 0.05 + 8.0 * torch.rand(4, 5, generator=torch.Generator().manual_seed(0), dtype=F64)  # [m]
    like = torch.zeros((), dtype=F64)
    R = sensor.noise_cov(like, r)
    assert R.shape == (4, 5, 2, 2) and R.dtype == F64
    expected = torch.zeros(4, 5, 2, 2, dtype=F64)
    expected[..., 0, 0] = (s_r * r) ** 2
    expected[..., 1, 1] = s_b**2
    torch.testing.assert_close(R, expected, rtol=1e-15, atol=0)
    # at 1 m it is the unit covariance diag(sigma_range^2, sigma_bearing^2)
    torch.testing.assert_close(
        sensor.noise_cov(like, torch.ones((), dtype=F64)), sensor.unit_cov(like), rtol=1e-15, atol=0
    )
    assert sensor.noise_cov(torch.zeros((), dtype=torch.float32), r).dtype == torch.float32
    with pytest.raises(ValueError, match="^ranges: the proportional noise model needs the ranges"):
        sensor.noise_cov(like)
    constant = RangeBearingSensor(sigma_range=s_r, sigma_bearing=s_b)
    assert not constant.proportional
    R0 = constant.noise_cov(like)
    assert torch.equal(constant.unit_cov(like), R0)
    assert torch.equal(constant.noise_cov(like, r), R0.expand(4, 5, 2, 2))


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_proportional_sample_std_grows_with_the_true_range(dtype) -> None:
    """At 1 m and 5 m true range the sample's range std is ``sigma_range x r`` and its bearing std
    ``sigma_bearing`` (100,000 draws per range; mean and std within 5 standard errors)."""
    n, s_r, s_b = 100_000, 0.05, 0.02  # [-, m/m, rad]
    sensor = RangeBearingSensor(
        sigma_range=s_r, sigma_bearing=s_b, max_range=10.0, noise_model="proportional"
    )
    pose = torch.zeros(n, 3, dtype=dtype)
    lm = torch.tensor([[0.6, 0.8], [3.0, -4.0]], dtype=dtype).expand(n, 2, 2)  # true ranges 1 m and 5 m
    eps = torch.randn(n, 2, 2, generator=torch.Generator().manual_seed(8), dtype=dtype)
    z = sensor.sample(pose, lm, eps)
    zhat = sensor(pose[:1], lm[:1])[0]
    for k, r in enumerate((1.0, 5.0)):
        std = torch.tensor([s_r * r, s_b], dtype=dtype)
        assert ((z[:, k].mean(0) - zhat[k]).abs() <= 5 * std / math.sqrt(n)).all()
        assert ((z[:, k].std(0) - std).abs() <= 5 * std / math.sqrt(2 * n)).all(), (z[:, k].std(0), std)
    # the same draws through the constant model: the range std is sigma_range at both ranges
    z_c = RangeBearingSensor(sigma_range=s_r, sigma_bearing=s_b, max_range=10.0).sample(pose, lm, eps)
    assert ((z_c[:, :, 0].std(0) - s_r).abs() <= 5 * s_r / math.sqrt(2 * n)).all()
    # exactly: range = r + sigma_range r eps, bearing as in the constant model
    r_true = zhat[:, 0]
    torch.testing.assert_close(
        z[..., 0], r_true + s_r * r_true * eps[..., 0], rtol=0, atol=4 * torch.finfo(dtype).eps
    )
    assert torch.equal(z[..., 1], z_c[..., 1])


def test_noise_model_does_not_change_h_or_its_jacobians() -> None:
    """The noise model is about R only: h, the Jacobians (== autograd) and the inverse model are the
    constant model's, bit for bit."""
    pose, landmarks = _scene(8, 5, F64, seed=9)
    prop = RangeBearingSensor(noise_model="proportional", sigma_range=0.03)
    const = RangeBearingSensor()
    assert torch.equal(prop(pose, landmarks), const(pose, landmarks))
    Hx, Hm = prop.jacobians(pose, landmarks)
    Hx_auto, Hm_auto = _h_jacobians_autograd(prop, pose, landmarks)
    torch.testing.assert_close(Hx, Hx_auto, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(Hm, Hm_auto, rtol=1e-12, atol=1e-12)
    z = prop(pose, landmarks)
    assert all(
        torch.equal(a, b) for a, b in zip(prop.inverse_jacobians(pose, z), const.inverse_jacobians(pose, z))
    )


@pytest.mark.parametrize("bad", ["relative", "Proportional", ""])
def test_invalid_noise_model_raises_naming_the_field(bad: str) -> None:
    with pytest.raises(ValueError, match="^noise_model: must be one of 'constant', 'proportional', got"):
        RangeBearingSensor(noise_model=bad)
