"""Accuracy, cost and stability report of the solvers.

    python -m sph_ros.report --out DIR [--quick]

Writes DIR/report.md, DIR/report.json, PNG plots and one ``*front*.json`` per dam-break
run. Every figure comes from the run that writes it. ``--quick`` (CI) runs a few
minutes; the full mode sweeps more settings and runs longer (about an hour on 2 cores).

Cases, each against something independent of the solver:
- hydrostatic tank: pressure against the weight of the water above (exact statics),
  compression |ρ/ρ₀ − 1|, residual kinetic energy;
- dam break, 2D and 3D, H = 2a: surge front against Martin & Moyce (1952), data in
  ``sph_ros/data/martin_moyce_1952_n2_2.csv`` with its source;
- sloshing, 2D: period of the first mode against linear wave theory.
"""
from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numba
import numpy as np

from . import metrics
from .scene import load_scene
from .solver import SimulationDiverged, Solver

DATA = Path(__file__).resolve().parent / "data" / "martin_moyce_1952_n2_2.csv"
G = 9.82


def martin_moyce():
    """(T, Z) of Martin & Moyce's n² = 2 column (see the CSV's header for the source)."""
    rows = [line.split(",") for line in DATA.read_text().splitlines()
            if line and not line.startswith("#") and not line.startswith("T,")]
    data = np.array(rows, float)
    return data[:, 0], data[:, 1]


class Progress:
    """A one-line progress bar on stderr."""

    def __init__(self, total):
        self.total, self.done, self.t0 = total, 0, time.perf_counter()

    def step(self, label):
        self.done += 1
        width = 30
        filled = int(width * self.done / max(self.total, 1))
        sys.stderr.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total} "
                         f"{time.perf_counter() - self.t0:6.0f} s  {label[:50]:<50}")
        sys.stderr.flush()
        if self.done >= self.total:
            sys.stderr.write("\n")


@dataclass
class Setting:
    """One point of a sweep: a label and scene overrides."""

    label: str
    overrides: dict
    resolution: float = 1.0   # particle spacing relative to the scene's

    def scene(self, name):
        over = json.loads(json.dumps(self.overrides))
        if self.resolution != 1.0:  # finer or coarser: m ∝ s^dim, h ∝ s (same neighbours)
            base = load_scene(name, over)
            fluid = over.setdefault("fluid", {})
            fluid["particle_mass"] = base.fluid.particle_mass * self.resolution ** base.dim
            fluid["support_radius"] = base.fluid.support_radius * self.resolution
        return load_scene(name, over)


def sweep(quick, with_pcisph=True, stiffness=(3.0, 30.0, 300.0)):
    """The settings swept per case: resolution, stiffness, time-step control, pressure solver."""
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
    if with_pcisph:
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


BUDGET = {"s": 300.0}  # wall seconds one accuracy run may take (set from --quick in main)


def run_for(solver, until, sample_every, sample):
    """Advance to simulated time ``until`` (s), calling ``sample(solver)`` every ``sample_every``
    s; returns wall seconds spent stepping. Raises OverBudget past the run's wall budget."""
    wall = 0.0
    while solver.time < until - 1e-9:
        t0 = time.perf_counter()
        solver.advance(min(sample_every, until - solver.time), deadline=t0 + BUDGET["s"] - wall)
        wall += time.perf_counter() - t0
        sample(solver)
        if wall > BUDGET["s"]:
            raise OverBudget(f"stopped after {wall:.0f} s wall at t = {solver.time:.3f} s "
                             f"(Δt {solver.last_dt:.2e} s, {solver.last_iterations} PCISPH iterations)")
    return wall


# ------------------------------------------------------------------- cases
def hydrostatic(setting, quick):
    s = Solver(setting.scene("hydrostatic_3d"))
    settle = 1.5 if quick else 4.0
    wall = run_for(s, settle, 0.5, lambda _: None)
    worst, mean, bottom = metrics.hydrostatic_profile(s.positions, s.pressures, s.scene.tank_size,
                                                      s.fluid.particle_mass, G, s.spacing)
    e = s.densities / s.fluid.rest_density - 1.0
    why = {} if math.isfinite(mean) else {
        "why": f"no particle between 2 spacings above the floor and below the surface "
               f"(layer {float(s.positions[:, 2].max()):.3f} m, spacing {s.spacing:.4f} m): too coarse to measure"}
    return {**why, "error": mean, "profile_max_bin_error": worst, "profile_mean_error": mean,
            "bottom_pressure_pa": bottom, "max_abs_density_error": float(np.abs(e).max()),
            "max_compression": float(e.max()), "mean_abs_density_error": float(np.abs(e).mean()),
            "residual_kinetic_energy_j": s.kinetic_energy(), "particles": s.n,
            "cost_s_per_sim_s": wall / settle, "steps": s.steps}


def dam_break(setting, quick, scene_name, out_dir):
    s = Solver(setting.scene(scene_name))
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
        wall += run_for(s, min(duration, s.time + 0.01), 0.01, sample)
        if wall > BUDGET["s"]:
            raise OverBudget(f"stopped after {wall:.0f} s wall at t = {s.time:.3f} s (Δt {s.last_dt:.2e} s)")
    T, Z = metrics.dimensionless_front(t, front, a, G)
    T_exp, Z_exp = martin_moyce()
    # the same window for every run of the case: up to the planned duration, while the
    # experiment's front is short of the far wall (a run that hit the wall stays there)
    T_end, Z_wall = metrics.dimensionless_front(duration, far_wall, a, G)
    rms, points = metrics.front_error(T, Z, T_exp, Z_exp, T_end=float(T_end), Z_wall=float(Z_wall))
    name = f"{scene_name}_{slug(setting.label)}_front.json"
    (out_dir / name).write_text(json.dumps({"t": t, "front": front, "a": a, "H": H, "g": G,
                                            "scene": scene_name, "setting": setting.label}))
    return {"error": rms, "front_rms_Z": rms, "points_compared": points, "a_m": a, "H_m": H,
            "particles": s.n, "cost_s_per_sim_s": wall / max(s.time, 1e-9), "front_file": name,
            "T": list(T), "Z": list(Z), "steps": s.steps}


SLOSH_SETTLE = (6, 0.25)   # damped relaxation to rest: 6 times, run 0.25 s and stop every particle
SLOSH_PUSH = (0.5, 0.3)    # m/s² for s: small, so that the wave stays near linear (amplitude ≈ 1 cm)


def sloshing(setting, quick):
    """Settle the layer at rest, push it sideways briefly, then time the free oscillation of
    the centre of mass, whose slowest component is the first standing-wave mode."""
    s = Solver(setting.scene("slosh_2d"))
    times, interval = SLOSH_SETTLE
    wall = 0.0
    for _ in range(times):
        wall += run_for(s, s.time + interval, interval, lambda _: None)
        s.velocities[:] = 0.0
    s.set_body_acceleration((SLOSH_PUSH[0], 0.0, 0.0))
    wall += run_for(s, s.time + SLOSH_PUSH[1], SLOSH_PUSH[1], lambda _: None)
    s.set_body_acceleration((0.0, 0.0, 0.0))
    start, duration = s.time, 4.0 if quick else 8.0
    t, com = [], []
    wall += run_for(s, start + duration, 0.01, lambda sol: (t.append(sol.time), com.append(sol.positions[:, 0].mean())))
    depth = float(s.n * s.fluid.particle_mass / (s.fluid.rest_density * s.scene.tank_size[0]))
    expected = metrics.standing_wave_period(s.scene.tank_size[0], depth, G)
    period = metrics.oscillation_period(t, com)
    return {"error": abs(period - expected) / expected, "period_s": period, "theory_period_s": expected,
            "depth_m": depth, "particles": s.n, "cost_s_per_sim_s": wall / s.time, "steps": s.steps,
            "t": t, "com_x": com}


def slug(text):
    """An ASCII file-name part of a label (ρ, λ and other non-ASCII become _)."""
    return "".join(c if c.isascii() and c.isalnum() else "_" for c in text).strip("_").lower()


# --------------------------------------------------------------- stability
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
        s._position[1] = s._position[0] + np.array([1e-6, 0, 0]) * s.fluid.support_radius
        s._evaluate(0.0)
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
        for _ in range(drops // 20):
            x = rng.uniform(0.1, s.scene.tank_size[0] - 0.1)
            s.add_droplet((x, 0.0, s.scene.tank_size[2] - 0.1), 0.02)
    cases.append(StabilityCase(f"{drops} droplets", "dam_break_2d", {"max_particles": 20000},
                               0.4 if quick else 2.0, True, forced=True, during=droplets))
    long_run = 10.0 if quick else 600.0

    def sloshing_forcing(s):
        phase = int(s.time / 2.0) % 2
        s.set_body_acceleration(((3.0 if phase else -3.0), 0.0, 0.0))
    cases.append(StabilityCase(f"{long_run:g} s with alternating pushes", "dam_break_2d", {}, long_run, True,
                               forced=True, during=sloshing_forcing))
    # not promised: an evolved density is never re-initialised and drifts over minutes
    # (measured at k = 30: stable over 10 s, ρ/ρ₀ = 470 after 600 s; at k = 3 it fails within 10 s)
    cases.append(StabilityCase(f"{long_run:g} s with alternating pushes, k=30, {CONSERVATIVE_LABEL}", "dam_break_2d",
                               {**CONSERVATIVE, "fluid": {"stiffness": 30.0}}, long_run, False, forced=True,
                               during=sloshing_forcing))
    return cases


def total_energy(solver):
    """Kinetic + potential + the equation of state's elastic energy, J (PCISPH has no
    equation of state: its pressure is a constraint force)."""
    fl = solver.fluid
    e = metrics.mechanical_energy(solver.positions, solver.velocities, fl.particle_mass, G)
    if solver.pressure_solver == "wcsph":
        e += metrics.internal_energy(solver.densities, fl.rest_density, fl.stiffness, fl.particle_mass,
                                     solver.scene.negative_pressure)
    return e


DENSITY_RATIO_LIMIT = 10.0   # max ρ/ρ₀ beyond which a state is not water any more
ENERGY_GAIN_LIMIT = 0.10     # (E_max − E₀)/|E₀| an unforced run may show (start-up transients)


def run_stability(case):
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
            s.advance(min(0.05, case.duration - s.time), deadline=t0 + 1.5 * BUDGET["s"])
            if time.perf_counter() - t0 > 1.5 * BUDGET["s"]:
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


# ------------------------------------------------------------- pass costs
def pass_costs(quick):
    """Per scene: milliseconds per step of each pass, and the force pass with terms switched off."""
    from .bench import force_pass_costs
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
                     "pass_ms_per_step": {k: 1e3 * v / steps for k, v in s.pass_seconds.items()},
                     "force_pass_ms": {k: 1e3 * v for k, v in force_pass_costs(s, 5 if quick else 15).items()}}
    return out


# ----------------------------------------------------------------- output
def plots(results, out):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    files = []
    T_exp, Z_exp = martin_moyce()
    for case in ("dam_break_2d", "dam_break_3d"):
        fig, ax = plt.subplots(figsize=(6, 4))
        ax.plot(T_exp, Z_exp, "ko", label="Martin & Moyce 1952 (n² = 2)")
        for i, r in enumerate(results[case]):
            if "T" in r:  # the colour cycle has 10 colours: a new line style after each 10
                ax.plot(r["T"], r["Z"], ("-", "--", ":")[i // 10 % 3], label=r["setting"])
        ax.set_xlabel("T = t √(2g/a)")
        ax.set_ylabel("Z = front / a")
        ax.set_title(f"surge front, {case}")
        ax.legend(fontsize=7)
        files.append(_save(fig, out / f"{case}_front.png"))
    for case, rows in results.items():
        ok = [r for r in rows if math.isfinite(r.get("error", math.nan))]
        if not ok:
            continue
        fig, ax = plt.subplots(figsize=(6, 4))
        cost = [r["cost_s_per_sim_s"] for r in ok]
        err = [r["error"] for r in ok]
        ax.scatter(cost, err)
        for r in ok:
            ax.annotate(r["setting"], (r["cost_s_per_sim_s"], r["error"]), fontsize=6)
        front = metrics.pareto_front(cost, err)
        ax.plot([cost[i] for i in front], [err[i] for i in front], "r-", label="Pareto front")
        ax.set_xscale("log")
        ax.set_xlabel("wall-clock s per simulated s")
        ax.set_ylabel(ERROR_LABEL[case])
        ax.set_title(f"error against run time: {case}")
        ax.legend(fontsize=7)
        files.append(_save(fig, out / f"{case}_pareto.png"))
    slosh = [r for r in results["sloshing_2d"] if "t" in r]
    if slosh:
        fig, ax = plt.subplots(figsize=(6, 3))
        for r in slosh:
            ax.plot(r["t"], r["com_x"], label=f"{r['setting']}: T = {r['period_s']:.3f} s")
        ax.set_title(f"sloshing: centre of mass (theory T = {slosh[0]['theory_period_s']:.3f} s)")
        ax.set_xlabel("t (s)")
        ax.set_ylabel("x̄ (m)")
        ax.legend(fontsize=7)
        files.append(_save(fig, out / "sloshing_2d.png"))
    return files


def _save(fig, path):
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    import matplotlib.pyplot as plt
    plt.close(fig)
    return path.name


ERROR_LABEL = {"hydrostatic_3d": "mean |p − ρ₀ g d| / p_bottom",
               "dam_break_2d": "RMS of Z − Z_experiment", "dam_break_3d": "RMS of Z − Z_experiment",
               "sloshing_2d": "|T − T_theory| / T_theory"}


def recommend(rows):
    """(fastest setting within 1.5× of the best error, most accurate setting)."""
    ok = [r for r in rows if math.isfinite(r.get("error", math.nan))]
    if not ok:
        return None, None
    best = min(ok, key=lambda r: r["error"])
    good = [r for r in ok if r["error"] <= 1.5 * best["error"]]
    return min(good, key=lambda r: r["cost_s_per_sim_s"]), best


def write_markdown(report, out):
    lines = [f"# sph_ros accuracy, cost and stability report ({'quick' if report['quick'] else 'full'})", "",
             f"Machine: {report['machine']['cpu']}, {report['machine']['threads']} Numba threads; "
             f"Python {report['machine']['python']}, numba {report['machine']['numba']}, "
             f"numpy {report['machine']['numpy']}. Written {report['machine']['date']} in "
             f"{report['wall_s']:.0f} s. Every number below comes from this run.", ""]
    for case, rows in report["accuracy"].items():
        lines += [f"## {case}", "", f"Error: {ERROR_LABEL[case]}. Cost: wall-clock seconds per simulated second.", "",
                  "| setting | particles | error | cost (s/s) | notes |", "|---|---|---|---|---|"]
        front = metrics.pareto_front([r["cost_s_per_sim_s"] for r in rows],
                                     [r["error"] if math.isfinite(r["error"]) else math.inf for r in rows])
        for i, r in enumerate(rows):
            notes = {"hydrostatic_3d": lambda r: f"max |ρ/ρ₀−1| {r['max_abs_density_error']:.3f}, max compression "
                                                 f"{r['max_compression']:.4f}, KE {r['residual_kinetic_energy_j']:.2e} J",
                     "dam_break_2d": lambda r: f"a = {r['a_m']:.3f} m, H = {r['H_m']:.3f} m, {r['points_compared']} points",
                     "dam_break_3d": lambda r: f"a = {r['a_m']:.3f} m, H = {r['H_m']:.3f} m, {r['points_compared']} points",
                     "sloshing_2d": lambda r: f"T = {r['period_s']:.4f} s vs {r['theory_period_s']:.4f} s"}[case]
            mark = " **(Pareto)**" if i in front else ""
            lines.append(f"| {r['setting']}{mark} | {r['particles']} | {r['error']:.4g} | "
                         f"{r['cost_s_per_sim_s']:.3g} | {notes(r) if 'error' in r and math.isfinite(r['error']) else r.get('why', '')} |")
        fast, best = recommend(rows)
        if fast:
            lines += ["", f"Interactive use: **{fast['setting']}** (error {fast['error']:.3g} at "
                          f"{fast['cost_s_per_sim_s']:.3g} s/s). Accurate: **{best['setting']}** "
                          f"(error {best['error']:.3g} at {best['cost_s_per_sim_s']:.3g} s/s).", ""]
    lines += ["## Stability matrix", "",
              "| case | must be stable | stable | max ρ/ρ₀ | escaped | NaN | energy gain (unforced) | at lid | why |",
              "|---|---|---|---|---|---|---|---|---|"]
    for r in report["stability"]:
        gain = "—" if r["energy_gain"] is None else f"{r['energy_gain']:+.3f}"
        lines.append(f"| {r['case']} | {'yes' if r['must_be_stable'] else 'no'} | "
                     f"{'yes' if r['stable'] else '**NO**'} | {r['max_density_ratio']:.2f} | {r['escaped']} | "
                     f"{r['nan']} | {gain} | {r['stuck_at_lid']} | {r['why']} |")
    failing = [r for r in report["stability"] if not r["stable"]]
    lines += ["", ("Failing combinations: " + "; ".join(f"{r['case']} ({r['why'] or 'unstable'})" for r in failing))
              if failing else "Every combination ran stable.", "",
              "Energy gain is (E_max − E₀)/|E₀| over the run of kinetic + potential + elastic energy "
              "(Σ m k (ln(ρ/ρ₀) + ρ₀/ρ − 1), the work stored by p = k(ρ − ρ₀)); viscosity and inelastic "
              "walls only remove energy, so a gain in an unforced case is energy the scheme made.", "",
              "Why stiff WCSPH gains energy: model.md sums density with Poly6 (4.17) but takes the "
              "pressure force from Spiky's gradient (4.19), so the force is not the gradient of the "
              "elastic energy: it does net work around closed particle paths, in proportion to k, and a "
              "smaller Δt does not change that (the λ = 0.1 rows). Evolving density by the continuity "
              "equation with the force's own gradient, dρ/dt = Σ m (v_i − v_j)·∇W_spiky (scene "
              f"`density: continuity`, rows '{CONSERVATIVE_LABEL}'), makes the pressure's work equal the "
              "change of elastic energy (`test_solver.py::test_pressure_force_conserves_energy_with_"
              "continuity_density`). Negative pressure adds a second source: a free surface's kernel sum "
              "falls short of ρ₀, so at rest it holds elastic energy ∝ k that the tension releases as "
              "motion (`negative_pressure: false` clamps p ≥ 0).", "",
              "PCISPH sums density with Poly6 and pushes with Spiky's gradient, the same pair: it holds "
              "the density target, but over longer runs it gains energy too (PCISPH dam break row) and "
              "the sloshing layer, settling from rest, blows up from the floor; a smaller Δt does not "
              "help. Use it for short transients only.", "",
              "## Cost of each pass, per scene", "",
              "| scene | particles | viscosity | surface tension | sort | density | forces | integrate | "
              "force pass: all / no σ / no μ / pressure only (ms) |", "|---|---|---|---|---|---|---|---|---|"]
    for name, c in report["pass_costs"].items():
        p, f = c["pass_ms_per_step"], c["force_pass_ms"]
        lines.append(f"| {name} ({c['dim']}D) | {c['particles']} | {c['uses_viscosity']} | {c['uses_surface_tension']} | "
                     f"{p['sort']:.2f} | {p['density']:.2f} | {p['forces']:.2f} | {p['integrate']:.2f} | "
                     f"{f['all_terms']:.2f} / {f['no_surface_tension']:.2f} / {f['no_viscosity']:.2f} / "
                     f"{f['pressure_only']:.2f} |")
    lines += ["", "A scene with a term disabled runs the force pass in the column without it: the pass skips "
                  "the term's arithmetic entirely (hydrostatic_3d disables surface tension).", "",
              "Plots: " + ", ".join(f"![{p}]({p})" for p in report["plots"]), ""]
    (out / "report.md").write_text("\n".join(lines))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True, help="folder for report.md, report.json and the plots")
    p.add_argument("--quick", action="store_true", help="a few minutes (CI) instead of about an hour")
    args = p.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    BUDGET["s"] = 40.0 if args.quick else 300.0
    settings = {"hydrostatic_3d": sweep(args.quick, stiffness=(50.0, 200.0, 800.0)),
                "dam_break_2d": sweep(args.quick), "dam_break_3d": sweep(args.quick, stiffness=(3.0, 30.0, 100.0)),
                "sloshing_2d": sweep(args.quick, stiffness=(3.0, 30.0, 300.0))}
    if args.quick:  # 3D dam break: model.md's k = 30 and the continuity density only
        settings["dam_break_3d"] = [r for r in settings["dam_break_3d"]
                                    if r.label in ("WCSPH k=30 adaptive", f"WCSPH k=30 adaptive {CONSERVATIVE_LABEL}")]
    cases = stability_cases(args.quick)
    progress = Progress(sum(len(v) for v in settings.values()) + len(cases) + 1)
    accuracy = {}
    for case, items in settings.items():
        rows = []
        for setting in items:
            progress.step(f"{case}: {setting.label}")
            try:
                if case == "hydrostatic_3d":
                    r = hydrostatic(setting, args.quick)
                elif case == "sloshing_2d":
                    r = sloshing(setting, args.quick)
                else:
                    r = dam_break(setting, args.quick, "dam_break_mm_2d" if case == "dam_break_2d" else "dam_break_mm_3d", out)
            except (SimulationDiverged, OverBudget) as exc:
                r = {"error": math.nan, "cost_s_per_sim_s": math.nan, "particles": 0, "why": str(exc)[:160]}
            rows.append({"setting": setting.label, "resolution": setting.resolution, **r})
        accuracy[case] = rows
    stability = []
    for case in cases:
        progress.step(f"stability: {case.name}")
        stability.append(run_stability(case))
    progress.step("pass costs")
    costs = pass_costs(args.quick)
    report = {"quick": args.quick, "accuracy": accuracy, "stability": stability, "pass_costs": costs,
              "machine": {"cpu": platform.processor() or platform.machine(), "threads": numba.get_num_threads(),
                          "python": platform.python_version(), "numba": numba.__version__,
                          "numpy": np.__version__, "date": time.strftime("%Y-%m-%d %H:%M:%S")},
              "reference": "Martin & Moyce 1952, Phil. Trans. R. Soc. A 244, 312-324, fig. 3 (n² = 2)"}
    report["plots"] = plots(accuracy, out)
    report["wall_s"] = time.perf_counter() - t0
    (out / "report.json").write_text(json.dumps(report, indent=1, default=float))
    write_markdown(report, out)
    print(f"report written to {out / 'report.md'} in {report['wall_s']:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
