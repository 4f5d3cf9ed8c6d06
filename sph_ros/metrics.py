"""Error measures against independent references (analytic results, experiments).

Plain numpy functions of particle data, shared by the tests and the report.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np


def surge_front(positions, neighbour_counts, min_neighbours=3):
    """Distance of the surge front from the back wall (x = 0), m: the largest x of a
    particle that still has ``min_neighbours`` neighbours (lone splashes do not count)."""
    attached = neighbour_counts >= min_neighbours
    return float(positions[attached, 0].max()) if attached.any() else float(positions[:, 0].max())


def dimensionless_front(t, front, a, g):
    """Martin & Moyce's variables: T = t √(2g/a), Z = front / a."""
    return np.asarray(t) * math.sqrt(2.0 * g / a), np.asarray(front) / a


FRONT_SPEED_WINDOW = (2.0, 5.0)  # T: after the release's first instants, before a far wall


def front_speed(T, Z, T_from=FRONT_SPEED_WINDOW[0], T_to=FRONT_SPEED_WINDOW[1]):
    """Mean speed of the front dZ/dT between ``T_from`` and ``T_to`` (interpolated): unlike the
    RMS of Z, blind to an offset gained before ``T_from`` (the first instants of the release).
    NaN for an empty window."""
    if T_to <= T_from:
        return math.nan
    return float((np.interp(T_to, T, Z) - np.interp(T_from, T, Z)) / (T_to - T_from))


def front_error(T_sim, Z_sim, T_exp, Z_exp, T_end=None, Z_wall=math.inf):
    """RMS of Z_sim − Z_exp over the experiment's points in the window [T_sim[0], T_end]
    (default: the simulated range) where the experiment's front is still short of the far
    wall, ``Z_wall``; and the number of points compared. A run that stopped when its front
    reached the wall holds its last value there, so every run of a case is compared on the
    same points and a front that arrives early is counted as early."""
    T_sim, Z_sim = np.asarray(T_sim), np.asarray(Z_sim)
    T_exp, Z_exp = np.asarray(T_exp), np.asarray(Z_exp)
    T_end = T_sim.max() if T_end is None else T_end
    inside = (T_exp >= T_sim.min()) & (T_exp <= T_end) & (Z_exp <= Z_wall)
    if not inside.any():
        return math.nan, 0
    diff = np.interp(T_exp[inside], T_sim, Z_sim) - Z_exp[inside]
    return float(np.sqrt(np.mean(diff ** 2))), int(inside.sum())


def hydrostatic_profile(positions, pressures, tank_size, particle_mass, g, spacing):
    """Pressure against the weight of the water above, per unit area, in the middle of the
    tank (away from the side walls) and between two spacings above the floor and below the
    surface, in bins one spacing high: returns (largest bin deviation, mean deviation), both divided by the bottom
    pressure, and the bottom pressure (Pa). Exact hydrostatics: p(z) = g Σ_{above} m / A."""
    size = np.asarray(tank_size)
    middle = np.all(np.abs(positions[:, :2] - size[:2] / 2) < size[:2] / 4, axis=1)
    area = float(np.prod(size[:2] / 2))
    z, p = positions[middle, 2], pressures[middle]
    rank_from_top = np.empty(len(z))
    rank_from_top[np.argsort(-z)] = np.arange(len(z))
    expected = g * particle_mass * (rank_from_top + 0.5) / area
    bottom = float(expected.max())
    edges = np.arange(2 * spacing, z.max() - 2 * spacing + 1e-12, spacing)
    worst = 0.0
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (z >= lo) & (z < hi)
        if sel.any():
            worst = max(worst, abs(p[sel].mean() - expected[sel].mean()))
    deep = (z > 2 * spacing) & (z < z.max() - 2 * spacing)
    mean = abs(p[deep].mean() - expected[deep].mean()) if deep.any() else math.nan
    return worst / bottom, mean / bottom, bottom


def rest_depth(count, tank_size, particle_mass, rest_density):
    """N m / (ρ₀ A), m: the depth that ``count`` particles fill at rest density on the floor
    of a 3D tank."""
    return count * particle_mass / (rest_density * tank_size[0] * tank_size[1])


def depth_error(positions, tank_size, particle_mass, rest_density):
    """Twice the mean particle height over the rest depth, minus 1: how far a layer at rest
    on the whole floor stands over (+) or short of (−) its volume at ρ₀ (a lattice of whole
    layers from s/2 up reads exactly 0)."""
    depth = rest_depth(len(positions), tank_size, particle_mass, rest_density)
    return float(2.0 * positions[:, 2].mean() / depth - 1.0)


class Oscillation(NamedTuple):
    """A fitted free oscillation: period (s), amplitude decay rate γ (1/s), amplitude at the
    first sample (the signal's unit), and the share of the signal's variance about its straight
    line that the swing explains (1: all of it; near 0: scatter with no swing in it)."""

    period: float
    decay_rate: float
    amplitude: float
    explained: float


def _oscillation_residual(t, x, period, decay_rate):
    """(residual, amplitude) of e^(−γt)(a sin ωt + b cos ωt) + c + d t fitted to x(t)."""
    w, envelope = 2.0 * math.pi / period, np.exp(-decay_rate * t)
    basis = np.column_stack([envelope * np.sin(w * t), envelope * np.cos(w * t), np.ones_like(t), t - t.mean()])
    coefficients = np.linalg.lstsq(basis, x, rcond=None)[0]
    return float(np.sum((basis @ coefficients - x) ** 2)), math.hypot(coefficients[0], coefficients[1])


def damped_oscillation(t, x, shortest, longest, samples=200, decay_samples=21):
    """The decaying sinusoid on a straight line, e^(−γt)(a sin ωt + b cos ωt) + c + d t, that
    fits x(t) best in least squares: the period searched between ``shortest`` and ``longest``
    s in ``samples`` geometric steps, γ from 0 to 10 e-folds over the record in
    ``decay_samples``, then both refined around the best pair. Unlike mean crossings, scatter
    on the signal does not add crossings that shorten the period, and the swing's decay does
    not leave its last periods, all scatter, to count as much as its first."""
    t, x = np.asarray(t, float), np.asarray(x, float)
    t = t - t[0]
    periods = np.geomspace(shortest, longest, samples)
    decays = np.linspace(0.0, 10.0 / max(t[-1], 1e-12), decay_samples)
    for _ in range(3):  # the grid, then twice a finer one around its best point
        best = min((_oscillation_residual(t, x, p, g)[0], p, g) for p in periods for g in decays)
        _, period, decay = best
        step_p, step_g = periods[1] / periods[0], decays[1] - decays[0]
        periods = np.geomspace(period / step_p, period * step_p, 21)
        decays = np.linspace(max(0.0, decay - step_g), decay + step_g, 11)
    residual, amplitude = _oscillation_residual(t, x, period, decay)
    line = np.column_stack([np.ones_like(t), t])
    about_line = float(np.sum((x - line @ np.linalg.lstsq(line, x, rcond=None)[0]) ** 2))
    return Oscillation(float(period), float(decay), amplitude, 1.0 - residual / about_line if about_line > 0.0 else 0.0)


def standing_wave_period(length, depth, g):
    """First sloshing mode of a rectangular tank (linear wave theory): 2π/√(g k tanh(k d)), k = π/L."""
    k = math.pi / length
    return 2.0 * math.pi / math.sqrt(g * k * math.tanh(k * depth))


def pareto_front(costs, errors):
    """Indices of the points no other point beats in both cost and error, by cost."""
    points = sorted(range(len(costs)), key=lambda i: (costs[i], errors[i]))
    front, best = [], math.inf
    for i in points:
        if errors[i] < best:
            front.append(i)
            best = errors[i]
    return front


def mechanical_energy(positions, velocities, mass, g):
    """Σ ½ m v² + m g z, J (z up from the floor; 2D: per metre of depth)."""
    return float(0.5 * mass * np.sum(velocities ** 2) + mass * g * np.sum(positions[:, 2]))


def internal_energy(densities, rest_density, stiffness, mass, negative_pressure=True):
    """Elastic energy of the equation of state p = k(ρ − ρ₀), J: Σ m u(ρ) with
    u = ∫_{ρ₀}^{ρ} p/ρ'² dρ' = k (ln(ρ/ρ₀) + ρ₀/ρ − 1), since du = (p/ρ²) dρ for a
    barotropic fluid. With ``negative_pressure`` false (p clamped at 0) only ρ > ρ₀ stores
    energy. Kinetic + potential + this is what an energy-conserving scheme keeps."""
    rho = np.asarray(densities, float)
    u = stiffness * (np.log(rho / rest_density) + rest_density / rho - 1.0)
    if not negative_pressure:
        u = np.where(rho > rest_density, u, 0.0)
    return float(mass * u.sum())
