"""Smoothing kernels of Müller et al. 2003 (model.md, "Kernels"), in 2D and 3D.

Each kernel is a scalar Numba function of the squared distance ``r2`` (or the
distance ``r``) and a normalisation constant that depends on the dimension and
on the support radius h; ``kernel_constants`` computes those constants once.
The pair loops in ``forces.py`` call these same functions, so the tests of this
module test what the solver uses. W = 0 for r > h everywhere.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from numba import njit


@dataclass(frozen=True)
class KernelConstants:
    """Normalisation constants for support radius ``h`` (m) in ``dim`` dimensions.

    poly6:     W = poly6 (h² − r²)³                   (1/m^dim)
    spiky:     W = spiky (h − r)³
    viscosity: W = viscosity (−r³/(2h³) + r²/h² + h/(2r) − 1)
    viscosity_laplacian: ∇²W = viscosity_laplacian (h − r)
    """

    dim: int
    h: float
    poly6: float
    spiky: float
    viscosity: float
    viscosity_laplacian: float


def kernel_constants(dim: int, h: float) -> KernelConstants:
    """Constants of model.md's kernel table; 2D values normalised over the plane."""
    pi = math.pi
    if dim == 3:
        return KernelConstants(3, h, 315.0 / (64.0 * pi * h**9), 15.0 / (pi * h**6),
                               15.0 / (2.0 * pi * h**3), 45.0 / (pi * h**6))
    if dim == 2:
        # 2D viscosity kernel 10/(3π h²) (Kelager 2006 notes the 2D forms);
        # its Laplacian constant 40/(π h⁵) satisfies ∫ r² ∇²W dA = 2·dim (model.md).
        return KernelConstants(2, h, 4.0 / (pi * h**8), 10.0 / (pi * h**5),
                               10.0 / (3.0 * pi * h**2), 40.0 / (pi * h**5))
    raise ValueError(f"dim must be 2 or 3, got {dim}")


@njit(inline="always", cache=True)
def poly6(r2, h2, c):
    """Poly6 W(r) from r² (model.md; density 4.17, colour field 4.29)."""
    if r2 >= h2:
        return 0.0
    q = h2 - r2
    return c * q * q * q


@njit(inline="always", cache=True)
def poly6_gradient_factor(r2, h2, c):
    """g such that ∇W_poly6 = g · r (r = x_i − x_j): g = −6 c (h² − r²)²."""
    if r2 >= h2:
        return 0.0
    q = h2 - r2
    return -6.0 * c * q * q


@njit(inline="always", cache=True)
def poly6_laplacian(r2, h2, c, dim):
    """∇²W_poly6 = −6 c (h² − r²)(dim (h² − r²) − 4 r²); gives model.md's 2D and 3D forms."""
    if r2 >= h2:
        return 0.0
    q = h2 - r2
    return -6.0 * c * q * (dim * q - 4.0 * r2)


@njit(inline="always", cache=True)
def spiky(r, h, c):
    """Spiky W(r) = c (h − r)³ (model.md; pressure force 4.19)."""
    if r >= h:
        return 0.0
    q = h - r
    return c * q * q * q


@njit(inline="always", cache=True)
def spiky_gradient_factor(r, h, c):
    """g such that ∇W_spiky = g · r (vector r): g = −3 c (h − r)² / r; 0 at r = 0 (no direction)."""
    if r >= h or r <= 0.0:
        return 0.0
    q = h - r
    return -3.0 * c * q * q / r


@njit(inline="always", cache=True)
def viscosity_kernel(r, h, c):
    """Viscosity W(r) (model.md; only its Laplacian enters the force)."""
    if r >= h or r <= 0.0:
        return 0.0
    return c * (-(r * r * r) / (2.0 * h * h * h) + (r * r) / (h * h) + h / (2.0 * r) - 1.0)


@njit(inline="always", cache=True)
def viscosity_laplacian(r, h, c):
    """∇²W_visc = c (h − r) (model.md; viscous force 4.26)."""
    if r >= h:
        return 0.0
    return c * (h - r)
