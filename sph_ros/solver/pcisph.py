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
"""
from __future__ import annotations

import math
import time

import numpy as np
from numba import njit, prange

from . import integration
from .forces import FASTMATH, list_kernel_sum
from .neighbours import list_slots
from .kernels import kernel_constants, poly6_gradient_factor, spiky_gradient_factor
from .lattice import lattice_offsets


def step(solver, dt):
    """One PCISPH step (the paper's algorithm 1) on a ``Solver``'s arrays (this module is
    part of the solver package): non-pressure accelerations; then, from p = 0, predict
    positions, predict densities, correct pressures, recompute pressure accelerations, until
    max(ρ*/ρ₀ − 1) < target (between the scene's min and max iterations); semi-implicit Euler;
    sort and sum densities at x_{t+Δt}. Lists and densities at x_t come from the previous
    step's end (or ``Solver.evaluate``); on exit ``_accel`` holds the total acceleration used,
    for the Δt limits. Returns the largest drift speed, m/s."""
    s = solver
    n, fl, pc = s.n, s.fluid, s.scene.pcisph
    kc = kernel_constants(s.dim, fl.support_radius)
    s.force_pass(0.0, s._accel_np, s._no_pressure)  # viscosity, σ, gravity, user
    t0 = time.perf_counter()
    delta = s._pcisph_delta / (dt * dt)
    s._pressure[:n] = 0.0
    s._accel_pressure[:n] = 0.0
    total = s._accel
    for iteration in range(1, pc.max_iterations + 1):
        np.add(s._accel_np[:n], s._accel_pressure[:n], out=total[:n])
        predict_positions(s._position, s._velocity, total, n, dt, s._centre, s._half_extent, s._predicted)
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
def predict_positions(position, velocity, accel, n, dt, centre, half_extent, out):
    """x* = x + Δt (v + Δt a), clamped into the tank."""
    for i in prange(n):
        for k in range(3):
            x = position[i, k] + dt * (velocity[i, k] + dt * accel[i, k])
            out[i, k] = min(centre[k] + half_extent[k], max(centre[k] - half_extent[k], x))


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


def max_compression(compression, n):
    value = float(compression[:n].max()) if n else 0.0
    return value if math.isfinite(value) else math.inf
