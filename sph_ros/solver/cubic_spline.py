"""The cubic spline (M4) kernel, one kernel for density and every gradient (Monaghan 1992;
the normalisation of Bender & Koschier 2015 and SPlisHSPlasH, support h, q = r/h).

    W(q)  = σ (6q³ − 6q² + 1)   for q ≤ ½
            σ 2(1 − q)³          for ½ < q ≤ 1, 0 beyond,
    σ     = 8/(π h³) in 3D, 40/(7π h²) in 2D (1/m^dim).

Scalar Numba functions of the distance r (m); the pair loops of ``dfsph`` call these
same functions, so the kernel tests test what the solver uses.
"""
from __future__ import annotations

import math

from numba import njit


def cubic_constant(dim, h):
    """σ of the cubic spline for support ``h`` (m) in ``dim`` dimensions, 1/m^dim."""
    if dim == 3:
        return 8.0 / (math.pi * h ** 3)
    if dim == 2:
        return 40.0 / (7.0 * math.pi * h ** 2)
    raise ValueError(f"dim must be 2 or 3, got {dim}")


@njit(inline="always", cache=True)
def cubic(r, h, sigma):
    """W(r), 1/m^dim, written as σ (2 s³ − 8 a³), s = max(1 − q, 0), a = max(½ − q, 0): the two
    pieces of the module docstring's W without a branch, so that the pair loops vectorise."""
    q = r / h
    s = max(1.0 - q, 0.0)
    a = max(0.5 - q, 0.0)
    return sigma * (2.0 * s * s * s - 8.0 * a * a * a)


# r below which a pair is the particle with itself (m): g's numerator is exactly 0 there
_SELF = 1e-30


@njit(inline="always", cache=True)
def cubic_gradient_factor(r, h, sigma):
    """g such that ∇W = g · r (vector r = x_i − x_j): g = W'(r)/r = σ (24 a² − 6 s²)/(h r),
    1/m^(dim+2) (for q ≤ ½ that is σ (18q − 12)/h²); 0 at r = 0 (24/4 − 6 = 0 exactly), branch-free
    as ``cubic``."""
    q = r / h
    s = max(1.0 - q, 0.0)
    a = max(0.5 - q, 0.0)
    return sigma * (24.0 * a * a - 6.0 * s * s) / (h * max(r, _SELF))


@njit(inline="always", cache=True)
def cubic_laplacian(r, h, sigma, dim):
    """∇²W = W'' + (dim − 1) W'/r, 1/m^(dim+2) (the colour-field curvature of surface tension):
    W'' = σ/h² (12 s − 48 a) (for q ≤ ½: 36q − 12) and W'/r = σ/h² (18q − 12) for q ≤ ½ (its
    limit at r = 0, where a particle's own term needs it), −6 s²/q beyond; the two are selected,
    not branched to, so that the pair loop vectorises."""
    q = r / h
    s = max(1.0 - q, 0.0)
    a = max(0.5 - q, 0.0)
    slope = 18.0 * q - 12.0 if q <= 0.5 else -6.0 * s * s / max(q, 0.5)
    return sigma / (h * h) * ((12.0 * s - 48.0 * a) + (dim - 1.0) * slope)
