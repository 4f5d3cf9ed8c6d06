"""Run a scene headless for a while and print what happened (no ROS needed).

    simulate --scene dam_break_3d --seconds 3
    simulate --pressure-solver pcisph --seconds 3    # the default scene under its other solver
"""
from __future__ import annotations

import argparse
import sys
import time

from .scene import DEFAULT_SCENE, SceneError, available_scenes, load_solver


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scene", default=DEFAULT_SCENE, help=f"name ({', '.join(available_scenes())}) or YAML path")
    p.add_argument("--seconds", type=float, default=3.0, help="simulated seconds")
    p.add_argument("--report-every", type=float, default=0.5, help="simulated seconds between lines")
    p.add_argument("--pressure-solver", help="in place of the scene's (one its kernel runs: "
                                             "wcsph or pcisph on mueller2003, dfsph or pcisph on cubic_spline)")
    args = p.parse_args(argv)
    t0 = time.perf_counter()
    try:
        solver = load_solver(args.scene, {"pressure_solver": args.pressure_solver} if args.pressure_solver else None)
    except SceneError as exc:
        p.error(str(exc))  # the key and the file at fault, exit status 2
    print(f"scene {solver.scene.name} ({solver.dim}D, {solver.pressure_solver} on {solver.scene.kernel}): "
          f"{solver.n} particles, tank {solver.scene.tank_size} m, "
          f"ready in {time.perf_counter() - t0:.1f} s (first run compiles; later runs use the Numba cache)")
    wall0 = time.perf_counter()
    while solver.time < args.seconds - 1e-9:
        w = time.perf_counter()
        steps = solver.advance(min(args.report_every, args.seconds - solver.time))
        w = time.perf_counter() - w
        worst, mean = solver.density_error()
        print(f"t = {solver.time:5.2f} s  steps {steps:4d}  Δt {solver.last_dt * 1e3:6.3f} ms  "
              f"max|ρ/ρ₀−1| {worst:6.3f}  mean {mean:6.3f}  KE {solver.kinetic_energy():8.3f} J  "
              f"real-time factor {args.report_every / w if w > 0 else float('inf'):5.2f}")
    wall = time.perf_counter() - wall0
    print(f"done: {solver.time:.2f} simulated s in {wall:.1f} s wall, {solver.steps} steps, "
          f"{solver.n * solver.steps / wall / 1e6:.2f} M particle-steps/s, retries {solver.retries}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
