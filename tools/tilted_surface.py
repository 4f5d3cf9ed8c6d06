"""The README's worked example without ROS: water at rest (hydrostatic_3d_water, DFSPH) in a
tank whose IMU reads the 10° tilt f = g (sin 10°, 0, cos 10°). Prints the load on the tank
(mean over the last second) beside −M f and the weight's torque, and renders the water
surface (splashsurf) to a PNG.

    python tools/tilted_surface.py --out docs/tilted_surface.png
"""
from __future__ import annotations

import argparse
import json
import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

from sph_ros.scene import load_scene  # noqa: E402
from sph_ros.solver import Solver  # noqa: E402
from sph_ros.solver.solver import wall_wrench  # noqa: E402
from sph_ros.surface import enclosed_volume, open_edges, reconstruct  # noqa: E402

PERIOD = 1.0 / 60.0


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scene", default="hydrostatic_3d_water")
    p.add_argument("--tilt-deg", type=float, default=10.0)
    p.add_argument("--seconds", type=float, default=4.0)
    p.add_argument("--out", default="tilted_surface.png")
    args = p.parse_args(argv)
    s = Solver(load_scene(args.scene))
    g = -s.fluid.gravity[2]
    tilt = math.radians(args.tilt_deg)
    f = (g * math.sin(tilt), 0.0, g * math.cos(tilt))
    s.set_frame_motion(f)
    s.advance(args.seconds - 1.0)
    before = (s.time, s.momenta(), s.external_impulse.copy())
    centres = []
    for _ in range(round(1.0 / PERIOD)):
        s.advance(PERIOD)
        centres.append(s.positions.mean(0))
    load = wall_wrench(before, (s.time, s.momenta(), s.external_impulse.copy()))
    mass = s.n * s.fluid.particle_mass
    radius = s.scene.fluid.particle_radius(s.dim)
    vertices, triangles = reconstruct(s.positions, radius, s.fluid.rest_density, s.scene.tank_size)
    water = mass / s.fluid.rest_density
    print(json.dumps({
        "scene": args.scene, "particles": s.n, "imu_specific_force": f, "mass_kg": mass,
        "force_on_tank_n": load[:3].round(2).tolist(), "minus_m_f_n": (-mass * np.array(f)).round(2).tolist(),
        "torque_on_tank_nm": load[3:].round(2).tolist(),
        "weight_torque_nm": np.cross(np.mean(centres, 0), -mass * np.array(f)).round(2).tolist(),
        "surface_triangles": len(triangles), "surface_open_edges": open_edges(triangles),
        "surface_volume_over_water": enclosed_volume(vertices, triangles) / water}, indent=1))

    fig = plt.figure(figsize=(7, 5))
    ax = fig.add_subplot(projection="3d")
    ax.add_collection3d(Poly3DCollection(vertices[triangles], facecolor=(0.2, 0.5, 0.85, 0.85),
                                         edgecolor=(0.1, 0.25, 0.5, 0.15), linewidth=0.2))
    size = np.array(s.scene.tank_size)
    for x in (0, size[0]):  # the tank's vertical edges
        for y in (0, size[1]):
            ax.plot([x, x], [y, y], [0, size[2]], color="0.5", linewidth=0.8)
    ax.set(xlim=(0, size[0]), ylim=(0, size[1]), zlim=(0, size[2]), xlabel="x (m)", ylabel="y (m)",
           zlabel="z (m)", title=f"{args.scene}: IMU tilted {args.tilt_deg:g}° (f = g(sin, 0, cos)), "
                                 f"t = {s.time:.1f} s")
    ax.set_box_aspect(size)
    ax.view_init(elev=18, azim=-70)
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
