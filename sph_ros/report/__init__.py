"""Accuracy, cost and stability report of the solvers.

    python -m sph_ros.report --out DIR [--quick]
    python -m sph_ros.report --out DIR --soak SECONDS

Writes DIR/report.md, DIR/report.json, PNG plots and one ``*front*.json`` per dam-break
run. Every figure comes from the run that writes it. ``--quick`` (CI) runs a few
minutes; the full mode sweeps more settings and runs longer (about an hour on 2 cores).
``--soak`` runs only the water dam break (2D, DFSPH) under alternating pushes for that
many simulated seconds (3600: an hour) and writes DIR/soak.json and DIR/soak.md.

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
from pathlib import Path

import numba
import numpy as np

from ..solver import SimulationDiverged, Solver
from .cases import CASE_SCENES, CONSERVATIVE_LABEL, OverBudget, dam_break, hydrostatic, pass_costs, sloshing, sweep
from .render import plots, write_markdown
from .stability import run_stability, soak_case, stability_cases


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


def machine():
    """What a report's figures were measured on, and when."""
    return {"cpu": platform.processor() or platform.machine(), "threads": numba.get_num_threads(),
            "python": platform.python_version(), "numba": numba.__version__, "numpy": np.__version__,
            "date": time.strftime("%Y-%m-%d %H:%M:%S")}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True, help="folder for report.md, report.json and the plots")
    p.add_argument("--quick", action="store_true", help="a few minutes (CI) instead of about an hour")
    p.add_argument("--budget", type=float, default=None,
                   help="wall seconds one accuracy run may take (stability runs 1.5×); default 40 quick, 300 full")
    p.add_argument("--soak", type=float, default=None, metavar="SECONDS",
                   help="only the water soak: SECONDS simulated (wall budget: --budget, default SECONDS)")
    args = p.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.soak is not None:
        return soak(args.soak, args.budget or args.soak, out)
    t0 = time.perf_counter()
    budget_s = args.budget if args.budget else (40.0 if args.quick else 300.0)
    # the water model's fronts and period at finer spacings too: whether what separates them
    # from the experiment and theory is resolution
    settings = {"hydrostatic_3d": sweep(args.quick, stiffness=(50.0, 200.0, 800.0), water_spacings=(0.75, 0.5)),
                "dam_break_2d": sweep(args.quick, water_spacings=(0.5, 0.25)),
                "dam_break_3d": sweep(args.quick, stiffness=(3.0, 30.0, 100.0), water_spacings=(0.8,)),
                "sloshing_2d": sweep(args.quick, stiffness=(3.0, 30.0, 300.0), water_spacings=(0.5,))}
    if args.quick:  # 3D dam break: model.md's k = 30 and the continuity density only
        settings["dam_break_3d"] = [r for r in settings["dam_break_3d"]
                                    if r.label in ("WCSPH k=30 adaptive", f"WCSPH k=30 adaptive {CONSERVATIVE_LABEL}",
                                                   "DFSPH water")]
    warm_up(settings)
    cases = stability_cases(args.quick)
    progress = Progress(sum(len(v) for v in settings.values()) + len(cases) + 1)
    accuracy = {}
    for case, items in settings.items():
        rows = []
        for setting in items:
            progress.step(f"{case}: {setting.label}")
            try:
                if case == "hydrostatic_3d":
                    r = hydrostatic(setting, args.quick, budget_s)
                elif case == "sloshing_2d":
                    r = sloshing(setting, args.quick, budget_s)
                else:
                    r = dam_break(setting, args.quick, CASE_SCENES[case], out, budget_s)
            except (SimulationDiverged, OverBudget) as exc:
                r = {"error": math.nan, "cost_s_per_sim_s": math.nan, "particles": 0, "why": str(exc)[:160]}
            rows.append({"setting": setting.label, "resolution": setting.resolution, **r})
        accuracy[case] = rows
    stability = []
    for case in cases:
        progress.step(f"stability: {case.name}")
        stability.append(run_stability(case, 1.5 * budget_s))
    progress.step("pass costs")
    costs = pass_costs(args.quick)
    report = {"quick": args.quick, "accuracy": accuracy, "stability": stability, "pass_costs": costs,
              "machine": machine(),
              "reference": "Martin & Moyce 1952, Phil. Trans. R. Soc. A 244, 312-324, fig. 3 (n² = 2)"}
    report["plots"] = plots(accuracy, out)
    report["wall_s"] = time.perf_counter() - t0
    (out / "report.json").write_text(json.dumps(report, indent=1, default=float))
    write_markdown(report, out)
    print(f"report written to {out / 'report.md'} in {report['wall_s']:.0f} s")
    return 0


def warm_up(settings):
    """Two steps of each kind of solver the sweep runs (kernel, pressure solver, density,
    walls, dim), before anything is timed: Numba compiles on a first step, so that none of
    the rows' costs includes compilation (after an emptied cache the first DFSPH row read
    29 s of wall time per simulated second, about 100 s of it compiling)."""
    seen = set()
    for case, items in settings.items():
        for setting in items:
            scene = setting.scene(CASE_SCENES[case])
            kind = (scene.kernel, scene.pressure_solver, scene.density, scene.walls, scene.dim)
            if kind not in seen:
                seen.add(kind)
                solver = Solver(scene)
                try:
                    solver.step()
                    solver.step()
                except SimulationDiverged:  # its row says so; the loops are compiled either way
                    pass


def soak(duration, budget_s, out):
    """The water soak row (``stability.soak_case``) into out/soak.json and out/soak.md; 0 if
    it ran stable."""
    row = run_stability(soak_case(duration), budget_s)
    row["machine"] = machine()
    (out / "soak.json").write_text(json.dumps(row, indent=1, default=float))
    (out / "soak.md").write_text(
        f"# Water soak: {row['case']}\n\n"
        f"dam_break_2d_water (DFSPH, {row['particles']} particles), ±3 m/s² along x flipping every 2 s. "
        f"Simulated {row['sim_s']:.0f} s in {row['wall_s']:.0f} s of wall time ({row['machine']['threads']} threads, "
        f"{row['machine']['date']}).\n\n"
        f"stable: {'yes' if row['stable'] else 'NO'}; max ρ/ρ₀ {row['max_density_ratio']:.3f}; escaped "
        f"{row['escaped']}; NaN {row['nan']}; steps redone {row['retries']}; at Δt_min {row['dt_min_hits']}"
        + (f"; why: {row['why']}" if row['why'] else "") + "\n")
    print(f"soak: {row['sim_s']:.0f} s simulated in {row['wall_s']:.0f} s wall, "
          f"{'stable' if row['stable'] else 'NOT stable: ' + row['why']}, max ρ/ρ₀ {row['max_density_ratio']:.3f} "
          f"-> {out / 'soak.md'}")
    return 0 if row["stable"] else 1


if __name__ == "__main__":
    sys.exit(main())
