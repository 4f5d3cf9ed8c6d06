"""Kick-drift-kick leap-frog (model.md 5.1–5.3), tank collisions (5.4–5.12) and
the explicit time-step limits."""
from __future__ import annotations

import math

from numba import njit, prange


@njit(parallel=True, cache=True, nogil=True)
def kick(velocity, accel, n, dt, out):
    """out = v + Δt a: the leap-frog kick (``out`` is ``velocity``), or the velocity
    at the integer time from the half-step one (model.md 5.3)."""
    for i in prange(n):
        for k in range(3):
            out[i, k] = velocity[i, k] + dt * accel[i, k]


@njit(parallel=True, cache=True, nogil=True)
def drift_and_collide(position, velocity, n, dt, centre, half_extent, restitution):
    """x ← x + Δt v, then push every particle that left the box back onto its wall.

    Box collision of model.md 5.4–5.12: local q = x − c; contact point
    cp = clamp(q, −e, e); depth d = |cp − q|; inward normal n = sign(cp − q)/|·|;
    x ← c + cp; v ← v − (1 + c_R d/(Δt|v|)) (v·n) n. Only an outward velocity
    (v·n < 0) is reflected, so a particle already moving back in keeps its
    velocity, and the d/(Δt|v|) ratio is clipped to [0, 1] so a slow particle
    never gains energy. The clamp is what guarantees no particle leaves the tank.
    """
    cx, cy, cz = centre[0], centre[1], centre[2]
    ex, ey, ez = half_extent[0], half_extent[1], half_extent[2]
    for i in prange(n):
        qx = position[i, 0] + dt * velocity[i, 0] - cx
        qy = position[i, 1] + dt * velocity[i, 1] - cy
        qz = position[i, 2] + dt * velocity[i, 2] - cz
        px, py, pz = min(ex, max(-ex, qx)), min(ey, max(-ey, qy)), min(ez, max(-ez, qz))
        position[i, 0], position[i, 1], position[i, 2] = cx + px, cy + py, cz + pz
        dx, dy, dz = px - qx, py - qy, pz - qz
        if dx == 0.0 and dy == 0.0 and dz == 0.0:
            continue
        sx, sy, sz = _sign(dx), _sign(dy), _sign(dz)
        inv = 1.0 / math.sqrt(sx * sx + sy * sy + sz * sz)
        nx, ny, nz = sx * inv, sy * inv, sz * inv
        vn = velocity[i, 0] * nx + velocity[i, 1] * ny + velocity[i, 2] * nz
        if vn < 0.0:
            speed = math.sqrt(velocity[i, 0] ** 2 + velocity[i, 1] ** 2 + velocity[i, 2] ** 2)
            depth = math.sqrt(dx * dx + dy * dy + dz * dz)
            ratio = min(1.0, depth / (dt * speed)) if speed > 0.0 else 0.0
            factor = (1.0 + restitution * ratio) * vn
            velocity[i, 0] -= factor * nx
            velocity[i, 1] -= factor * ny
            velocity[i, 2] -= factor * nz


@njit(inline="always", cache=True)
def _sign(x):
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


@njit(cache=True, nogil=True)
def motion_extremes(velocity, accel, n):
    """(max |v| in m/s, max |a| in m/s², number of non-finite components in v and a)."""
    v2max = 0.0
    a2max = 0.0
    bad = 0
    for i in range(n):
        v2 = velocity[i, 0] ** 2 + velocity[i, 1] ** 2 + velocity[i, 2] ** 2
        a2 = accel[i, 0] ** 2 + accel[i, 1] ** 2 + accel[i, 2] ** 2
        if not (math.isfinite(v2) and math.isfinite(a2)):
            bad += 1
            continue
        v2max = max(v2max, v2)
        a2max = max(a2max, a2)
    return math.sqrt(v2max), math.sqrt(a2max), bad


@njit(cache=True, nogil=True)
def max_speed(velocity, n):
    """max |v|, m/s (the drift's speed, checked against the step's travel limit)."""
    v2max = 0.0
    for i in range(n):
        v2max = max(v2max, velocity[i, 0] ** 2 + velocity[i, 1] ** 2 + velocity[i, 2] ** 2)
    return math.sqrt(v2max)


def stable_time_step(h, stiffness, kinematic_viscosity, max_speed, max_accel, cfl_factor, cfl_length=None):
    """Largest Δt (s) allowed by the explicit limits of model.md:
    CFL λ ℓ/(c + |v|max) with c = √k and ℓ = ``cfl_length`` (default h), viscous
    0.125 h²/ν, force 0.25 √(h/|a|max)."""
    signal_speed = math.sqrt(stiffness) + max_speed   # stiffness 0: no equation of state (PCISPH, DFSPH)
    length = h if cfl_length is None else cfl_length
    limit = cfl_factor * length / signal_speed if signal_speed > 0.0 else math.inf
    if kinematic_viscosity > 0.0:
        limit = min(limit, 0.125 * h * h / kinematic_viscosity)
    if max_accel > 0.0:
        limit = min(limit, 0.25 * math.sqrt(h / max_accel))
    return limit
