"""The tank's walls in the SPH sums, for the cubic spline: each plane of the box as boundary
particles (Akinci et al. 2012) on the fluid's rest lattice behind it, tabulated as 1-D
functions of the distance to the plane (as Bender et al. 2019's "Volume maps" tabulate a
wall's contribution; edges and corners by superposition).

A particle at distance d < h from a wall misses the part of its kernel support that lies
behind the wall. Filled with rest fluid that does not move, it adds ρ₀ F(d) to the density
sum and ρ₀ ∇F to Σ m ∇W (F the wall lattice's Σ V W, ``wall_table``). The gradient of F
points into the wall (∇F = F'(d) n, n the wall's inward normal): in the density rate a
velocity into the wall compresses, and the pressure acceleration −(κ_i/ρ_i) ρ₀ ∇F pushes
the particle off the wall. The wall acts on the fluid particle only; its reaction is the
force on the tank. Tables are 1-D, sampled at 1025 points over [0, h] and interpolated
linearly. Known limit: superposed planes count the region behind two walls twice, so a
rest-lattice particle at an edge sums to +1.9 % and in a floor corner to +5.5 % (h = 2 s);
a plane alone is exact.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .cubic_spline import cubic, cubic_constant, cubic_gradient_factor

SAMPLES = 1025   # table points over [0, h]
FRACTION, AREA, LAPLACIAN, FRICTION_NORMAL, FRICTION_TANGENTIAL = range(5)  # rows of wall_table
EPS = 0.01       # the viscosity term's 0.01 h² regulariser


@njit(cache=True)
def _wall_lattice(d, h, sigma, dim, spacing, volume):
    """Sums over the wall's lattice (layers at s/2 + k s behind the plane, sites every s
    across it, the particle above a site) for a particle at distance d from the plane:
    F = V Σ W, A = −dF/dd = −V Σ g b, Tn = V Σ g b²/(r² + εh²), Tt = V Σ g t²/(r² + εh²)
    (b the normal distance d + s/2 + k s, t one tangential offset, g = W'/r)."""
    reach = int(h / spacing) + 1
    f = a = tn = tt = 0.0
    for k in range(reach + 1):
        b = d + (k + 0.5) * spacing
        if b >= h:
            break
        for u in range(-reach, reach + 1):
            for w in range(-reach, reach + 1) if dim == 3 else range(0, 1):
                tx, ty = u * spacing, w * spacing
                r2 = b * b + tx * tx + ty * ty
                r = math.sqrt(r2)
                if r >= h:
                    continue
                g = cubic_gradient_factor(r, h, sigma)
                f += cubic(r, h, sigma)
                a -= g * b
                tn += g * b * b / (r2 + EPS * h * h)
                tt += g * tx * tx / (r2 + EPS * h * h)
    return volume * f, volume * a, volume * tn, volume * tt


def wall_table(dim, h, spacing, particle_mass, rest_density, samples=SAMPLES):
    """Rows FRACTION, AREA, LAPLACIAN, FRICTION_NORMAL, FRICTION_TANGENTIAL at d = k h/(samples − 1):
    F(d); A(d) = −F'(d); F''(d); and the viscosity tensor's normal and tangential parts
    Tn, Tt (1/m², Σ V g x⊗x/(r² + εh²), so that a wall at rest adds 2(dim + 2) ν (Tn (v·n) n
    + Tt v_t) to a particle's acceleration). The wall is the fluid's own rest lattice
    continued behind the plane (V = m/ρ₀ per site: Akinci et al. 2012's boundary particles,
    tabulated), so a particle of the rest lattice sums to exactly the lattice's density at
    a wall as inside; a continuum behind the plane (∫W over the half-space) gave +9.5 % at
    a wall and +17 % in a floor corner for h = 2 s, and set the resting layer moving."""
    sigma = cubic_constant(dim, h)
    d = np.linspace(0.0, h, samples)
    rows = np.array([_wall_lattice(x, h, sigma, dim, spacing, particle_mass / rest_density) for x in d])
    area = rows[:, 1]
    return np.stack([rows[:, 0], area, -np.gradient(area, d[1] - d[0]), rows[:, 2], rows[:, 3]])


@njit(inline="always", cache=True)
def _lookup(table, row, d, inv_step):
    """Row ``row`` of a wall table at distance d ≥ 0 (linear interpolation; 0 from d = h on)."""
    u = max(d, 0.0) * inv_step
    k = int(u)
    if k >= table.shape[1] - 1:
        return 0.0
    t = u - k
    return table[row, k] * (1.0 - t) + table[row, k + 1] * t


@njit(inline="always", cache=True)
def _along(position, i, axis, tank, table, row, inv_step):
    """Row ``row`` at the distances of particle i to the planes at 0 and L along ``axis``."""
    x = position[i, axis]
    return _lookup(table, row, x, inv_step), _lookup(table, row, tank[axis] - x, inv_step)


@njit(inline="always", cache=True)
def _both(position, i, axis, tank, table, row, inv_step):
    lo, hi = _along(position, i, axis, tank, table, row, inv_step)
    return lo + hi


@njit(inline="always", cache=True)
def wall_density(position, i, tank, dim, table, inv_step):
    """(F, ∂F/∂x, ∂F/∂y, ∂F/∂z) of particle i over the box's planes (2D: the four lines of
    the x–z plane): the density fraction (1) the walls add and its gradient (1/m). At the
    plane at 0 the inward normal is +axis, so ∂F/∂x = −A there; at the plane at L, +A."""
    f = gy = 0.0
    lo, hi = _along(position, i, 0, tank, table, FRACTION, inv_step)
    f += lo + hi
    lo, hi = _along(position, i, 0, tank, table, AREA, inv_step)
    gx = hi - lo
    lo, hi = _along(position, i, 2, tank, table, FRACTION, inv_step)
    f += lo + hi
    lo, hi = _along(position, i, 2, tank, table, AREA, inv_step)
    gz = hi - lo
    if dim == 3:
        lo, hi = _along(position, i, 1, tank, table, FRACTION, inv_step)
        f += lo + hi
        lo, hi = _along(position, i, 1, tank, table, AREA, inv_step)
        gy = hi - lo
    return f, gx, gy, gz


@njit(inline="always", cache=True)
def wall_laplacian(position, i, tank, dim, table, inv_step):
    """∇²F of particle i, 1/m² (the walls' share of the colour field's Laplacian)."""
    lo, hi = _along(position, i, 0, tank, table, LAPLACIAN, inv_step)
    total = lo + hi
    lo, hi = _along(position, i, 2, tank, table, LAPLACIAN, inv_step)
    total += lo + hi
    if dim == 3:
        lo, hi = _along(position, i, 1, tank, table, LAPLACIAN, inv_step)
        total += lo + hi
    return total


@njit(inline="always", cache=True)
def wall_friction(position, velocity, i, tank, dim, table, inv_step):
    """Σ over planes of Tn (v·n) n + Tt v_t for particle i, 1/m²·m/s: the walls at rest in the
    viscosity sum (times 2(dim + 2) ν it is the acceleration; Tn, Tt < 0 oppose v)."""
    nx = _both(position, i, 0, tank, table, FRICTION_NORMAL, inv_step)
    tx = _both(position, i, 0, tank, table, FRICTION_TANGENTIAL, inv_step)
    nz = _both(position, i, 2, tank, table, FRICTION_NORMAL, inv_step)
    tz = _both(position, i, 2, tank, table, FRICTION_TANGENTIAL, inv_step)
    ny = ty = 0.0
    if dim == 3:
        ny = _both(position, i, 1, tank, table, FRICTION_NORMAL, inv_step)
        ty = _both(position, i, 1, tank, table, FRICTION_TANGENTIAL, inv_step)
    # a plane normal to axis a: Tn on v_a, Tt on the other components
    return ((nx + ty + tz) * velocity[i, 0], (ny + tx + tz) * velocity[i, 1], (nz + tx + ty) * velocity[i, 2])
