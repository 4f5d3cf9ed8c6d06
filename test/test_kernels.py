"""Kernel constants checked numerically: ∫W = 1, ∇W and ∇²W against finite differences."""
import math

import numpy as np
import pytest

from sph_ros.solver.cubic_spline import cubic, cubic_constant, cubic_gradient_factor, cubic_laplacian
from sph_ros.solver.kernels import (kernel_constants, poly6, poly6_gradient_factor, poly6_laplacian,
                                    spiky, spiky_gradient_factor, viscosity_kernel,
                                    viscosity_laplacian)

H = 0.0457


def radial_integral(f, dim, h=H, n=200_000):
    """∫ f(r) dV over the ball of radius h (midpoint rule in r)."""
    r = (np.arange(n) + 0.5) * h / n
    shell = 4 * math.pi * r**2 if dim == 3 else 2 * math.pi * r
    return float(np.sum(np.array([f(x) for x in r]) * shell) * h / n)


@pytest.mark.parametrize("dim", [2, 3])
def test_kernels_integrate_to_one(dim):
    c = kernel_constants(dim, H)
    assert radial_integral(lambda r: poly6(r * r, H * H, c.poly6), dim) == pytest.approx(1, abs=1e-6)
    assert radial_integral(lambda r: spiky(r, H, c.spiky), dim) == pytest.approx(1, abs=1e-6)
    # the viscosity kernel has an integrable 1/r singularity: coarser tolerance
    assert radial_integral(lambda r: viscosity_kernel(r, H, c.viscosity), dim) == pytest.approx(1, abs=1e-3)


@pytest.mark.parametrize("dim", [2, 3])
def test_viscosity_laplacian_moment(dim):
    """Σ (A_j − A_i) ∇²W reproduces ∇²A when ∫ r² ∇²W dV = 2·dim (model.md)."""
    c = kernel_constants(dim, H)
    moment = radial_integral(lambda r: r * r * viscosity_laplacian(r, H, c.viscosity_laplacian), dim)
    assert moment == pytest.approx(2 * dim, rel=1e-6)


def _point(dim, rng):
    while True:
        x = rng.uniform(-H, H, 3)
        if dim == 2:
            x[1] = 0.0
        if 0.05 * H < np.linalg.norm(x) < 0.95 * H:
            return x


def _fd_gradient(f, x, eps=1e-7):
    g = np.zeros(3)
    for k in range(3):
        e = np.zeros(3)
        e[k] = eps
        g[k] = (f(x + e) - f(x - e)) / (2 * eps)
    return g


def _fd_laplacian(f, x, dim, eps=1e-5):
    axes = (0, 1, 2) if dim == 3 else (0, 2)
    total = 0.0
    for k in axes:
        e = np.zeros(3)
        e[k] = eps
        total += (f(x + e) - 2 * f(x) + f(x - e)) / eps**2
    return total


@pytest.mark.parametrize("dim", [2, 3])
def test_gradients_match_finite_differences(dim):
    c = kernel_constants(dim, H)
    rng = np.random.default_rng(dim)
    for _ in range(20):
        x = _point(dim, rng)
        r2 = float(x @ x)
        w6 = lambda p: poly6(float(p @ p), H * H, c.poly6)  # noqa: E731
        ws = lambda p: spiky(float(np.linalg.norm(p)), H, c.spiky)  # noqa: E731
        np.testing.assert_allclose(poly6_gradient_factor(r2, H * H, c.poly6) * x, _fd_gradient(w6, x),
                                   rtol=1e-5, atol=1e-6 * np.abs(_fd_gradient(w6, x)).max())
        np.testing.assert_allclose(spiky_gradient_factor(math.sqrt(r2), H, c.spiky) * x, _fd_gradient(ws, x),
                                   rtol=1e-5, atol=1e-6 * np.abs(_fd_gradient(ws, x)).max())


@pytest.mark.parametrize("dim", [2, 3])
def test_laplacians_match_finite_differences(dim):
    c = kernel_constants(dim, H)
    rng = np.random.default_rng(10 + dim)
    for _ in range(20):
        x = _point(dim, rng)
        r2 = float(x @ x)
        w6 = lambda p: poly6(float(p @ p), H * H, c.poly6)  # noqa: E731
        assert poly6_laplacian(r2, H * H, c.poly6, float(dim)) == pytest.approx(
            _fd_laplacian(w6, x, dim), rel=1e-3, abs=1e-3 * c.poly6 * H**6)
        if dim == 3:  # the 3D viscosity Laplacian is the true Laplacian of its kernel
            wv = lambda p: viscosity_kernel(float(np.linalg.norm(p)), H, c.viscosity)  # noqa: E731
            assert viscosity_laplacian(math.sqrt(r2), H, c.viscosity_laplacian) == pytest.approx(
                _fd_laplacian(wv, x, dim), rel=1e-3)


def test_kernels_vanish_outside_support():
    c = kernel_constants(3, H)
    assert poly6(1.0001 * H * H, H * H, c.poly6) == 0.0
    assert spiky(1.0001 * H, H, c.spiky) == 0.0
    assert spiky_gradient_factor(0.0, H, c.spiky) == 0.0  # no direction at r = 0
    assert viscosity_laplacian(H, H, c.viscosity_laplacian) == 0.0


# ------------------------------------------------------------------ cubic spline (M4)
def _cubic_point(dim, rng):
    """A point inside the support but off the kink at q = ½ (finite differences across it are off)."""
    while True:
        x = _point(dim, rng)
        if abs(np.linalg.norm(x) / H - 0.5) > 0.02:
            return x


@pytest.mark.parametrize("dim", [2, 3])
def test_cubic_spline_integrates_to_one_and_matches_its_derivatives(dim):
    sigma = cubic_constant(dim, H)
    assert radial_integral(lambda r: cubic(r, H, sigma), dim) == pytest.approx(1, abs=1e-6)
    rng = np.random.default_rng(20 + dim)
    w = lambda p: cubic(float(np.linalg.norm(p)), H, sigma)  # noqa: E731
    for _ in range(30):
        x = _cubic_point(dim, rng)
        r = float(np.linalg.norm(x))
        fd = _fd_gradient(w, x)
        np.testing.assert_allclose(cubic_gradient_factor(r, H, sigma) * x, fd, rtol=1e-5,
                                   atol=1e-6 * np.abs(fd).max())
        assert cubic_laplacian(r, H, sigma, float(dim)) == pytest.approx(_fd_laplacian(w, x, dim), rel=1e-3,
                                                                         abs=1e-4 * sigma / H**2)
    assert cubic(H, H, sigma) == 0.0 and cubic_gradient_factor(0.0, H, sigma) == 0.0
    assert cubic(0.0, H, sigma) == sigma  # W(0) = σ
