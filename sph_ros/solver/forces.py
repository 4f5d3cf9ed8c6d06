"""Density, pressure and accelerations (model.md 4.16–4.33), as gather loops.

Every loop runs over particles i in ``prange`` and writes only row i of its
outputs, so threads never race and the result does not depend on the thread
count; every compiled loop releases the GIL (``nogil``), so a publisher thread
runs beside the solver. The physics of one pair lives in ``_pair_terms`` and of one particle in
``_acceleration``; the grid loops and the thesis's all-pairs loops (kept as the
O(n²) baseline of the benchmark) both call them.

Arrays: ``position``, ``velocity``, ``accel`` are (capacity, 3) float64 in m,
m/s, m/s²; ``density`` kg/m³ (2D: kg/m² per metre); ``pressure`` Pa. 2D scenes
live in the x–z plane (y = 0), so the 3-component formulas serve both.
"""
from __future__ import annotations

import math

from numba import njit, prange

from .kernels import (poly6, poly6_gradient_factor, poly6_laplacian, spiky_gradient_factor,
                      viscosity_laplacian)
from .neighbours import list_slots

FASTMATH = {"nsz", "arcp", "contract", "afn", "reassoc"}  # never 'nnan'/'ninf': NaN must stay detectable


@njit(inline="always", cache=True)
def list_kernel_sum(position, i, js, h2):
    """Σ_j (h² − r²)³ over i's neighbours ``js`` (``list_slots``) at ``position``: ρ_i / (m · poly6)."""
    xi, yi, zi = position[i, 0], position[i, 1], position[i, 2]
    total = 0.0
    for c in range(len(js)):
        j = js[c]
        dx, dy, dz = xi - position[j, 0], yi - position[j, 1], zi - position[j, 2]
        total += poly6(dx * dx + dy * dy + dz * dz, h2, 1.0)
    return total


@njit(parallel=True, fastmath=FASTMATH, cache=True, nogil=True)
def density_pressure(position, n, neighbour_list, stride, neighbour_count, h, mass, c_poly6, c_spiky, rest_density,
                     stiffness, pressure_floor, continuity_dt, reinit_density, drift_velocity, density, pressure,
                     pressure_term, volume):
    """ρ_i evolved by the continuity equation ρ_i += Δt Σ_j m (u_i − u_j)·∇W_spiky at these
    positions with the step's ``drift_velocity`` u (Δt = ``continuity_dt``, 0 keeps ρ), never
    below m W(0), the least a kernel sum can give (a lone particle's); then replaced by the
    kernel sum Σ_j m W_poly6 (4.17, j = i included) where that reaches ``reinit_density``
    (−inf: everywhere, summation density; +inf: nowhere); then
    p_i = max(floor, k (ρ_i − ρ₀)) (4.24; ``pressure_floor`` −inf as in model.md, or 0 to
    clamp negative pressure). Sums over the neighbour lists (``neighbours.build_lists``).

    Also stores p_i/ρ_i² and m/ρ_i (what the force pass needs of each neighbour)."""
    h2 = h * h
    least = mass * poly6(0.0, h2, c_poly6)
    for i in prange(n):
        js = list_slots(neighbour_list, i, stride, neighbour_count)
        if continuity_dt > 0.0:
            density[i] = max(density[i] + continuity_dt * _density_rate(
                position, drift_velocity, i, js, h, mass, c_spiky), least)
        if reinit_density < math.inf:
            summed = mass * c_poly6 * list_kernel_sum(position, i, js, h2)
            if summed >= reinit_density:
                density[i] = summed
        _store_pressure(i, density[i], rest_density, stiffness, pressure_floor, mass, pressure,
                        pressure_term, volume)


@njit(parallel=True, fastmath=FASTMATH, cache=True, nogil=True)
def advance_density(position, velocity, n, neighbour_list, stride, neighbour_count, h, mass, c_poly6,
                    c_spiky, dt, density):
    """ρ_i += Δt dρ_i/dt over the current neighbour lists (``wcsph.step``), never below m W(0)."""
    least = mass * poly6(0.0, h * h, c_poly6)
    for i in prange(n):
        js = list_slots(neighbour_list, i, stride, neighbour_count)
        density[i] = max(density[i] + dt * _density_rate(position, velocity, i, js, h, mass, c_spiky), least)


@njit(inline="always", cache=True)
def _density_rate(position, velocity, i, js, h, mass, c_spiky):
    """dρ_i/dt = Σ_j m (v_i − v_j)·∇W_spiky, kg/m³/s: with the gradient of the pressure force
    (4.19), whose work then equals the change of elastic energy, so the pair conserves energy."""
    total = 0.0
    for c in range(len(js)):
        j = js[c]
        dx = position[i, 0] - position[j, 0]
        dy = position[i, 1] - position[j, 1]
        dz = position[i, 2] - position[j, 2]
        g = spiky_gradient_factor(math.sqrt(dx * dx + dy * dy + dz * dz), h, c_spiky)
        total += g * ((velocity[i, 0] - velocity[j, 0]) * dx + (velocity[i, 1] - velocity[j, 1]) * dy +
                      (velocity[i, 2] - velocity[j, 2]) * dz)
    return mass * total


@njit(inline="always", cache=True)
def _store_pressure(i, rho, rest_density, stiffness, pressure_floor, mass, pressure, pressure_term,
                    volume):
    """p_i = max(floor, k (ρ_i − ρ₀)), p_i/ρ_i² and m/ρ_i: what the force pass reads of i."""
    p = max(pressure_floor, stiffness * (rho - rest_density))
    pressure[i] = p
    pressure_term[i] = p / (rho * rho)
    volume[i] = mass / rho


@njit(inline="always", cache=True)
def _pair_terms(i, j, dx, dy, dz, r2, velocity_est, pressure_term, volume, h, h2, mass, c_poly6, c_spiky, c_visc,
                dim):
    """Contributions of neighbour j to particle i (r = x_i − x_j, r² < h²).

    Returns (pressure acceleration, Σ (v_j − v_i) m/ρ_j ∇²W_visc, colour gradient
    Σ m/ρ_j ∇W_poly6, colour Laplacian Σ m/ρ_j ∇²W_poly6); the j = i term adds
    only to the colour Laplacian, which needs it to vanish inside the fluid.

    Every term is taken whether or not the scene applies it (``_acceleration`` applies μ and σ,
    0 for a term that is off): with a test per term here LLVM left the pair loop scalar
    (dam_break_3d, 4536 particles at 0.3 s: 1.83 ms a force pass with both terms, against
    0.95 without the tests; with both off 1.07 against 0.98)."""
    r = math.sqrt(r2)
    # symmetric pressure force (4.19) divided by ρ_i: −Σ m (p_i/ρ_i² + p_j/ρ_j²) ∇W_spiky
    g = -mass * (pressure_term[i] + pressure_term[j]) * spiky_gradient_factor(r, h, c_spiky)
    w = volume[j] * viscosity_laplacian(r, h, c_visc)
    gc = volume[j] * poly6_gradient_factor(r2, h2, c_poly6)
    return (g * dx, g * dy, g * dz,
            w * (velocity_est[j, 0] - velocity_est[i, 0]), w * (velocity_est[j, 1] - velocity_est[i, 1]),
            w * (velocity_est[j, 2] - velocity_est[i, 2]),
            gc * dx, gc * dy, gc * dz, volume[j] * poly6_laplacian(r2, h2, c_poly6, dim))


@njit(inline="always", cache=True)
def external_acceleration(i, position, velocity, forcing):
    """Gravity (or the moving frame's inertial terms) and the user's forcing on particle i, m/s².

    ``forcing`` (float64[FORCING_SIZE], see ``Solver.forcing_vector``): gravity or −f, the
    specific force an IMU fixed to the tank measures (3, m/s²), body acceleration (3, m/s²),
    swirl angular acceleration (rad/s²) about the vertical axis through (x, y) (m), vortex
    centre x, y and radius (m) and strength (m/s²), then the tank frame's angular velocity ω
    (3, rad/s) and the IMU's position p (3, m). In the tank frame a particle at x moving at v
    feels −f − ω × (ω × r) − 2 ω × v, r = x − p (and −α × r, given as a kick)."""
    ax = forcing[0] + forcing[3]
    ay = forcing[1] + forcing[4]
    az = forcing[2] + forcing[5]
    # swirl of the whole fluid: α ẑ × (x − axis)
    rx, ry = position[i, 0] - forcing[7], position[i, 1] - forcing[8]
    ax -= forcing[6] * ry
    ay += forcing[6] * rx
    # vortex: tangential push inside a vertical cylinder, strongest at half its radius
    if forcing[12] != 0.0:
        qx, qy = position[i, 0] - forcing[9], position[i, 1] - forcing[10]
        d = math.sqrt(qx * qx + qy * qy)
        if 0.0 < d < forcing[11]:
            u = d / forcing[11]
            w = forcing[12] * 4.0 * u * (1.0 - u) / d
            ax -= w * qy
            ay += w * qx
    # the rotating frame: centrifugal and Coriolis accelerations (the Euler term is a kick,
    # ``Solver.set_frame_motion``)
    wx, wy, wz = forcing[13], forcing[14], forcing[15]
    if wx != 0.0 or wy != 0.0 or wz != 0.0:
        rx = position[i, 0] - forcing[16]
        ry = position[i, 1] - forcing[17]
        rz = position[i, 2] - forcing[18]
        # ω × r, then ω × (ω × r) + 2 ω × v
        cx, cy, cz = wy * rz - wz * ry, wz * rx - wx * rz, wx * ry - wy * rx
        vx, vy, vz = velocity[i, 0], velocity[i, 1], velocity[i, 2]
        ax -= (wy * cz - wz * cy) + 2.0 * (wy * vz - wz * vy)
        ay -= (wz * cx - wx * cz) + 2.0 * (wz * vx - wx * vz)
        az -= (wx * cy - wy * cx) + 2.0 * (wx * vy - wy * vx)
    return ax, ay, az


@njit(parallel=True, cache=True, nogil=True)
def external_wrench(position, velocity, mass, n, forcing):
    """Σ m a_ext and Σ x × m a_ext over the particles (N, N·m about the tank-frame origin), with
    ``external_acceleration``: what gravity, the frame's motion and the user's forcing exert
    on the fluid, for the momentum balance that gives the walls' share (``Solver.step``)."""
    fx = fy = fz = tx = ty = tz = 0.0
    for i in prange(n):
        ax, ay, az = external_acceleration(i, position, velocity, forcing)
        x, y, z = position[i, 0], position[i, 1], position[i, 2]
        fx += mass * ax
        fy += mass * ay
        fz += mass * az
        tx += mass * (y * az - z * ay)
        ty += mass * (z * ax - x * az)
        tz += mass * (x * ay - y * ax)
    return fx, fy, fz, tx, ty, tz


@njit(inline="always", cache=True)
def surface_tension_acceleration(surface_tension, threshold, nx, ny, nz, lap, rho):
    """f^s/ρ with f^s = −σ ∇²c n/|n| (Müller et al. 2003's colour field), only where the
    colour gradient |n| exceeds ``threshold`` (near the surface), m/s²."""
    norm = math.sqrt(nx * nx + ny * ny + nz * nz)
    if surface_tension > 0.0 and norm >= threshold and norm > 0.0:
        s = -surface_tension * lap / (norm * rho)
        return s * nx, s * ny, s * nz
    return 0.0, 0.0, 0.0


@njit(inline="always", cache=True)
def _acceleration(i, position, velocity, density, sums, viscosity, surface_tension, threshold,
                  forcing, accel):
    """a_i = (f^p + f^v + f^g + f^s + f^user)/ρ_i (4.16) from the pair sums."""
    pax, pay, paz, vx, vy, vz, nx, ny, nz, lap = sums
    rho = density[i]
    ex, ey, ez = external_acceleration(i, position, velocity, forcing)
    sx, sy, sz = surface_tension_acceleration(surface_tension, threshold, nx, ny, nz, lap, rho)
    accel[i, 0] = pax + viscosity * vx / rho + ex + sx
    accel[i, 1] = pay + viscosity * vy / rho + ey + sy
    accel[i, 2] = paz + viscosity * vz / rho + ez + sz


@njit(parallel=True, fastmath=FASTMATH, cache=True, nogil=True)
def accelerations(position, velocity_est, pressure_term, volume, density, n, neighbour_list,
                  stride, neighbour_count, h, mass, c_poly6, c_spiky, c_visc, dim,
                  viscosity, surface_tension, threshold, forcing, accel):
    """Accelerations of all particles over the neighbour lists (``neighbours.build_lists``);
    ``velocity_est`` holds the velocities at this time (for viscosity). Writes ``accel``."""
    h2 = h * h
    for i in prange(n):
        xi, yi, zi = position[i, 0], position[i, 1], position[i, 2]
        s0 = s1 = s2 = s3 = s4 = s5 = s6 = s7 = s8 = s9 = 0.0
        js = list_slots(neighbour_list, i, stride, neighbour_count)
        for c in range(len(js)):
            j = js[c]
            dx, dy, dz = xi - position[j, 0], yi - position[j, 1], zi - position[j, 2]
            t = _pair_terms(i, j, dx, dy, dz, dx * dx + dy * dy + dz * dz, velocity_est,
                            pressure_term, volume, h, h2, mass, c_poly6, c_spiky, c_visc, dim)
            s0 += t[0]; s1 += t[1]; s2 += t[2]; s3 += t[3]; s4 += t[4]  # noqa: E702
            s5 += t[5]; s6 += t[6]; s7 += t[7]; s8 += t[8]; s9 += t[9]  # noqa: E702
        _acceleration(i, position, velocity_est, density, (s0, s1, s2, s3, s4, s5, s6, s7, s8, s9),
                      viscosity, surface_tension, threshold, forcing, accel)


@njit(parallel=True, fastmath=FASTMATH, cache=True, nogil=True)
def all_pairs_density_pressure(position, n, h, mass, c_poly6, rest_density, stiffness,
                               pressure_floor, density, pressure, pressure_term, volume):
    """The thesis's O(n²) density: every particle tests every other one."""
    h2 = h * h
    for i in prange(n):
        total = 0.0
        for j in range(n):
            dx = position[i, 0] - position[j, 0]
            dy = position[i, 1] - position[j, 1]
            dz = position[i, 2] - position[j, 2]
            total += poly6(dx * dx + dy * dy + dz * dz, h2, 1.0)
        density[i] = mass * c_poly6 * total
        _store_pressure(i, density[i], rest_density, stiffness, pressure_floor, mass, pressure,
                        pressure_term, volume)


@njit(parallel=True, fastmath=FASTMATH, cache=True, nogil=True)
def all_pairs_accelerations(position, velocity_est, pressure_term, volume, density, n,
                            h, mass, c_poly6, c_spiky, c_visc, dim, viscosity, surface_tension,
                            threshold, forcing, accel):
    """The thesis's O(n²) force loop, same physics as ``accelerations``."""
    h2 = h * h
    for i in prange(n):
        s0 = s1 = s2 = s3 = s4 = s5 = s6 = s7 = s8 = s9 = 0.0
        for j in range(n):
            dx = position[i, 0] - position[j, 0]
            dy = position[i, 1] - position[j, 1]
            dz = position[i, 2] - position[j, 2]
            r2 = dx * dx + dy * dy + dz * dz
            if r2 < h2:
                t = _pair_terms(i, j, dx, dy, dz, r2, velocity_est, pressure_term, volume,
                                h, h2, mass, c_poly6, c_spiky, c_visc, dim)
                s0 += t[0]; s1 += t[1]; s2 += t[2]; s3 += t[3]; s4 += t[4]  # noqa: E702
                s5 += t[5]; s6 += t[6]; s7 += t[7]; s8 += t[8]; s9 += t[9]  # noqa: E702
        _acceleration(i, position, velocity_est, density, (s0, s1, s2, s3, s4, s5, s6, s7, s8, s9),
                      viscosity, surface_tension, threshold, forcing, accel)
