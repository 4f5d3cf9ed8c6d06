"""The report's accuracy cases, each against something independent of the solver:
hydrostatic pressure (exact statics), the dam-break surge front (Martin & Moyce 1952)
and the sloshing period (linear wave theory); the sweep of settings; pass costs."""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from .. import metrics
from ..scene import load_scene, scene_directory
from ..solver import Solver

DATA = Path(__file__).resolve().parent.parent / "data" / "martin_moyce_1952_n2_2.csv"


def martin_moyce():
    """(T, Z) of Martin & Moyce's n² = 2 column (see the CSV's header for the source)."""
    rows = [line.split(",") for line in DATA.read_text().splitlines()
            if line and not line.startswith("#") and not line.startswith("T,")]
    data = np.array(rows, float)
    return data[:, 0], data[:, 1]


def water_overrides():
    """The water model (``config/scenes/defaults_water.yaml``: DFSPH, cubic spline, walls in
    the sums) as overrides of a thesis scene; its support radius is set per scene."""
    data = yaml.safe_load((scene_directory() / "defaults_water.yaml").read_text())
    data = {k: v for k, v in data.items() if k not in ("extends", "description")}
    data["fluid"] = {k: v for k, v in data.get("fluid", {}).items() if k != "support_radius"}
    return data


@dataclass
class Setting:
    """One point of a sweep: a label and scene overrides."""

    label: str
    overrides: dict
    resolution: float = 1.0   # particle spacing relative to the scene's
    water: bool = False       # the water model: h = 2 rest spacings of the scene's particle mass

    def scene(self, name):
        over = json.loads(json.dumps(self.overrides))
        if self.water:
            base = load_scene(name)
            over.setdefault("fluid", {})["support_radius"] = 2.0 * base.fluid.rest_spacing(base.dim)
        if self.resolution != 1.0:  # finer or coarser: m ∝ s^dim, h ∝ s (same neighbours)
            base = load_scene(name, over)
            fluid = over.setdefault("fluid", {})
            fluid["particle_mass"] = base.fluid.particle_mass * self.resolution ** base.dim
            fluid["support_radius"] = base.fluid.support_radius * self.resolution
        return load_scene(name, over)


def sweep(quick, with_pcisph=True, stiffness=(3.0, 30.0, 300.0), water_spacings=()):
    """The settings swept per case: resolution, stiffness, time-step control, pressure solver;
    the water model also at ``water_spacings`` (spacing relative to the scene's; not quick)."""
    out = []
    ks = stiffness[:2] if quick else stiffness
    for k in ks:
        out.append(Setting(f"WCSPH k={k:g} adaptive", {"fluid": {"stiffness": k}}))
    out.append(Setting(f"WCSPH k={ks[-1]:g} fixed dt=1ms", {"fluid": {"stiffness": ks[-1]},
                                                             "time_step": {"mode": "fixed", "dt": 0.001}}))
    for k in ks if not quick else ks[-1:]:
        out.append(Setting(f"WCSPH k={k:g} adaptive {CONSERVATIVE_LABEL}", {"fluid": {"stiffness": k}, **CONSERVATIVE}))
    if not quick:
        out.append(Setting(f"WCSPH k={ks[-1]:g} adaptive λ=0.2", {"fluid": {"stiffness": ks[-1]},
                                                                   "time_step": {"cfl_factor": 0.2}}))
        for r in (1.25, 0.8):
            out.append(Setting(f"WCSPH k={ks[-1]:g} spacing×{r:g}", {"fluid": {"stiffness": ks[-1]}}, r))
    out.append(Setting("DFSPH water", water_overrides(), water=True))
    for r in () if quick else water_spacings:
        out.append(Setting(f"DFSPH water spacing×{r:g}", water_overrides(), r, water=True))
    if with_pcisph:
        out.append(Setting("PCISPH water", {**water_overrides(), "pressure_solver": "pcisph"}, water=True))
        pcisph = {"pressure_solver": "pcisph", "time_step": {"dt": 0.005}}
        out.append(Setting("PCISPH 1%", pcisph))
        if not quick:
            out.append(Setting("PCISPH 0.3%", {"pressure_solver": "pcisph", "time_step": {"dt": 0.005},
                                               "pcisph": {"density_error_target": 0.003}}))
            out.append(Setting("PCISPH 1% spacing×0.8", {"pressure_solver": "pcisph",
                                                         "time_step": {"dt": 0.005}}, 0.8))
    return out


# the energy-conserving WCSPH: density by the continuity equation (so the pressure force's
# work is the elastic energy's change), pressure clamped at 0
CONSERVATIVE = {"density": "continuity", "negative_pressure": False}
CONSERVATIVE_LABEL = "continuity ρ"


class OverBudget(RuntimeError):
    """A run that needed more wall time than the report allows it."""


def gravity(solver):
    """|g| along −z, m/s², from the scene (every scene keeps gravity vertical)."""
    return -solver.fluid.gravity[2]


def run_for(solver, until, sample_every, sample, budget_s):
    """Advance to simulated time ``until`` (s), calling ``sample(solver)`` every ``sample_every``
    s; returns wall seconds spent stepping. Raises OverBudget past ``budget_s`` wall seconds."""
    wall = 0.0
    while solver.time < until - 1e-9:
        t0 = time.perf_counter()
        solver.advance(min(sample_every, until - solver.time), deadline=t0 + budget_s - wall)
        wall += time.perf_counter() - t0
        sample(solver)
        if wall > budget_s:
            raise OverBudget(f"stopped after {wall:.0f} s wall at t = {solver.time:.3f} s "
                             f"(Δt {solver.last_dt:.2e} s, {solver.last_iterations} PCISPH iterations)")
    return wall


# ------------------------------------------------------------------- cases
# the scene each accuracy case runs its settings on
CASE_SCENES = {"hydrostatic_3d": "hydrostatic_3d", "dam_break_2d": "dam_break_mm_2d",
               "dam_break_3d": "dam_break_mm_3d", "sloshing_2d": "slosh_2d"}


def hydrostatic(setting, quick, budget_s):
    s = Solver(setting.scene(CASE_SCENES["hydrostatic_3d"]))
    settle = 1.5 if quick else 4.0
    wall = run_for(s, settle, 0.5, lambda _: None, budget_s)
    worst, mean, bottom = metrics.hydrostatic_profile(s.positions, s.pressures, s.scene.tank_size,
                                                      s.fluid.particle_mass, gravity(s), s.spacing)
    e = s.densities / s.fluid.rest_density - 1.0
    why = {} if math.isfinite(mean) else {
        "why": f"no particle between 2 spacings above the floor and below the surface "
               f"(layer {float(s.positions[:, 2].max()):.3f} m, spacing {s.spacing:.4f} m): too coarse to measure"}
    return {**why, "error": mean, "profile_max_bin_error": worst, "profile_mean_error": mean,
            "bottom_pressure_pa": bottom, "max_abs_density_error": float(np.abs(e).max()),
            "max_compression": float(e.max()), "mean_abs_density_error": float(np.abs(e).mean()),
            "depth_error": metrics.depth_error(s.positions, s.scene.tank_size, s.fluid.particle_mass,
                                               s.fluid.rest_density),
            "residual_kinetic_energy_j": s.kinetic_energy(), "particles": s.n,
            "cost_s_per_sim_s": wall / settle, "steps": s.steps}


def dam_break(setting, quick, scene_name, out_dir, budget_s):
    s = Solver(setting.scene(scene_name))
    g = gravity(s)
    xs = s.positions[:, 0]
    a = float(xs.max() - xs.min() + s.spacing)      # column width as filled
    H = float(s.positions[:, 2].max() - s.positions[:, 2].min() + s.spacing)
    duration = (0.35 if quick else 0.8) * (1.0 if s.dim == 2 else 1.2)
    t, front = [0.0], [metrics.surge_front(s.positions, s.neighbour_counts + 1)]
    far_wall = s.scene.tank_size[0] - s.spacing

    def sample(solver):
        t.append(solver.time)
        front.append(metrics.surge_front(solver.positions, solver.neighbour_counts + 1))
    wall = 0.0
    while s.time < duration - 1e-9 and front[-1] < far_wall:
        wall += run_for(s, min(duration, s.time + 0.01), 0.01, sample, budget_s - wall)
        if wall > budget_s:
            raise OverBudget(f"stopped after {wall:.0f} s wall at t = {s.time:.3f} s (Δt {s.last_dt:.2e} s)")
    T, Z = metrics.dimensionless_front(t, front, a, g)
    T_exp, Z_exp = martin_moyce()
    # the same window for every run of the case: up to the planned duration, while the
    # experiment's front is short of the far wall (a run that hit the wall stays there)
    T_end, Z_wall = metrics.dimensionless_front(duration, far_wall, a, g)
    rms, points = metrics.front_error(T, Z, T_exp, Z_exp, T_end=float(T_end), Z_wall=float(Z_wall))
    # the front's speed over the window, cut short where the run ended (its front at the far wall)
    window = (metrics.FRONT_SPEED_WINDOW[0], min(metrics.FRONT_SPEED_WINDOW[1], float(T[-1])))
    name = f"{scene_name}_{slug(setting.label)}_front.json"
    (out_dir / name).write_text(json.dumps({"t": t, "front": front, "a": a, "H": H, "g": g,
                                            "scene": scene_name, "setting": setting.label}))
    return {"error": rms, "front_rms_Z": rms, "points_compared": points, "a_m": a, "H_m": H,
            "front_speed_window": list(window), "front_speed": metrics.front_speed(T, Z, *window),
            "experiment_front_speed": metrics.front_speed(T_exp, Z_exp, *window),
            "particles": s.n, "cost_s_per_sim_s": wall / max(s.time, 1e-9), "front_file": name,
            "T": list(T), "Z": list(Z), "steps": s.steps}


SLOSH_SETTLE = (6, 0.25)   # damped relaxation to rest: 6 times, run 0.25 s and stop every particle
SLOSH_PUSH = (0.5, 0.3)    # m/s² for s: small, so that the wave stays near linear (amplitude ≈ 1 cm)
# least share of the centre of mass's motion the fitted swing must explain for its period to
# count (measured: the water's rows 0.99–1.00, the continuity rows 0.98–0.99, model.md's
# density at k = 300, which boils, 0.09–0.25)
SLOSH_EXPLAINED = 0.9


def sloshing(setting, quick, budget_s):
    """Settle the layer at rest, push it sideways briefly, then time the free oscillation of
    the centre of mass, whose slowest component is the first standing-wave mode: the period,
    the decay rate and the first amplitude of the decaying sinusoid that fits it best
    (``metrics.damped_oscillation``)."""
    s = Solver(setting.scene(CASE_SCENES["sloshing_2d"]))
    times, interval = SLOSH_SETTLE
    wall = 0.0
    for _ in range(times):
        wall += run_for(s, s.time + interval, interval, lambda _: None, budget_s - wall)
        s.set_state(velocities=np.zeros_like(s.velocities))
    s.set_body_acceleration((SLOSH_PUSH[0], 0.0, 0.0))
    wall += run_for(s, s.time + SLOSH_PUSH[1], SLOSH_PUSH[1], lambda _: None, budget_s - wall)
    s.set_body_acceleration((0.0, 0.0, 0.0))
    start, duration = s.time, 4.0 if quick else 8.0
    t, com = [], []
    wall += run_for(s, start + duration, 0.01,
                    lambda sol: (t.append(sol.time), com.append(sol.positions[:, 0].mean())), budget_s - wall)
    depth = float(s.n * s.fluid.particle_mass / (s.fluid.rest_density * s.scene.tank_size[0]))
    expected = metrics.standing_wave_period(s.scene.tank_size[0], depth, gravity(s))
    swing = metrics.damped_oscillation(t, com, 0.5 * expected, 2.0 * expected)
    error = abs(swing.period - expected) / expected
    why = {}
    if swing.explained < SLOSH_EXPLAINED:  # a period fitted to scatter is no measurement
        error = math.nan
        why = {"why": f"no clean swing: the fitted one explains {100 * swing.explained:.0f} % of the centre of "
                      f"mass's motion about its line (T {swing.period:.3f} s, {1000 * swing.amplitude:.1f} mm)"}
    return {**why, "error": error, "period_s": swing.period, "theory_period_s": expected,
            "decay_rate_per_s": swing.decay_rate, "com_amplitude_m": swing.amplitude,
            "swing_explained": swing.explained,
            "depth_m": depth, "particles": s.n, "cost_s_per_sim_s": wall / s.time, "steps": s.steps,
            "t": t, "com_x": com}


def slug(text):
    """An ASCII file-name part of a label (ρ, λ and other non-ASCII become _)."""
    return "".join(c if c.isascii() and c.isalnum() else "_" for c in text).strip("_").lower()




def pass_costs(quick):
    """Per scene: milliseconds per step of each pass."""
    out = {}
    for name in ("dam_break_3d", "dam_break_2d", "hydrostatic_3d", "drop_3d"):
        s = Solver(load_scene(name))
        s.advance(0.05)
        for k in s.pass_seconds:
            s.pass_seconds[k] = 0.0
        steps0 = s.steps
        s.advance(0.05 if quick else 0.2)
        steps = max(s.steps - steps0, 1)
        out[name] = {"particles": s.n, "dim": s.dim, "uses_viscosity": s.uses_viscosity,
                     "uses_surface_tension": s.uses_surface_tension,
                     "pass_ms_per_step": {k: 1e3 * v / steps for k, v in s.pass_seconds.items()}}
    return out
