"""PCISPH: predictive-corrective incompressible SPH (Solenthaler & Pajarola 2009).

Instead of the equation of state p = k(ρ − ρ₀), each step iterates: predict
positions with the current pressure accelerations, predict their densities,
raise each particle's pressure by δ times its predicted compression, and
recompute the pressure accelerations, until the largest predicted compression
is below a target. The pressure force is model.md's symmetric form (4.19),
evaluated by the same loop as WCSPH's (``forces.accelerations``), over the
same neighbour lists; the step ends with a semi-implicit Euler update, as in
the paper. Following common implementations (e.g. SPlisHSPlasH), pressures
are clamped at zero: PCISPH here does not pull on the free surface.

On ``kernel: mueller2003`` (the thesis scenes) the predicted density is Poly6's and the
force Spiky's, with one δ from a particle with a full lattice neighbourhood (the paper's
eq. 8). On ``kernel: cubic_spline`` (the water scenes) one kernel serves both and the walls
enter the sums as for DFSPH (``walls``: ρ₀ F(x*) in the predicted density, ρ₀ ∇F(x*) in
the force), and δ is eq. 8 on each particle's own neighbourhood, walls included,
δ_i = ρ₀² / (2 Δt² (|Σ_j m ∇W_ij + ρ₀ ∇F_i|² + Σ_j |m ∇W_ij|²)) = ρ₀² α_i / (2 Δt² ρ_i)
with DFSPH's α_i: a prototype's δ is right only where the neighbourhood is full, which the
walls make it at the tank's faces, but not at the free surface or in a splash (where a
prototype's δ overshoots; a lone particle's α is 0 and takes no pressure). There Δt is also
capped by ``pcisph.max_dt`` (from rest the iterations diverged at 8–17 ms steps), each step
ends with DFSPH's XSPH smoothing (``pcisph.xsph``), and between steps the non-pressure
accelerations are kept at the state as DFSPH keeps them, so that the spline's two solvers
take over from each other live.
"""
from __future__ import annotations

import math
import time

import numpy as np
from numba import njit, prange

from . import dfsph, integration
from .cubic_spline import cubic
from .forces import FASTMATH, list_kernel_sum
from .neighbours import list_slots
from .kernels import kernel_constants, poly6_gradient_factor, spiky_gradient_factor
from .lattice import lattice_offsets
from .walls import wall_density


def step(solver, dt):
    """One PCISPH step (the paper's algorithm 1) on a ``Solver``'s arrays (this module is
    part of the solver package): non-pressure accelerations; then, from p = 0, predict
    positions, predict densities, correct pressures, recompute pressure accelerations, until
    max(ρ*/ρ₀ − 1) < target (between the scene's min and max iterations); semi-implicit Euler;
    sort and sum densities at x_{t+Δt}. Lists and densities at x_t come from the previous
    step's end (or ``Solver.evaluate``), on the spline with the non-pressure accelerations in
    ``_accel``; on exit ``_accel`` holds the total acceleration used (Müller's kernels, for the
    Δt limits) or the non-pressure accelerations at x_{t+Δt} (the spline). Returns the largest
    drift speed, m/s."""
    s = solver
    n, fl, pc = s.n, s.fluid, s.scene.pcisph
    spline = s.scene.kernel == "cubic_spline"
    if spline:
        np.copyto(s._accel_np[:n], s._accel[:n])  # kept from the last step's end
    else:
        s.force_pass(0.0, s._accel_np, s._no_pressure)  # viscosity, σ, gravity, user
    t0 = time.perf_counter()
    kc = kernel_constants(s.dim, fl.support_radius)
    delta = s._pcisph_delta / (dt * dt)
    s._pressure[:n] = 0.0
    s._accel_pressure[:n] = 0.0
    total = s._accel
    for iteration in range(1, pc.max_iterations + 1):
        np.add(s._accel_np[:n], s._accel_pressure[:n], out=total[:n])
        # on the spline x* is not clamped into the tank: past a wall, ρ₀ F(x*) and the push of
        # ∇F(x*) still grow with the pressure (clamped to the wall, a particle running into it kept
        # its error whatever its pressure, which grew until the iterations diverged)
        predict_positions(s._position, s._velocity, total, n, dt, s._centre, s._half_extent, not spline,
                          s._predicted)
        if spline:
            correct_pressure_spline(s._predicted, n, s._neighbour_list, s._stride, s._neighbour_count,
                                    fl.support_radius, fl.particle_mass, s.kernel_sigma, fl.rest_density,
                                    *s.wall_args(), s._density, s._fluid_gradient, s._gradient_squares, dt,
                                    s._pressure, s._predicted_density, s._pressure_term, s._compression,
                                    s._predicted_wall_gradient)
            # a_p = −Σ_j (p_i/ρ_i² + p_j/ρ_j²) m ∇W_ij − (p_i/ρ_i²) ρ₀ ∇F(x*_i): DFSPH's kick with Δt = 1
            s._accel_pressure[:n] = 0.0
            dfsph.pressure_kick(s._accel_pressure, s._pressure_term, n, s._neighbour_list, s._stride,
                                s._neighbour_count, s._pair_gradient, s._predicted_wall_gradient,
                                fl.rest_density, 1.0)
        else:
            correct_pressure(s._predicted, n, s._neighbour_list, s._stride, s._neighbour_count,
                             fl.support_radius, fl.particle_mass, kc.poly6, fl.rest_density, delta,
                             s._pressure, s._predicted_density, s._pressure_term, s._compression)
            s.force_pass(0.0, s._accel_pressure, s._pressure_term, viscosity=False, surface_tension=False,
                         forcing=False)
        s.last_compression = max_compression(s._compression, n)
        if iteration >= pc.min_iterations and s.last_compression < pc.density_error_target:
            break
    s.last_iterations = iteration
    np.add(s._accel_np[:n], s._accel_pressure[:n], out=total[:n])
    t1 = time.perf_counter()
    s.pass_seconds["pressure_solve"] += t1 - t0
    integration.kick(s._velocity, total, n, dt, s._velocity)  # semi-implicit Euler
    drift_speed = integration.max_speed(s._velocity, n)
    integration.drift_and_collide(s._position, s._velocity, n, dt, s._centre, s._half_extent, fl.restitution)
    s.pass_seconds["integrate"] += time.perf_counter() - t1
    s.sort_and_density()  # lists and densities at x_{t+Δt}: read now, used next step
    if spline:  # and a_np there, kept as DFSPH keeps it, with its XSPH smoothing
        dfsph.accelerations_and_smoothing(s, pc.xsph)
    return drift_speed


def delta_coefficient(fluid, dim, spacing):
    """δ·Δt² (Pa·s²·m³/kg): the pressure per unit predicted density error times Δt².

    δ = ρ₀² / (2 Δt² m² (Σ∇W·Σ∇W_s + Σ ∇W·∇W_s)) over a particle with a full
    neighbourhood (a lattice at ``spacing``); ∇W is the density kernel's (Poly6)
    and ∇W_s the pressure kernel's (Spiky) gradient (the paper's eq. 8 with our
    two kernels)."""
    h = fluid.support_radius
    kc = kernel_constants(dim, h)
    r = lattice_offsets(dim, int(h / spacing) + 1) * spacing
    d = np.linalg.norm(r, axis=1)
    keep = (d > 0) & (d < h)
    g6 = np.array([poly6_gradient_factor(x * x, h * h, kc.poly6) for x in d[keep]])[:, None] * r[keep]
    gs = np.array([spiky_gradient_factor(x, h, kc.spiky) for x in d[keep]])[:, None] * r[keep]
    denominator = g6.sum(0) @ gs.sum(0) + np.sum(g6 * gs)
    return fluid.rest_density ** 2 / (2.0 * fluid.particle_mass ** 2 * denominator)


@njit(parallel=True, fastmath=FASTMATH, cache=True, nogil=True)
def predict_positions(position, velocity, accel, n, dt, centre, half_extent, clamp, out):
    """x* = x + Δt (v + Δt a), with ``clamp`` clamped into the tank."""
    for i in prange(n):
        for k in range(3):
            x = position[i, k] + dt * (velocity[i, k] + dt * accel[i, k])
            out[i, k] = min(centre[k] + half_extent[k], max(centre[k] - half_extent[k], x)) if clamp else x


@njit(parallel=True, fastmath=FASTMATH, cache=True, nogil=True)
def correct_pressure(predicted, n, neighbour_list, stride, neighbour_count, h, mass, c_poly6,
                     rest_density, delta, pressure, density, pressure_term, compression):
    """ρ*_i at the predicted positions; p_i ← max(0, p_i + δ (ρ*_i − ρ₀)); stores p/ρ*² for the
    pressure force and the predicted compression ρ*/ρ₀ − 1."""
    h2 = h * h
    for i in prange(n):
        rho = mass * c_poly6 * list_kernel_sum(predicted, i, list_slots(neighbour_list, i, stride, neighbour_count),
                                               h2)
        error = rho - rest_density
        p = max(0.0, pressure[i] + delta * error)
        pressure[i] = p
        density[i] = rho
        pressure_term[i] = p / (rho * rho)
        compression[i] = error / rest_density


@njit(parallel=True, fastmath=FASTMATH, cache=True, nogil=True)
def correct_pressure_spline(predicted, n, neighbour_list, stride, neighbour_count, h, mass, sigma, rest_density,
                            walls, tank, dim, table, inv_step, edges, corners, density, fluid_gradient,
                            gradient_squares, dt, pressure, predicted_density, pressure_term, compression,
                            wall_gradient):
    """The spline's ρ*_i = Σ_j m W(|x*_i − x*_j|) + ρ₀ F(x*_i) at the predicted positions;
    p_i += δ_i max(ρ*_i − ρ₀, 0) with δ_i = ρ₀² α*_i / (2 Δt² ρ_i) (module docstring); stores
    p/ρ² (ρ at x_t) for the force, ρ*/ρ₀ − 1, and ∇F(x*) into ``wall_gradient``.

    Where this differs from the paper, and why (the hydrostatic tank from rest): α*_i takes the
    walls at x*, ρ_i / (|Σ m ∇W + ρ₀ ∇F(x*)|² + Σ |m ∇W|²), and so does the force's wall term,
    as DFSPH's density solve does: with both at x_t the corner particle's pressure grew with
    each iteration and drove it into the corner (its walls' contact term, half a spacing deep,
    is far stiffer than the gradient at x_t says). Pressures only grow within a step (the error
    is clamped at 0, as in SPlisHSPlasH's PCISPH): with Solenthaler's signed update,
    p ← max(0, p + δ (ρ* − ρ₀)), the iterations oscillated and diverged at 8–17 ms steps."""
    scale = 0.5 * rest_density * rest_density / (dt * dt)  # the paper's β = 2 Δt² m²/ρ₀², masses in ∇W
    for i in prange(n):
        js = list_slots(neighbour_list, i, stride, neighbour_count)
        xi, yi, zi = predicted[i, 0], predicted[i, 1], predicted[i, 2]
        summed = 0.0
        for c in range(len(js)):
            j = js[c]
            dx, dy, dz = xi - predicted[j, 0], yi - predicted[j, 1], zi - predicted[j, 2]
            summed += cubic(math.sqrt(dx * dx + dy * dy + dz * dz), h, sigma)
        f = wx = wy = wz = 0.0
        if walls:
            f, wx, wy, wz = wall_density(predicted[i], tank, dim, table, inv_step, h, edges, corners)
        wall_gradient[i, 0], wall_gradient[i, 1], wall_gradient[i, 2] = wx, wy, wz
        rho = mass * summed + rest_density * f
        error = rho - rest_density
        rho_t = density[i]
        alpha = dfsph.factor(rho_t, fluid_gradient[i, 0] + rest_density * wx, fluid_gradient[i, 1] + rest_density * wy,
                             fluid_gradient[i, 2] + rest_density * wz, gradient_squares[i])
        p = pressure[i] + scale * alpha / rho_t * max(error, 0.0)
        pressure[i] = p
        predicted_density[i] = rho
        pressure_term[i] = p / (rho_t * rho_t)
        compression[i] = error / rest_density


def max_compression(compression, n):
    value = float(compression[:n].max()) if n else 0.0
    return value if math.isfinite(value) else math.inf
