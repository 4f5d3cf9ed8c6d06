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
    """W(r), 1/m^dim."""
    q = r / h
    if q >= 1.0:
        return 0.0
    if q <= 0.5:
        return sigma * (6.0 * q * q * (q - 1.0) + 1.0)
    s = 1.0 - q
    return sigma * 2.0 * s * s * s


@njit(inline="always", cache=True)
def cubic_gradient_factor(r, h, sigma):
    """g such that ∇W = g · r (vector r = x_i − x_j): g = W'(r)/r, 1/m^(dim+2); 0 at r = 0."""
    q = r / h
    if q >= 1.0 or r <= 0.0:
        return 0.0
    if q <= 0.5:
        return sigma * (18.0 * q - 12.0) / (h * h)        # W' = σ/h (18q² − 12q), over r = qh
    s = 1.0 - q
    return -6.0 * sigma * s * s / (h * r)


@njit(inline="always", cache=True)
def cubic_laplacian(r, h, sigma, dim):
    """∇²W = W'' + (dim − 1) W'/r, 1/m^(dim+2) (the colour-field curvature of surface tension)."""
    q = r / h
    if q >= 1.0:
        return 0.0
    if q <= 0.5:
        # W' = σ/h (18q² − 12q), W'' = σ/h² (36q − 12); W'/r = σ/h² (18q − 12)
        return sigma / (h * h) * ((36.0 * q - 12.0) + (dim - 1.0) * (18.0 * q - 12.0))
    s = 1.0 - q
    # W' = −6σ/h s², W'' = 12σ/h² s
    return sigma / (h * h) * (12.0 * s - (dim - 1.0) * 6.0 * s * s / q)
