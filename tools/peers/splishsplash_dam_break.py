"""The sph_ros water dam break (dam_break_3d_water) in SPlisHSPlasH 2.19, timed.

Runs in a venv of its own with pysplishsplash (``make bench-peers`` sets it up; it is not
one of sph_ros's requirements) and prints one JSON line:

    python splishsplash_dam_break.py METHOD WARMUP_S STEPS   # METHOD: wcsph | dfsph

The same box (1.2 × 0.5 × 0.7 m; SPlisHSPlasH's y is sph_ros's z), the same column (a = 0.4 m,
H = 0.5 m, the full 0.5 m depth), the same particle spacing 2r = 0.02716 m and support 4r =
0.0543 m (SPlisHSPlasH's cubic spline: the neighbour count matches sph_ros's cubic spline),
ρ₀ = 1000 kg/m³, standard viscosity 0.01, the walls as a volume map (Bender et al. 2019),
the CFL step capped at 5 ms. What differs: SPlisHSPlasH samples the block from its walls
inward (4046 particles against sph_ros's 4536), its CFL is 0.4 · 2r / v_max with
cflFactor 1, its WCSPH is its CompressibleSPH_WCSPH example's p = k ((ρ/ρ₀)^γ − 1) with
k = 25 000 Pa, γ = 1 and Δt from the same velocity CFL (with k = 50 000 and γ = 7 it sprayed
apart within 0.02 s: 6 neighbours a particle, Δt at its 10⁻⁴ s floor), and its DFSPH
stops at a mean density error of 0.05 % and a mean divergence error of 0.1 % after at
least 2 iterations (sph_ros's defaults too).
"""
import json
import os
import sys
import tempfile
import time

import pysplishsplash as sph

METHODS = {"wcsph": 0, "dfsph": 4}   # SPlisHSPlasH's simulationMethod enumeration
RADIUS = 0.02716 / 2                # m, half sph_ros's particle spacing (m/ρ₀)^⅓ for m = 0.02 kg


def scene(method, stop_at):
    here = os.path.dirname(sys.executable)
    return {"Configuration": {"particleRadius": RADIUS, "simulationMethod": METHODS[method],
                              "gravitation": [0, -9.82, 0], "cflMethod": 1, "cflFactor": 1,
                              "cflMaxTimeStepSize": 0.005, "boundaryHandlingMethod": 2, "stopAt": stop_at,
                              "DFSPH": {"minIterations": 2, "maxIterations": 100, "maxError": 0.05,
                                        "maxIterationsV": 100, "maxErrorV": 0.1, "enableDivergenceSolver": True},
                              "WCSPH": {"stiffness": 25000, "exponent": 1}},
            "Materials": [{"id": "Fluid", "density0": 1000, "viscosityMethod": 1,
                           "Standard viscosity": {"viscosity": 0.01}}],
            "RigidBodies": [{"geometryFile": os.path.join(here, "data/models/UnitBox.obj"),
                             "translation": [0.6, 0.35, 0.25], "scale": [1.2, 0.7, 0.5], "isDynamic": False,
                             "isWall": True, "mapInvert": True, "mapThickness": 0.0, "mapResolution": [40, 30, 20]}],
            "FluidBlocks": [{"denseMode": 0, "start": [0.0, 0.0, 0.0], "end": [0.4, 0.5, 0.5]}]}


def main():
    method, warmup_s, steps = sys.argv[1], float(sys.argv[2]), int(sys.argv[3])
    folder = tempfile.mkdtemp()
    path = os.path.join(folder, "scene.json")
    with open(path, "w") as f:
        json.dump(scene(method, 1e9), f)
    base = sph.Exec.SimulatorBase()
    base.init(["peer", "--no-gui", "--output-dir", folder, path], "sph_ros peer bench")
    timing = {}

    def after_step():
        """SimulatorBase.run()'s per-step callback: time ``steps`` steps after the warm-up
        (stepping the simulator from Python instead crashes in 2.19), then report and exit
        (its teardown segfaults once the run is over)."""
        clock, sim = sph.TimeManager.getCurrent(), sph.Simulation.getCurrent()
        if "t0" not in timing:
            if clock.getTime() >= warmup_s:
                timing.update(t0=time.perf_counter(), sim0=clock.getTime(), steps=0)
            return
        timing["steps"] += 1
        if timing["steps"] < steps:
            return
        wall, sim_s = time.perf_counter() - timing["t0"], clock.getTime() - timing["sim0"]
        n = sim.getFluidModel(0).numActiveParticles()
        pairs = sum(sim.numberOfNeighbors(0, 0, i) for i in range(n))
        print(json.dumps({"solver": f"SPlisHSPlasH 2.19 {method.upper()}", "particles": n, "steps": steps,
                          "wall_s": wall, "sim_s": sim_s, "mean_dt_s": sim_s / steps,
                          "particle_steps_per_s": n * steps / wall, "neighbours_per_particle": pairs / n,
                          "pairs_per_s": pairs * steps / wall, "realtime_factor": sim_s / wall,
                          "threads": int(os.environ.get("OMP_NUM_THREADS", "0")) or os.cpu_count()}), flush=True)
        os._exit(0)

    base.setTimeStepCB(after_step)
    base.run()
    sys.exit("the run ended before the timed steps did")


if __name__ == "__main__":
    main()
