"""Weakly compressible SPH: model.md's step (Müller et al. 2003 with Kelager's leap-frog).

One step is kick ½Δt; drift and collide; (continuity density: first half of
dρ/dt Δt); sort, density and pressure p = k(ρ − ρ₀), accelerations; kick ½Δt.
``step`` works on a ``Solver``'s arrays (this module is part of the solver
package, the only code besides ``Solver`` that touches them).
"""
from __future__ import annotations

import time

import numpy as np

from . import forces, integration
from .kernels import kernel_constants


def step(solver, dt):
    """Kick-drift-kick leap-frog with p = k(ρ − ρ₀) (model.md 4.3, 5.1–5.3). With the
    continuity equation ρ advances with x: half of Δt dρ/dt at the old positions, half at
    the new ones, both from the step's drift velocity, which keeps the scheme symmetric in
    time (the rate at the new positions alone gained 11 % of the energy in
    ``test_pressure_force_conserves_energy_with_continuity_density``; this keeps it within 0.1 %).
    Returns the largest drift speed, m/s."""
    s = solver
    t0 = time.perf_counter()
    n = s.n
    integration.kick(s._velocity, s._accel, n, 0.5 * dt, s._velocity)
    drift_speed = integration.max_speed(s._velocity, n)
    integration.drift_and_collide(s._position, s._velocity, n, dt, s._centre, s._half_extent,
                                  s.fluid.restitution)
    if s.continuity_density:
        # dρ/dt from the displacement actually made, (x_{t+Δt} − x_t)/Δt, which includes the
        # walls' push-back (the velocity alone misses it, and density would drift at walls);
        # half of Δt at the old positions and lists here, half at the new ones in evaluate;
        # _backup_position holds x_t (``Solver.step`` saves it before every try)
        fl = s.fluid
        kc = kernel_constants(s.dim, fl.support_radius)
        np.subtract(s._position[:n], s._backup_position[:n], out=s._drift_velocity[:n])
        s._drift_velocity[:n] /= dt
        forces.advance_density(s._backup_position, s._drift_velocity, n, s._neighbour_list, s._stride,
                               s._neighbour_count, fl.support_radius, fl.particle_mass, kc.poly6, kc.spiky,
                               0.5 * dt, s._density)
    s.pass_seconds["integrate"] += time.perf_counter() - t0
    s.evaluate(0.5 * dt, continuity_dt=0.5 * dt)
    t1 = time.perf_counter()
    integration.kick(s._velocity, s._accel, n, 0.5 * dt, s._velocity)
    s.pass_seconds["integrate"] += time.perf_counter() - t1
    return drift_speed
