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
linearly. Superposed planes count the region behind two walls twice (a rest-lattice
particle at an edge summed to +1.9 %, in a floor corner to +5.5 %, h = 2 s), so edges and
corners are subtracted and added back from 2-D and 3-D tables (inclusion–exclusion) for the
density and its gradient; the colour Laplacian and the friction keep the plain sum.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .cubic_spline import cubic, cubic_constant, cubic_gradient_factor

SAMPLES = 1025   # table points over [0, h]
FRACTION, AREA, LAPLACIAN, FRICTION_NORMAL, FRICTION_TANGENTIAL = range(5)  # rows of wall_table
EPS = 0.01       # the viscosity term's 0.01 h² regulariser
# Contact: closer than CONTACT_REACH s to a wall a particle overlaps the wall's first layer (at
# s/2 behind the plane); the wall's density fraction then grows by CONTACT (1 − d/(CONTACT_REACH
# s))² on top of the lattice's F. The lattice alone supports a particle too weakly there: its own
# pressure acts on the wall once ((κ_i/ρ_i) ρ₀ ∇F, the energy-consistent form; mirrored, 2×, it
# gained energy: KE 0.3 → 10 J in 2 s at rest) while the fluid above pushes it with (κ_i + κ_j),
# so the floor layer of water at rest sank to d = 0.003 m (s/2 = 0.0136) and the layer stood
# 3.6 % short. Measured (hydrostatic_3d_water, 3 s; the 2D water block dropped from twice its
# height), reach 0.5:
#   CONTACT 0    floor layer at 0.003 m, 3.6 % short, no energy gain
#   CONTACT 0.5  floor layer at 0.012 m, 1.4 % short, no energy gain
#   CONTACT 1.5  floor layer at 0.013 m, 1.0 % short, +47 % energy at the impact (none with
#                a velocity CFL of 0.3 instead of 0.4: the contact is too stiff for the step)
# and CONTACT 0.5 with the reach (twice the mean height against the rest depth, 6 s; energy
# above its start; PCISPH the same scene with pressure_solver: pcisph; 2026-12-22):
#   reach 0.5   DFSPH −1.49 % (−0.82 % at half the spacing), PCISPH −1.59 %, no gain
#   reach 0.55  DFSPH −0.74 % (−0.47 % at half the spacing), PCISPH −0.84 %, +0.2 % at the start
#   reach 0.6   DFSPH +0.09 % (−0.06 % at half the spacing), +1.2 % at the start (the initial
#               lattice at s/2 sits inside the contact); PCISPH diverged in its first step
# 0.5 is kept: reaching 0.55 the small-amplitude sloshing of slosh_2d_water ran further short
# of linear theory (test_frame's IMU step, its test allowing 5 %: 4.9–6.0 % against 3.2–3.8 %
# by an undamped sinusoid fit, 4.90 % against 2.92 % by the decaying one it uses now; with the
# block filling the tank wall to wall, 750 particles instead of 686, 6.05 % against 1.44 %). The
# water near the walls falls behind the swing; what stiffens the small swings is not known
# (docs/measurements.md, "The sloshing swing"). The depth matters less to a robot carrying
# the tank than its sloshing period does.
CONTACT = 0.5
CONTACT_REACH = 0.5  # × the spacing s: one spacing from the wall's first layer of sites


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
    """Rows FRACTION, AREA, LAPLACIAN, FRICTION_NORMAL, FRICTION_TANGENTIAL at d = k h/(samples
    − 1): F(d) (with the ``CONTACT`` term below ``CONTACT_REACH`` s); A(d) = −F'(d); the lattice's F''(d);
    and the viscosity tensor's normal and tangential parts Tn, Tt (1/m², Σ V g x⊗x/(r² +
    εh²), so that a wall at rest adds 2(dim + 2) ν (Tn (v·n) n + Tt v_t) to a particle's
    acceleration). The wall is the fluid's own rest lattice continued behind the plane (V =
    m/ρ₀ per site: Akinci et al. 2012's boundary particles, tabulated), so a particle of the
    rest lattice sums to exactly the lattice's density at a wall as inside; a continuum
    behind the plane (∫W over the half-space) gave +9.5 % at a wall and +17 % in a floor
    corner for h = 2 s, and set the resting layer moving."""
    sigma = cubic_constant(dim, h)
    d = np.linspace(0.0, h, samples)
    rows = np.array([_wall_lattice(x, h, sigma, dim, spacing, particle_mass / rest_density) for x in d])
    area = rows[:, 1]
    laplacian = -np.gradient(area, d[1] - d[0])  # of the lattice alone: the colour field sees no contact term
    reach = CONTACT_REACH * spacing
    overlap = np.clip(1.0 - d / reach, 0.0, None)
    fraction = rows[:, 0] + CONTACT * overlap ** 2
    area = area + 2.0 * CONTACT * overlap / reach
    return np.stack([fraction, area, laplacian, rows[:, 2], rows[:, 3]])


EDGE_SAMPLES = 129     # per distance, for the region behind two walls
CORNER_SAMPLES = 33    # per distance, for the region behind three walls


@njit(cache=True)
def _overlap_lattice(d, h, sigma, spacing, volume, along):
    """V Σ W and V Σ g b₁ over the wall lattice behind every plane in ``d`` (distances to 2 or
    3 perpendicular planes), ``along`` the number of free axes beside them (1 for an edge in
    3D, 0 for a 2D corner or a 3D corner): the region that superposed planes count twice."""
    reach = int(h / spacing) + 1
    f = g1 = 0.0
    planes = d.shape[0]
    for k0 in range(reach + 1):
        b0 = d[0] + (k0 + 0.5) * spacing
        if b0 >= h:
            break
        for k1 in range(reach + 1):
            b1 = d[1] + (k1 + 0.5) * spacing
            if b1 >= h:
                break
            for k2 in range(reach + 1 if planes == 3 else 1):
                b2 = d[2] + (k2 + 0.5) * spacing if planes == 3 else 0.0
                for u in range(-reach, reach + 1) if along else range(0, 1):
                    t = u * spacing
                    r = math.sqrt(b0 * b0 + b1 * b1 + b2 * b2 + t * t)
                    if r >= h:
                        continue
                    f += cubic(r, h, sigma)
                    g1 += cubic_gradient_factor(r, h, sigma) * b0
    return volume * f, volume * g1


def overlap_tables(dim, h, spacing, particle_mass, rest_density):
    """(edges, corners): [E, ∂E/∂d₁] on an EDGE_SAMPLES² grid of the distances to two
    perpendicular planes, and [C, ∂C/∂d₁] on a CORNER_SAMPLES³ grid for three (3D; a 2D
    box has only the two-plane corners, with nothing along them). Superposed planes count
    the region behind two walls twice and behind three walls three times: the density is
    Σ planes − Σ edges + Σ corners (inclusion–exclusion)."""
    sigma = cubic_constant(dim, h)
    volume = particle_mass / rest_density
    d = np.linspace(0.0, h, EDGE_SAMPLES)
    edges = np.zeros((2, EDGE_SAMPLES, EDGE_SAMPLES))
    for a in range(EDGE_SAMPLES):
        for b in range(EDGE_SAMPLES):
            edges[:, a, b] = _overlap_lattice(np.array([d[a], d[b]]), h, sigma, spacing, volume, dim == 3)
    c = np.linspace(0.0, h, CORNER_SAMPLES)
    corners = np.zeros((2, CORNER_SAMPLES, CORNER_SAMPLES, CORNER_SAMPLES))
    if dim == 3:
        for a in range(CORNER_SAMPLES):
            for b in range(CORNER_SAMPLES):
                for e in range(CORNER_SAMPLES):
                    corners[:, a, b, e] = _overlap_lattice(np.array([c[a], c[b], c[e]]), h, sigma, spacing,
                                                           volume, False)
    return edges, corners


@njit(inline="always", cache=True)
def _bilinear(grid, row, u, v):
    """grid[row] at fractional indices (u, v), taken as 0 below 0 (a predicted position
    may lie past a plane; 0 past the last sample)."""
    n = grid.shape[1] - 1
    u, v = max(u, 0.0), max(v, 0.0)
    i, j = int(u), int(v)
    if i >= n or j >= n:
        return 0.0
    s, t = u - i, v - j
    return ((grid[row, i, j] * (1 - s) + grid[row, i + 1, j] * s) * (1 - t)
            + (grid[row, i, j + 1] * (1 - s) + grid[row, i + 1, j + 1] * s) * t)


@njit(inline="always", cache=True)
def _trilinear(grid, row, u, v, w):
    n = grid.shape[1] - 1
    u, v, w = max(u, 0.0), max(v, 0.0), max(w, 0.0)
    i, j, k = int(u), int(v), int(w)
    if i >= n or j >= n or k >= n:
        return 0.0
    s, t, q = u - i, v - j, w - k
    lo = ((grid[row, i, j, k] * (1 - s) + grid[row, i + 1, j, k] * s) * (1 - t)
          + (grid[row, i, j + 1, k] * (1 - s) + grid[row, i + 1, j + 1, k] * s) * t)
    hi = ((grid[row, i, j, k + 1] * (1 - s) + grid[row, i + 1, j, k + 1] * s) * (1 - t)
          + (grid[row, i, j + 1, k + 1] * (1 - s) + grid[row, i + 1, j + 1, k + 1] * s) * t)
    return lo * (1 - q) + hi * q


@njit(inline="always", cache=True)
def _nearest_walls(x, axis, tank):
    """(distance, sign) to the nearer of the two planes along ``axis``; sign = ∂d/∂x (+1 at 0)."""
    return (x[axis], 1.0) if x[axis] <= tank[axis] - x[axis] else (tank[axis] - x[axis], -1.0)


@njit(inline="always", cache=True)
def overlap_correction(x, tank, dim, h, edges, corners):
    """(−Σ edges + Σ corners) of the density fraction and its gradient at point x: the
    region behind two (three) walls, counted twice (three times) by the planes. Only the
    nearer plane of each axis can be within h (a tank is wider than 2h)."""
    da, sa = _nearest_walls(x, 0, tank)
    db, sb = _nearest_walls(x, 2, tank)
    dc, sc = _nearest_walls(x, 1, tank) if dim == 3 else (h, 1.0)
    inv = (edges.shape[1] - 1) / h
    f = gx = gy = gz = 0.0
    # each pair of axes: E(d₁, d₂), ∂E/∂d₁ = E1(d₁, d₂), ∂E/∂d₂ = E1(d₂, d₁)
    if da < h and db < h:
        f -= _bilinear(edges, 0, da * inv, db * inv)
        gx -= sa * _bilinear(edges, 1, da * inv, db * inv)
        gz -= sb * _bilinear(edges, 1, db * inv, da * inv)
    if dim == 3:
        if da < h and dc < h:
            f -= _bilinear(edges, 0, da * inv, dc * inv)
            gx -= sa * _bilinear(edges, 1, da * inv, dc * inv)
            gy -= sc * _bilinear(edges, 1, dc * inv, da * inv)
        if db < h and dc < h:
            f -= _bilinear(edges, 0, db * inv, dc * inv)
            gz -= sb * _bilinear(edges, 1, db * inv, dc * inv)
            gy -= sc * _bilinear(edges, 1, dc * inv, db * inv)
        if da < h and db < h and dc < h:
            ic = (corners.shape[1] - 1) / h
            f += _trilinear(corners, 0, da * ic, db * ic, dc * ic)
            gx += sa * _trilinear(corners, 1, da * ic, db * ic, dc * ic)
            gz += sb * _trilinear(corners, 1, db * ic, da * ic, dc * ic)
            gy += sc * _trilinear(corners, 1, dc * ic, da * ic, db * ic)
    return f, gx, gy, gz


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
def _along(x, axis, tank, table, row, inv_step):
    """Row ``row`` at the distances of point x to the planes at 0 and L along ``axis``."""
    return _lookup(table, row, x[axis], inv_step), _lookup(table, row, tank[axis] - x[axis], inv_step)


@njit(inline="always", cache=True)
def _both(x, axis, tank, table, row, inv_step):
    lo, hi = _along(x, axis, tank, table, row, inv_step)
    return lo + hi


@njit(inline="always", cache=True)
def near_a_wall(x, tank, dim, h):
    """Whether point x is closer than h to a plane of the box (2D: the x and z planes)."""
    near = min(x[0], tank[0] - x[0], x[2], tank[2] - x[2]) < h
    return near or (dim == 3 and min(x[1], tank[1] - x[1]) < h)


@njit(inline="always", cache=True)
def wall_density(x, tank, dim, table, inv_step, h, edges, corners):
    """(F, ∂F/∂x, ∂F/∂y, ∂F/∂z) at point x over the box's walls (2D: the four lines of
    the x–z plane): the density fraction (1) the walls add and its gradient (1/m). At the
    plane at 0 the inward normal is +axis, so ∂F/∂x = −A there; at the plane at L, +A;
    edges and corners by inclusion–exclusion (``overlap_correction``). Zero at once for a
    point h or more from every plane (most of the fluid: the tables need not be read)."""
    if not near_a_wall(x, tank, dim, h):
        return 0.0, 0.0, 0.0, 0.0
    f, gx, gy, gz = _plane_density(x, tank, dim, table, inv_step)
    cf, cx, cy, cz = overlap_correction(x, tank, dim, h, edges, corners)
    return f + cf, gx + cx, gy + cy, gz + cz


@njit(inline="always", cache=True)
def _plane_density(x, tank, dim, table, inv_step):
    f = gy = 0.0
    lo, hi = _along(x, 0, tank, table, FRACTION, inv_step)
    f += lo + hi
    lo, hi = _along(x, 0, tank, table, AREA, inv_step)
    gx = hi - lo
    lo, hi = _along(x, 2, tank, table, FRACTION, inv_step)
    f += lo + hi
    lo, hi = _along(x, 2, tank, table, AREA, inv_step)
    gz = hi - lo
    if dim == 3:
        lo, hi = _along(x, 1, tank, table, FRACTION, inv_step)
        f += lo + hi
        lo, hi = _along(x, 1, tank, table, AREA, inv_step)
        gy = hi - lo
    return f, gx, gy, gz


@njit(inline="always", cache=True)
def wall_laplacian(x, tank, dim, table, inv_step):
    """∇²F at point x, 1/m² (the walls' share of the colour field's Laplacian)."""
    lo, hi = _along(x, 0, tank, table, LAPLACIAN, inv_step)
    total = lo + hi
    lo, hi = _along(x, 2, tank, table, LAPLACIAN, inv_step)
    total += lo + hi
    if dim == 3:
        lo, hi = _along(x, 1, tank, table, LAPLACIAN, inv_step)
        total += lo + hi
    return total


@njit(inline="always", cache=True)
def wall_friction(x, v, tank, dim, table, inv_step):
    """Σ over planes of Tn (v·n) n + Tt v_t for a particle at x moving at v, 1/m²·m/s: the walls at rest in the
    viscosity sum (times 2(dim + 2) ν it is the acceleration; Tn, Tt < 0 oppose v)."""
    nx = _both(x, 0, tank, table, FRICTION_NORMAL, inv_step)
    tx = _both(x, 0, tank, table, FRICTION_TANGENTIAL, inv_step)
    nz = _both(x, 2, tank, table, FRICTION_NORMAL, inv_step)
    tz = _both(x, 2, tank, table, FRICTION_TANGENTIAL, inv_step)
    ny = ty = 0.0
    if dim == 3:
        ny = _both(x, 1, tank, table, FRICTION_NORMAL, inv_step)
        ty = _both(x, 1, tank, table, FRICTION_TANGENTIAL, inv_step)
    # a plane normal to axis a: Tn on v_a, Tt on the other components
    return ((nx + ty + tz) * v[0], (ny + tx + tz) * v[1], (nz + tx + ty) * v[2])
