"""The report's stability matrix: stiff, viscous, forced and degenerate runs, each judged
by NaN, escaped particles, density ratio and (unforced) energy gain."""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from .. import metrics
from ..scene import load_scene
from ..solver import SimulationDiverged, Solver
from .cases import CONSERVATIVE, CONSERVATIVE_LABEL, gravity


@dataclass
class StabilityCase:
    name: str
    scene: str
    overrides: dict
    duration: float
    must_be_stable: bool
    forced: bool = False
    setup: object = None      # fn(solver) before the run
    during: object = None     # fn(solver) at each sample
    samples: list = field(default_factory=list)


def alternating_push(s):
    """±3 m/s² along x, the sign flipping every 2 s (the long runs' forcing)."""
    phase = int(s.time / 2.0) % 2
    s.set_body_acceleration(((3.0 if phase else -3.0), 0.0, 0.0))


def stability_cases(quick):
    cases = []
    for k in (3.0, 30.0, 300.0, 3000.0):
        for mode in ("adaptive", "fixed"):
            ts = {"mode": mode, "dt": 0.005} if mode == "fixed" else {}
            # promised: adaptive steps up to k = 30 with model.md's pressure force; stiffer
            # runs gain energy (a Spiky gradient on a Poly6 density is not conservative)
            cases.append(StabilityCase(f"k={k:g} {mode}" + (" Δt=5ms" if mode == "fixed" else ""),
                                       "dam_break_2d", {"fluid": {"stiffness": k}, "time_step": ts},
                                       0.5 if quick else 2.0, must_be_stable=(mode == "adaptive" and k <= 30)))
        if k >= 300:
            cases.append(StabilityCase(f"k={k:g} adaptive λ=0.1", "dam_break_2d",
                                       {"fluid": {"stiffness": k}, "time_step": {"cfl_factor": 0.1}},
                                       0.5 if quick else 2.0, must_be_stable=False))
            cases.append(StabilityCase(f"k={k:g} adaptive, {CONSERVATIVE_LABEL}", "dam_break_2d",
                                       {"fluid": {"stiffness": k}, **CONSERVATIVE},
                                       0.5 if quick else 2.0, must_be_stable=True))
    for mu in (3.5, 35.0, 350.0):
        cases.append(StabilityCase(f"μ={mu:g} Pa·s adaptive", "dam_break_2d", {"fluid": {"viscosity": mu}},
                                   0.5 if quick else 2.0, must_be_stable=True))
    cases.append(StabilityCase("σ=7.28 N/m (100×) adaptive", "dam_break_2d",
                               {"fluid": {"surface_tension": 7.28}}, 0.5 if quick else 2.0, True))
    for c in (0.0, 0.5, 1.0):
        cases.append(StabilityCase(f"restitution {c:g}", "dam_break_2d", {"fluid": {"restitution": c}},
                                   0.5 if quick else 2.0, True))
    pcisph = {"pressure_solver": "pcisph", "time_step": {"dt": 0.005}}
    # not promised: over 2 s PCISPH gains energy (the full run: +4000 %), see the text
    cases.append(StabilityCase("PCISPH dam break", "dam_break_2d", pcisph, 0.5 if quick else 2.0, False))
    cases.append(StabilityCase("block dropped from 2× the layer height (drop_3d)", "drop_3d", {},
                               0.6 if quick else 2.0, True))

    def coincident(s):
        positions = s.positions.copy()
        positions[1] = positions[0] + np.array([1e-6, 0, 0]) * s.fluid.support_radius
        s.set_state(positions=positions)
    cases.append(StabilityCase("two particles 10⁻⁶ h apart", "dam_break_2d", {}, 0.3 if quick else 1.0, True,
                               setup=coincident))

    def huge_push(s):
        s.set_body_acceleration((200.0, 0.0, 0.0) if s.time < 0.2 else (0.0, 0.0, 0.0))
    # not promised: with k = 3 a 20 g push compresses the "gas" many times over (model.md)
    cases.append(StabilityCase("push 200 m/s² for 0.2 s", "dam_break_2d", {}, 0.6 if quick else 2.0, False,
                               forced=True, during=huge_push))
    drops = 200 if quick else 2000
    rng = np.random.default_rng(7)

    def droplets(s):
        for _ in range(drops // 20):  # the solver refuses those that would land on water
            x = rng.uniform(0.1, s.scene.tank_size[0] - 0.1)
            try:
                s.add_droplet((x, 0.0, s.scene.tank_size[2] - 0.1), 0.03)
            except ValueError:
                pass
    cases.append(StabilityCase(f"{drops} droplets", "dam_break_2d", {"max_particles": 20000},
                               0.4 if quick else 2.0, True, forced=True, during=droplets))
    long_run = 10.0 if quick else 600.0
    cases.append(StabilityCase(f"{long_run:g} s with alternating pushes", "dam_break_2d", {}, long_run, True,
                               forced=True, during=alternating_push))
    # promised since the evolved density is replaced by the kernel sum every 20 steps; sampled
    # every 5 s over 600 s: ρ/ρ₀ ≤ 1.45, mean 0.97–1.01 (without: ≤ 2.35, the mean drifting up
    # to 1.10; before the ρ ≥ m W(0) floor, ρ/ρ₀ = 470 at 600 s)
    cases.append(StabilityCase(f"{long_run:g} s with alternating pushes, k=30, {CONSERVATIVE_LABEL}", "dam_break_2d",
                               {**CONSERVATIVE, "fluid": {"stiffness": 30.0}}, long_run, True, forced=True,
                               during=alternating_push))
    cases += switch_cases(quick)
    return cases + water_stability_cases(quick)


def switch_to(name):
    """A ``during`` that switches the pressure solver to ``name`` once, 0.2 s in; a refused
    switch (PCISPH onto a state compressed beyond what it takes over) leaves the run as it was."""
    tried = []

    def during(s):
        if s.time >= 0.2 and not tried:
            tried.append(s.time)
            try:
                s.set_pressure_solver(name)
            except ValueError:
                pass
    return during


def switch_cases(quick):
    """Live switches between the solvers that share Müller's kernels, in the middle of a dam
    break (0.2 s in); either way the run must stay sound."""
    duration = 0.6 if quick else 2.0
    # not promised: the switch is taken and runs, but PCISPH then gains energy in the dam break
    # as it does from the start (the PCISPH dam break row): +145 % in 0.6 s, +170 % in 2 s
    return [StabilityCase("live switch WCSPH k=300 → PCISPH at 0.2 s", "dam_break_2d", {"fluid": {"stiffness": 300.0}},
                          duration, False, during=switch_to("pcisph")),
            StabilityCase("live switch WCSPH k=3 → PCISPH at 0.2 s (refused: too compressed)", "dam_break_2d", {},
                          duration, True, during=switch_to("pcisph")),
            StabilityCase("live switch PCISPH → WCSPH k=30 at 0.2 s", "dam_break_2d",
                          {"pressure_solver": "pcisph", "time_step": {"dt": 0.005}, "fluid": {"stiffness": 30.0}},
                          duration, True, during=switch_to("wcsph"))]


def water_stability_cases(quick):
    """The same trials for the water model (DFSPH, cubic spline, walls in the sums) on the 2D
    water dam break: all promised."""
    water, short = "dam_break_2d_water", 0.5 if quick else 2.0
    cases = [StabilityCase("DFSPH water dam break", water, {}, short, True)]
    # the spline's other solver, and live switches between the two in the collapse
    cases += [StabilityCase("PCISPH water dam break", water, {"pressure_solver": "pcisph"}, short, True),
              StabilityCase("live switch DFSPH → PCISPH at 0.2 s (water)", water, {}, short, True,
                            during=switch_to("pcisph")),
              StabilityCase("live switch PCISPH → DFSPH at 0.2 s (water)", water, {"pressure_solver": "pcisph"},
                            short, True, during=switch_to("dfsph"))]
    cases += [StabilityCase(f"DFSPH μ={mu:g} Pa·s (100×)", water, {"fluid": {"viscosity": mu}}, short, True)
              for mu in (1.0,)]
    # energy not judged: at 100× the block pulls itself round and the surface energy it gives up
    # (not in the kinetic + potential total) shows as a gain (+15 % in 0.5 s)
    cases.append(StabilityCase("DFSPH σ=7.28 N/m (100×; surface energy not counted)", water,
                               {"fluid": {"surface_tension": 7.28}}, short, True, forced=True))
    cases += [StabilityCase(f"DFSPH restitution {c:g}", water, {"fluid": {"restitution": c}}, short, True)
              for c in (0.0, 0.5, 1.0)]
    cases.append(StabilityCase("DFSPH block dropped from 2× its height", water,
                               {"fluid_blocks": [{"min": [0.6, 0.4], "max": [1.0, 0.8]}]}, short, True))

    def hard_push(s):
        s.set_body_acceleration((1000.0, 0.0, 0.0) if s.time < 0.1 else (0.0, 0.0, 0.0))
    cases.append(StabilityCase("DFSPH push 1000 m/s² for 0.1 s", water, {}, short, True, forced=True,
                               during=hard_push))
    drops = 500 if quick else 5000
    rng = np.random.default_rng(11)

    def droplets(s):
        for _ in range(drops // 20):  # the solver refuses those that would land on water
            try:
                s.add_droplet((rng.uniform(0.1, s.scene.tank_size[0] - 0.1), 0.0, s.scene.tank_size[2] - 0.06),
                              0.03)
            except ValueError:
                pass
    cases.append(StabilityCase(f"DFSPH {drops} droplets", water, {"max_particles": 20000}, short, True,
                               forced=True, during=droplets))
    cases.append(soak_case(10.0 if quick else 600.0))
    return cases


def soak_case(duration):
    """The water dam break (2D) with ``alternating_push`` for ``duration`` simulated seconds:
    the full report's 600 s row, and ``report --soak`` for an hour."""
    return StabilityCase(f"DFSPH {duration:g} s with alternating pushes", "dam_break_2d_water", {}, duration, True,
                         forced=True, during=alternating_push)


def total_energy(solver):
    """Kinetic + potential + the equation of state's elastic energy, J (PCISPH has no
    equation of state: its pressure is a constraint force)."""
    fl = solver.fluid
    e = metrics.mechanical_energy(solver.positions, solver.velocities, fl.particle_mass, gravity(solver))
    if solver.pressure_solver == "wcsph":
        e += metrics.internal_energy(solver.densities, fl.rest_density, fl.stiffness, fl.particle_mass,
                                     solver.scene.negative_pressure)
    return e


DENSITY_RATIO_LIMIT = 10.0   # max ρ/ρ₀ beyond which a state is not water any more
ENERGY_GAIN_LIMIT = 0.10     # (E_max − E₀)/|E₀| an unforced run may show (start-up transients)


def run_stability(case, budget_s):
    """Run one case and judge it: no error, NaN or escaped particle, density ratio below
    ``DENSITY_RATIO_LIMIT``, no energy gain unforced; ``budget_s`` wall seconds at most."""
    s = Solver(load_scene(case.scene, case.overrides))
    if case.setup:
        case.setup(s)
    lid, size = s.scene.tank_size[2], np.array(s.scene.tank_size)
    e0 = total_energy(s)
    worst_density, energy_gain, error, nan, escaped = 0.0, -math.inf, "", 0, 0
    t0 = time.perf_counter()
    try:
        while s.time < case.duration - 1e-9:
            if case.during:
                case.during(s)
            s.advance(min(0.05, case.duration - s.time), deadline=t0 + budget_s)
            if time.perf_counter() - t0 > budget_s:
                error = (f"too slow: {time.perf_counter() - t0:.0f} s wall for t = {s.time:.2f} s "
                         f"(Δt {s.last_dt:.1e} s)")
                break
            nan += int((~np.isfinite(s.positions)).any(axis=1).sum())
            escaped = max(escaped, int(((s.positions < -1e-9) | (s.positions > size + 1e-9)).any(axis=1).sum()))
            worst_density = max(worst_density, float((s.densities / s.fluid.rest_density).max()))
            e = total_energy(s)
            energy_gain = max(energy_gain, (e - e0) / abs(e0))
    except SimulationDiverged as exc:
        error = str(exc).split(";")[0]
    stuck = int((s.positions[:, 2] > lid - s.spacing).sum())
    gained = not case.forced and energy_gain > ENERGY_GAIN_LIMIT
    stable = not error and nan == 0 and escaped == 0 and worst_density < DENSITY_RATIO_LIMIT and not gained
    why = error or ("; ".join(
        ([f"density ratio {worst_density:.1f} ≥ {DENSITY_RATIO_LIMIT:g}: crushed far beyond rest density"]
         if worst_density >= DENSITY_RATIO_LIMIT else []) +
        ([f"gained {100 * energy_gain:.0f} % energy with no forcing"]
         if gained else [])))
    return {"case": case.name, "must_be_stable": case.must_be_stable, "stable": stable, "why": why,
            "max_density_ratio": worst_density, "escaped": escaped, "nan": nan,
            "energy_gain": None if case.forced else energy_gain, "stuck_at_lid": stuck,
            "particles": s.n, "sim_s": s.time, "wall_s": time.perf_counter() - t0,
            "retries": s.retries, "dt_min_hits": s.dt_floor_hits}
