"""Divergence-free SPH (Bender & Koschier 2015, "Divergence-free smoothed particle
hydrodynamics", SCA; extended in IEEE TVCG 2017) on the cubic spline, with the tank's walls
in the sums (``walls``).

One step (the 2015 paper's algorithm 1):
  1. non-pressure accelerations a (viscosity, surface tension, gravity, the user's forcing),
     kept from the end of the last step;
  2. v* = v + Δt a;
  3. constant-density solve on v*: predicted ρ*_i = ρ_i + Δt Σ_j m (v*_i − v*_j)·∇W_ij,
     κ_i = max(ρ*_i − ρ₀, 0) α_i / Δt², v*_i −= Δt Σ_j m (κ_i/ρ_i + κ_j/ρ_j) ∇W_ij,
     until mean(max(ρ* − ρ₀, 0))/ρ₀ < η (warm-started with the last step's Σκ), then once
     more from ρ* corrected by what the linearisation missed (``CORRECTIONS``);
  4. x += Δt v* (the walls' clamp stays as a last guard);
  5. neighbours, ρ_i = Σ_j m W_ij and α_i = ρ_i / (|Σ_j m ∇W_ij|² + Σ_j |m ∇W_ij|²);
  6. divergence-free solve on v*: the same with κᵛ_i = max(Dρ_i/Dt, 0) α_i / Δt,
     Dρ_i/Dt = Σ_j m (v*_i − v*_j)·∇W_ij, until mean(max(Dρ/Dt, 0)) Δt/ρ₀ < ηᵛ;
  7. v = v*, and the non-pressure accelerations at the new state for the next step;
  8. XSPH: v_i += ε Σ_j m (v_j − v_i) W_ij / ρ̄_ij (``dfsph.xsph``; Monaghan 1989).
A wall enters every sum as rest-density fluid behind the plane (``walls``): ρ₀ F(d) in ρ,
ρ₀ ∇F in Σ m ∇W (and so in α), v_i·ρ₀ ∇F in Dρ/Dt, −Δt (κ_i/ρ_i) ρ₀ ∇F in the velocity
update (the wall takes no κ of its own), and its friction in the viscosity. Δt comes from
the velocity CFL only (no sound speed).

Where this differs from the papers: the density solve's predicted density is clamped at ρ₀
from below (no tension at the free surface, as in SPlisHSPlasH); viscosity is the
Monaghan (1992) / Morris form 2(d + 2) ν Σ (m_j/ρ_j) (v_ij·x_ij)/(|x_ij|² + 0.01h²) ∇W_ij
with ν = μ/ρ₀, and surface tension is Müller et al.'s colour field on the cubic spline,
so μ (Pa·s) and σ (N/m) mean what they mean for the thesis model; the XSPH smoothing (8.)
is numerical damping of particle-scale motion, not part of DFSPH. The output pressure is
p_i = ρ_i (Σκ + Σκᵛ), the pressure whose gradient the two solves applied.

``step`` works on a ``Solver``'s arrays (this module is part of the solver package).
"""
from __future__ import annotations

import math
import time

import numpy as np
from numba import njit, prange

from . import integration
from .cubic_spline import cubic, cubic_gradient_factor, cubic_laplacian
from .forces import FASTMATH, external_acceleration, surface_tension_acceleration
from .neighbours import list_slots
from .walls import near_a_wall, wall_density, wall_friction, wall_laplacian


@njit(inline="always", cache=True)
def factor(rho, gx, gy, gz, squares):
    """α = ρ / (|Σ m ∇W (+ ρ₀ ∇F)|² + Σ |m ∇W|²), 0 for a lone particle (the sums zero)."""
    denominator = gx * gx + gy * gy + gz * gz + squares
    return rho / denominator if denominator > 0.0 else 0.0


@njit(inline="always", cache=True)
def _gradient_slots(pair_gradient, i, stride, neighbour_count):
    """Particle i's slots of the three rows of ``pair_gradient`` (m ∇W_ij by component: LLVM
    vectorises the pair loops over 1-D rows, not over a 2-D array)."""
    return (list_slots(pair_gradient[0], i, stride, neighbour_count),
            list_slots(pair_gradient[1], i, stride, neighbour_count),
            list_slots(pair_gradient[2], i, stride, neighbour_count))


@njit(parallel=True, fastmath=FASTMATH, cache=True, nogil=True)
def density_and_factor(position, n, neighbour_list, stride, neighbour_count, h, mass, sigma, rest_density,
                       walls, tank, dim, table, inv_step, edges, corners, density, alpha, pair_gradient,
                       wall_gradient, wall_fraction, fluid_gradient, gradient_squares):
    """ρ_i = Σ_j m W_ij (+ ρ₀ F) and α_i = ρ_i / (|Σ m ∇W|² + Σ |m ∇W|²) (0 for a lone particle).

    Also keeps what both solves read at these positions, so that their iterations evaluate
    no kernel and read no neighbour's position: m ∇W_ij in the neighbour list's slots
    (``pair_gradient``, float32, 1/m² · kg; SPlisHSPlasH precomputes V_j ∇W_ij the same way),
    the walls' F_i and ∇F_i (1/m), and the fluid's Σ m ∇W and Σ |m ∇W|² (α at another wall
    gradient)."""
    # one 1-D row per component, indexed from the list's first slot: here (a loop that stores)
    # LLVM vectorises this form and not ``list_slots`` views (782 against 1051 µs, 4536
    # particles of the water dam break at 0.3 s)
    gradient_x, gradient_y, gradient_z = pair_gradient[0], pair_gradient[1], pair_gradient[2]
    for i in prange(n):
        base = i * stride
        count = neighbour_count[i]
        rho = gx = gy = gz = squares = 0.0
        xi, yi, zi = position[i, 0], position[i, 1], position[i, 2]  # read once: the stores below could alias it
        for c in range(count):
            j = neighbour_list[base + c]
            dx, dy, dz = xi - position[j, 0], yi - position[j, 1], zi - position[j, 2]
            r = math.sqrt(dx * dx + dy * dy + dz * dz)
            rho += mass * cubic(r, h, sigma)
            g = mass * cubic_gradient_factor(r, h, sigma)
            gradient_x[base + c], gradient_y[base + c], gradient_z[base + c] = g * dx, g * dy, g * dz
            gx += g * dx
            gy += g * dy
            gz += g * dz
            squares += g * g * r * r
        fluid_gradient[i, 0], fluid_gradient[i, 1], fluid_gradient[i, 2] = gx, gy, gz
        gradient_squares[i] = squares
        density[i] = rho
    # the walls in a loop of their own: inlined into the pair loop's body, their table
    # lookups kept LLVM from vectorising it
    for i in prange(n):
        f = wx = wy = wz = 0.0
        if walls:
            f, wx, wy, wz = wall_density(position[i], tank, dim, table, inv_step, h, edges, corners)
        wall_gradient[i, 0], wall_gradient[i, 1], wall_gradient[i, 2] = wx, wy, wz
        wall_fraction[i] = f
        rho = density[i] + rest_density * f
        density[i] = rho
        alpha[i] = factor(rho, fluid_gradient[i, 0] + rest_density * wx, fluid_gradient[i, 1] + rest_density * wy,
                          fluid_gradient[i, 2] + rest_density * wz, gradient_squares[i])


@njit(parallel=True, fastmath=FASTMATH, cache=True, nogil=True)
def pressure_kick(velocity, kappa_ratio, n, neighbour_list, stride, neighbour_count, pair_gradient, wall_gradient,
                  rest_density, dt):
    """v_i −= Δt [Σ_j (κ_i/ρ_i + κ_j/ρ_j) m ∇W_ij + (κ_i/ρ_i) ρ₀ ∇F] (a gather: reads
    ``kappa_ratio`` = κ/ρ, divided once per particle rather than once per pair; writes v_i)."""
    for i in prange(n):
        js = list_slots(neighbour_list, i, stride, neighbour_count)
        ux, uy, uz = _gradient_slots(pair_gradient, i, stride, neighbour_count)
        ki = kappa_ratio[i]
        ax = ay = az = 0.0
        for c in range(len(js)):
            k = ki + kappa_ratio[js[c]]
            ax += k * ux[c]
            ay += k * uy[c]
            az += k * uz[c]
        wall = ki * rest_density
        velocity[i, 0] -= dt * (ax + wall * wall_gradient[i, 0])
        velocity[i, 1] -= dt * (ay + wall * wall_gradient[i, 1])
        velocity[i, 2] -= dt * (az + wall * wall_gradient[i, 2])


# the divergence solve leaves out particles with fewer neighbours than this (3D, 2D): at the
# free surface the kernel sum is short, α is large and κᵛ would throw them (SPlisHSPlasH's
# DFSPH uses the same thresholds)
SURFACE_NEIGHBOURS = {3: 20, 2: 7}


@njit(parallel=True, fastmath=FASTMATH, cache=True, nogil=True)
def stiffness(position, velocity, n, neighbour_list, stride, neighbour_count, pair_gradient, rest_density, density,
              alpha, wall_gradient, dt, divergence, surface, predict, wall_fraction, fluid_gradient, gradient_squares,
              tank, dim, table, inv_step, h, edges, corners, predicted, kick_gradient, kappa, kappa_ratio, relaxation,
              correct, mass, sigma, offset, refresh, wall_reference, reference_fraction, linear_reach):
    """One iteration's κ (m²/s²) into ``kappa`` and κ/ρ into ``kappa_ratio``, from the rate of
    density change of the current v*, Dρ_i/Dt = Σ_j m (v_i − v_j)·∇W_ij + the walls';
    κ is the error's Jacobi step scaled by ``relaxation`` ω. Returns the mean and the largest
    error it corrects: density solve
    max(ρ + Δt Dρ/Dt − ρ₀, 0)/ρ₀, divergence solve max(Dρ/Dt, 0) Δt/ρ₀ over particles with
    at least ``surface`` neighbours (the others take no κᵛ). One pass (rate, walls, κ and
    the error) rather than four.

    The walls at rest add ρ₀ v_i·∇F, linearised at x; with ``predict`` (the density solve)
    they are taken at the predicted position x* = x + Δt v* instead: ρ₀ (F(x*) − F(x))/Δt,
    with ∇F(x*) into ``kick_gradient`` (the kick's wall term) and α at x*,
    ρ_i / (|Σ m ∇W + ρ₀ ∇F(x*)|² + Σ |m ∇W|²). A particle moving at 3 m/s crosses the walls'
    contact term (``walls.CONTACT``, half a spacing deep) within one step, where the gradient
    at x does not see it (+95 % compression in the 2D dam break). F(x*) and ∇F(x*) are read off
    the tables at ``refresh`` (the solve's first call, the correcting one), wherever x* has
    moved more than ``linear_reach`` m from where they were last read (``wall_reference``,
    with F there in ``reference_fraction``) and within that of a plane (F has a kink at
    it); elsewhere F is taken linearised about that point and ∇F as there (``LINEAR_REACH``).

    With ``correct`` (the density solve, once converged: ``CORRECTIONS``) ρ* first takes what
    the linear prediction misses, the kernel sum at the predicted positions x* = x + Δt v*,
    Σ_j m W(|x*_i − x*_j|), less the fluid's part of the prediction, ρ_i − ρ₀ F_i + Δt Σ_j
    (v*_i − v*_j)·m ∇W_ij (kg/m³; the walls' part is ρ₀ F(x*) in both). ``density`` holds
    ρ_i + the last ``offset``; both move to the new offset. In this pass rather than one of its
    own, which read the same neighbours and velocities. Each call without ``correct`` keeps x*
    in ``predicted``, which the correcting call (always straight after one, no kick between)
    reads: 3 loads a pair rather than 6."""
    total = 0.0
    largest = 0.0
    for i in prange(n):
        js = list_slots(neighbour_list, i, stride, neighbour_count)
        ux, uy, uz = _gradient_slots(pair_gradient, i, stride, neighbour_count)
        rate = 0.0
        vx, vy, vz = velocity[i, 0], velocity[i, 1], velocity[i, 2]
        for c in range(len(js)):
            j = js[c]
            rate += (vx - velocity[j, 0]) * ux[c] + (vy - velocity[j, 1]) * uy[c] + (vz - velocity[j, 2]) * uz[c]
        if correct:  # x* of every particle is in ``predicted``, from the call before (the same v*)
            xi, yi, zi = predicted[i, 0], predicted[i, 1], predicted[i, 2]
            summed = 0.0
            for c in range(len(js)):
                j = js[c]
                dx, dy, dz = xi - predicted[j, 0], yi - predicted[j, 1], zi - predicted[j, 2]
                summed += cubic(math.sqrt(dx * dx + dy * dy + dz * dz), h, sigma)
            new = mass * summed - (density[i] - offset[i] - rest_density * wall_fraction[i] + dt * rate)
            density[i] += new - offset[i]
            offset[i] = new
        a = alpha[i]
        if not correct:
            for axis in range(3):
                predicted[i, axis] = position[i, axis] + dt * velocity[i, axis]
        if predict:
            dx = predicted[i, 0] - wall_reference[i, 0]
            dy = predicted[i, 1] - wall_reference[i, 1]
            dz = predicted[i, 2] - wall_reference[i, 2]
            if (refresh or dx * dx + dy * dy + dz * dz > linear_reach * linear_reach
                    or near_a_wall(predicted[i], tank, dim, linear_reach)):
                f, wx, wy, wz = wall_density(predicted[i], tank, dim, table, inv_step, h, edges, corners)
                kick_gradient[i, 0], kick_gradient[i, 1], kick_gradient[i, 2] = wx, wy, wz
                for axis in range(3):
                    wall_reference[i, axis] = predicted[i, axis]
                reference_fraction[i] = f
            else:
                wx, wy, wz = kick_gradient[i, 0], kick_gradient[i, 1], kick_gradient[i, 2]
                f = reference_fraction[i] + wx * dx + wy * dy + wz * dz
            rate += rest_density * (f - wall_fraction[i]) / dt
            a = factor(density[i], fluid_gradient[i, 0] + rest_density * wx, fluid_gradient[i, 1] + rest_density * wy,
                       fluid_gradient[i, 2] + rest_density * wz, gradient_squares[i])
        else:
            rate += rest_density * (velocity[i, 0] * wall_gradient[i, 0] + velocity[i, 1] * wall_gradient[i, 1]
                                    + velocity[i, 2] * wall_gradient[i, 2])
        if divergence:
            error = max(rate, 0.0) * dt if neighbour_count[i] - 1 >= surface else 0.0
        else:
            error = max(density[i] + dt * rate - rest_density, 0.0)
        k = relaxation * error * a / (dt * dt)
        kappa[i] = k
        kappa_ratio[i] = k / density[i]
        total += error
        largest = max(largest, error)
    return (total / (n * rest_density) if n else 0.0), largest / rest_density


@njit(parallel=True, fastmath=FASTMATH, cache=True, nogil=True)
def nonpressure_accelerations(position, velocity, density, n, neighbour_list, stride, neighbour_count, h, mass,
                              sigma, kinematic_viscosity, surface_tension, threshold, use_viscosity,
                              use_surface_tension, walls, tank, dim, table, inv_step, edges, corners, wall_gradient,
                              forcing, accel, xsph, smoothed):
    """Viscosity (Monaghan/Morris), colour-field surface tension, gravity and forcing, m/s²;
    with ``xsph`` ε > 0 also the XSPH-smoothed velocities v_i + ε Σ_j m (v_j − v_i) W_ij / ρ̄_ij,
    ρ̄_ij = (ρ_i + ρ_j)/2, into ``smoothed`` (the same neighbours, read once).

    The pair loop takes every sum whatever the flags, which select what is applied: with a
    test per term inside it LLVM left the loop scalar (4536 particles of the water dam break
    at 0.3 s: 1.89 ms a pass with every term, against 0.84 without the tests; with viscosity
    and surface tension off 0.83 against 0.80), so a term switched off saved nothing anyway."""
    eps = 0.01 * h * h
    for i in prange(n):
        js = list_slots(neighbour_list, i, stride, neighbour_count)
        vx = vy = vz = cx = cy = cz = lap = 0.0
        xx = xy = xz = 0.0  # the XSPH sum
        xi, yi, zi = position[i, 0], position[i, 1], position[i, 2]
        ui, vi, wi = velocity[i, 0], velocity[i, 1], velocity[i, 2]
        rho = density[i]
        for c in range(len(js)):
            j = js[c]
            dx, dy, dz = xi - position[j, 0], yi - position[j, 1], zi - position[j, 2]
            r2 = dx * dx + dy * dy + dz * dz
            r = math.sqrt(r2)
            volume = mass / density[j]
            g = volume * cubic_gradient_factor(r, h, sigma)
            du, dv, dw = ui - velocity[j, 0], vi - velocity[j, 1], wi - velocity[j, 2]
            w = 2.0 * mass / (rho + density[j]) * cubic(r, h, sigma)  # XSPH: pairwise antisymmetric, Σ m v kept
            xx -= w * du
            xy -= w * dv
            xz -= w * dw
            w = g * (du * dx + dv * dy + dw * dz) / (r2 + eps)  # viscosity
            vx += w * dx
            vy += w * dy
            vz += w * dz
            cx += g * dx  # the colour field's gradient and Laplacian
            cy += g * dy
            cz += g * dz
            lap += volume * cubic_laplacian(r, h, sigma, dim)
        ax, ay, az = external_acceleration(i, position, velocity, forcing)
        at_wall = walls and near_a_wall(position[i], tank, dim, h)
        if use_viscosity:
            if at_wall:  # the wall at rest: v_ib = v_i
                fx, fy, fz = wall_friction(position[i], velocity[i], tank, dim, table, inv_step)
                vx += fx
                vy += fy
                vz += fz
            k = 2.0 * (dim + 2.0) * kinematic_viscosity
            ax += k * vx
            ay += k * vy
            az += k * vz
        if use_surface_tension:
            if at_wall:  # the walls are water for the colour field: no surface along them
                cx += wall_gradient[i, 0]
                cy += wall_gradient[i, 1]
                cz += wall_gradient[i, 2]
                lap += wall_laplacian(position[i], tank, dim, table, inv_step)
            sx, sy, sz = surface_tension_acceleration(surface_tension, threshold, cx, cy, cz, lap, density[i])
            ax += sx
            ay += sy
            az += sz
        accel[i, 0], accel[i, 1], accel[i, 2] = ax, ay, az
        if xsph > 0.0:
            smoothed[i, 0] = velocity[i, 0] + xsph * xx
            smoothed[i, 1] = velocity[i, 1] + xsph * xy
            smoothed[i, 2] = velocity[i, 2] + xsph * xz


# The density solve predicts ρ* linearly, ρ + Δt Dρ/Dt, and over the 3D water dam break's
# collapse the kernel sum at x + Δt v* came out up to 4.5 % above it (λ = 0.5; what a step
# then left was ρ/ρ₀ − 1 above the 1 % allowed, and ``time_step.max_compression`` redid 43 of
# 1025 steps in 2 s at λ = 0.3). So once the linear solve has converged, what it missed is
# added to ρ_i (``stiffness`` with ``correct``) and the solve goes on from there, CORRECTIONS
# times a step (one left 2–6 steps in 2 s to redo at λ = 0.3–0.5). The offset stayed below
# NONLINEAR_BOUND (Δt |v|max / h)² (measured up to 1.46 ×, 0–12 s of that dam break): it is not
# computed where that bound is under NONLINEAR_SKIP × the largest compression allowed (at rest).
CORRECTIONS = 1
# Between the density solve's iterations x* moves only by the pressure kicks; within LINEAR_REACH
# spacings s of where the walls' tables were last read (and as far from every plane) F is taken
# linearised, F(x*_ref) + ∇F·Δx*: off by about max|F''| Δx* (Δx* + table step)/2 ≈ 2·10⁻⁵
# (max|F''| = 5.07/s², at the contact's reach; the tables' step h/1024 ≈ Δx* here; a scan of
# 40 000 random points within 1.5 h of the planes, edges and corners read 2.1·10⁻⁵ at most),
# a tenth of the rest target η. It saves the tables' reads in most iterations (4536 particles of
# the 3D water dam break, one solve from the same state, best of 9: at 0.3 s 3.22 → 3.02 ms in
# 5 iterations, at 3 s 12.46 → 12.12 ms in 22, at 6 s 9.07 → 8.73 ms in 29; 2026-12-23)
LINEAR_REACH = 0.002
NONLINEAR_BOUND = 2.0
NONLINEAR_SKIP = 0.25
WARM_START = 0.5  # share of the last step's Σκ a solve starts from (as SPlisHSPlasH's DFSPH)


def _solve(s, dt, kappa_sum, divergence, target=None):
    """One of the two solves on s._velocity (v*), the density solve to the mean error
    ``target``; returns (iterations, final mean error).
    Warm start: half of the last step's Σκ is applied first and the sum grows from it; the
    iterations only add pressure (κ ≥ 0), so the half keeps a pressure no longer needed
    from lingering (with all of it, an expanding fluid kept being pushed apart). Into a
    longer step κ is carried as the velocity change it makes, κ Δt² (density solve,
    κ ∝ 1/Δt²) and κᵛ Δt (divergence solve, κᵛ ∝ 1/Δt): a short step (``advance`` lands on
    the period with one) otherwise handed its 1/Δt² pressure to the next full step, which
    threw particles at the dam-break front to 57 m/s. Into a shorter step κ is carried as
    it is, a pressure: scaled up by the same rule, it made a step shortened to a third
    (``time_step.max_compression``) push the 2D water sloshing from 2 % below its starting
    energy to 0.8 % above it within 3 ms."""
    n, fl, settings = s.n, s.fluid, s.scene.dfsph
    predict = not divergence and s.scene.walls == "volume"
    _, tank, dim, table, inv_step, edges, corners = s.wall_args()
    return _iterate(s._position, s._velocity, n, s._neighbour_list, s._stride, s._neighbour_count, s._pair_gradient,
                    fl.rest_density, s._density, s._alpha, s._wall_gradient, dt, divergence, SURFACE_NEIGHBOURS[s.dim],
                    predict, s._wall_fraction, s._fluid_gradient, s._gradient_squares, tank, dim, table, inv_step,
                    fl.support_radius, edges, corners, s._predicted,
                    s._predicted_wall_gradient if predict else s._wall_gradient,
                    s._pressure_term,  # this iteration's κ (scratch: DFSPH has no p/ρ² of its own)
                    s._kappa_ratio, 1.0 if divergence else settings.relaxation, kappa_sum,
                    WARM_START * min(1.0, s._kappa_dt / dt) ** (1 if divergence else 2),
                    settings.divergence_error_target if divergence else target,
                    math.inf if divergence else settings.max_density_error,
                    settings.divergence_min_iterations if divergence else settings.min_iterations,
                    settings.max_iterations, 0 if divergence else CORRECTIONS, fl.particle_mass, s.kernel_sigma,
                    s._scratch1, s._wall_reference, s._reference_wall_fraction, LINEAR_REACH * s.spacing)


def density_target(s):
    """The density solve's target η for the step about to start (called before its kick):
    ``dfsph.rest_density_error_target`` where the water is slow enough for Δt to stay at its
    cap, λ d/|v|max ≥ ``time_step.dt`` (``DfsphSettings``), else ``dfsph.density_error_target``."""
    settings, ts = s.scene.dfsph, s.scene.time_step
    if not settings.rest_density_error_target:
        return settings.density_error_target
    at_rest = integration.max_speed(s._velocity, s.n) * ts.dt <= ts.cfl_factor * s.spacing
    return settings.rest_density_error_target if at_rest else settings.density_error_target


@njit(cache=True, nogil=True)
def _iterate(position, velocity, n, neighbour_list, stride, neighbour_count, pair_gradient, rest_density, density,
             alpha, wall_gradient, dt, divergence, surface, predict, wall_fraction, fluid_gradient, gradient_squares,
             tank, dim, table, inv_step, h, edges, corners, predicted, kick_gradient, kappa, kappa_ratio, relaxation,
             kappa_sum, warm, target, largest_allowed, least, most, corrections, mass, sigma, offset, wall_reference,
             reference_fraction, linear_reach):
    """``_solve``'s iterations, compiled: the warm start (``warm`` × Σκ) applied, then
    ``stiffness`` and ``pressure_kick`` until the mean error is below ``target`` and the
    largest at most ``largest_allowed`` after at least ``least`` iterations, or ``most``;
    ``corrections`` times, once converged, ρ* is corrected (``stiffness`` with ``correct``, unless
    Δt |v|max is too short for it to matter, ``NONLINEAR_BOUND``) and the test made again;
    returns (iterations, mean error). From Python each iteration paid about 30 µs of
    dispatch for its two passes' 40 arguments (4536 particles: 0.4 ms of a 10 ms step at rest)."""
    for i in range(n):
        kappa_sum[i] *= warm
        kappa_ratio[i] = kappa_sum[i] / density[i]
    pressure_kick(velocity, kappa_ratio, n, neighbour_list, stride, neighbour_count, pair_gradient, wall_gradient,
                  rest_density, dt)
    iteration = corrected = 0
    correct = False
    if corrections:
        offset[:n] = 0.0
    while True:
        refresh = correct or iteration == 0  # the walls read off their tables (``LINEAR_REACH``)
        error, largest = stiffness(position, velocity, n, neighbour_list, stride, neighbour_count, pair_gradient,
                                   rest_density, density, alpha, wall_gradient, dt, divergence, surface, predict,
                                   wall_fraction, fluid_gradient, gradient_squares, tank, dim, table, inv_step, h,
                                   edges, corners, predicted, kick_gradient, kappa, kappa_ratio, relaxation,
                                   correct, mass, sigma, offset, refresh, wall_reference,
                                   reference_fraction, linear_reach)
        correct = False
        done = (iteration >= least and error < target and largest <= largest_allowed) or iteration >= most
        if done and corrected < corrections:
            corrected += 1
            reach = dt * integration.max_speed(velocity, n) / h
            if NONLINEAR_BOUND * reach * reach > NONLINEAR_SKIP * largest_allowed:
                correct = True
                continue  # the errors again, from the corrected ρ*, before any further kick
        if done:
            return iteration, error
        pressure_kick(velocity, kappa_ratio, n, neighbour_list, stride, neighbour_count, pair_gradient,
                      kick_gradient, rest_density, dt)
        for i in range(n):
            kappa_sum[i] += kappa[i]
        iteration += 1


def step(solver, dt):
    """One DFSPH step (module docstring) on a ``Solver``'s arrays; returns the largest drift
    speed, m/s. Lists, ρ and α at x_t and the non-pressure accelerations come from the last
    step's end (or ``Solver.evaluate``)."""
    s = solver
    n = s.n
    t0 = time.perf_counter()
    target = density_target(s)                                               # from v at the step's start
    integration.kick(s._velocity, s._accel, n, dt, s._velocity)            # v* = v + Δt a
    s.last_iterations, s.last_compression = _solve(s, dt, s._kappa_density, divergence=False, target=target)
    t1 = time.perf_counter()
    drift_speed = integration.max_speed(s._velocity, n)
    integration.drift_and_collide(s._position, s._velocity, n, dt, s._centre, s._half_extent,
                                  s.fluid.restitution)
    t2 = time.perf_counter()
    s.sort_and_density()                                                      # lists, ρ, α at x + Δt v*
    t3 = time.perf_counter()
    s.last_divergence_iterations, s.last_divergence_error = _solve(s, dt, s._kappa_divergence, divergence=True)
    s._kappa_dt = dt  # the Δt both Σκ were solved for (the next step's warm start rescales them)
    np.multiply(s._density[:n], s._kappa_density[:n] + s._kappa_divergence[:n], out=s._pressure[:n])
    t4 = time.perf_counter()
    accelerations_and_smoothing(s, s.scene.dfsph.xsph)                        # a at the new state, XSPH
    s.pass_seconds["pressure_solve"] += t1 - t0
    s.pass_seconds["divergence_solve"] += t4 - t3
    s.pass_seconds["integrate"] += t2 - t1
    return drift_speed


def accelerations_and_smoothing(s, xsph):
    """The non-pressure accelerations at the state into ``s._accel`` (where the spline's
    solvers keep them between steps), and with ``xsph`` ε > 0 the velocities XSPH-smoothed."""
    t0 = time.perf_counter()
    nonpressure_pass(s, s._accel, xsph)
    if xsph > 0.0:  # v smoothed, in the sort's scratch until now
        np.copyto(s._velocity[:s.n], s._scratch3[:s.n])
    s.pass_seconds["forces"] += time.perf_counter() - t0


def nonpressure_pass(s, out, xsph=0.0):
    """The non-pressure accelerations of all particles into ``out`` (``Solver.force_pass``);
    with ``xsph`` ε > 0 also their XSPH-smoothed velocities into ``s._scratch3``."""
    fl = s.fluid
    nonpressure_accelerations(s._position, s._velocity, s._density, s.n, s._neighbour_list, s._stride,
                              s._neighbour_count, fl.support_radius, fl.particle_mass, s.kernel_sigma,
                              fl.viscosity / fl.rest_density, fl.surface_tension, fl.surface_threshold,
                              s.uses_viscosity, s.uses_surface_tension, *s.wall_args(), s._wall_gradient,
                              s.forcing_vector(), out, xsph, s._scratch3)
