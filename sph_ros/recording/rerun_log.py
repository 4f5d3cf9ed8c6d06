"""Logging the water to Rerun: particles, the tank, time series and events.

Target: a path ending in ``.rrd`` (saved), ``serve`` (a gRPC server plus the web
viewer, on this machine), or a viewer address such as
``rerun+http://127.0.0.1:9876/proxy`` (connect). Two timelines: ``sim_time``
(simulated seconds) and ``ros_time`` (the node clock).

The node's file recordings are cut into segments, each written by a process of its own
(``rrd_segments``).
"""
from __future__ import annotations

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

# Chunks the SDK flushes into an .rrd file: every chunk it writes leaves some bytes in the
# process until the file is closed, so small frequent chunks (Rerun's default tick is 0.2 s,
# a chunk per entity per tick) grow memory steadily: measured 2.6 MB/min with the node's
# series and points, 1 MB/min for 8 scalars at 5 Hz. A 2 s tick for files cut the scalars'
# growth to 0.03–0.05 MB/min (node_bench --soak in the README). Live viewers keep the default.
FILE_FLUSH_TICK_S = 2.0

# the load on the tank (``~/wrench``): force N, torque N·m about the tank-frame origin
WRENCH_SERIES = ("tank_force_x", "tank_force_y", "tank_force_z", "tank_torque_x", "tank_torque_y",
                 "tank_torque_z")
SERIES = ("realtime_factor", "dt_s", "substeps", "max_density_error", "mean_density_error",
          "kinetic_energy_j", "particles", "solver_iterations", "divergence_iterations", "density_solve_error",
          "divergence_error", *WRENCH_SERIES)


def colour_map(values, low=None, high=None):
    """RGB uint8 colours for ``values``: blue (low) to white to red (high)."""
    values = np.asarray(values, float)
    lo = np.nanmin(values) if low is None else low
    hi = np.nanmax(values) if high is None else high
    t = np.clip((values - lo) / (hi - lo if hi > lo else 1.0), 0.0, 1.0)[:, None]
    blue, white, red = np.array([40, 90, 220.0]), np.array([245, 245, 245.0]), np.array([220, 40, 40.0])
    rgb = np.where(t < 0.5, blue + (white - blue) * 2 * t, white + (red - white) * (2 * t - 1))
    return rgb.astype(np.uint8)


def blueprint():
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(name="tank", origin="/tank"),
            rrb.Vertical(
                # one quantity (one scale) per plot; the density errors share theirs
                rrb.TimeSeriesView(name="real-time factor", origin="/metrics/realtime_factor"),
                rrb.TimeSeriesView(name="density error |ρ/ρ₀ − 1|",
                                   contents=["/metrics/max_density_error", "/metrics/mean_density_error"]),
                rrb.TimeSeriesView(name="Δt (s)", origin="/metrics/dt_s"),
                rrb.TimeSeriesView(name="substeps per period", origin="/metrics/substeps"),
                rrb.TimeSeriesView(name="kinetic energy (J)", origin="/metrics/kinetic_energy_j"),
                rrb.TimeSeriesView(name="particles", origin="/metrics/particles"),
                rrb.TimeSeriesView(name="pressure-solve iterations",
                                   contents=["/metrics/solver_iterations", "/metrics/divergence_iterations"]),
                rrb.TimeSeriesView(name="pressure-solve errors",
                                   contents=["/metrics/density_solve_error", "/metrics/divergence_error"]),
                rrb.TimeSeriesView(name="force on the tank (N)",
                                   contents=[f"/metrics/{k}" for k in WRENCH_SERIES[:3]]),
                rrb.TimeSeriesView(name="torque on the tank (N·m)",
                                   contents=[f"/metrics/{k}" for k in WRENCH_SERIES[3:]]),
                rrb.TextLogView(name="commands", origin="/events"),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


class RerunLogger:
    """One Rerun recording stream of a run (not thread-safe: use from one thread): a file
    (a path ending in ``.rrd``; ``RrdSegments`` cuts long runs), ``serve`` or a viewer's
    address (module docstring)."""

    def __init__(self, target, tank_size, particle_radius, colour_field="speed",
                 application_id="sph_ros", recording_id=None):
        to_file = target.endswith(".rrd")
        batching = rr.ChunkBatcherConfig(flush_tick=FILE_FLUSH_TICK_S) if to_file else None
        self.rec = rr.RecordingStream(application_id, recording_id=recording_id, batcher_config=batching)
        self.target = target
        self.url = None
        self.segments = [target] if to_file else []
        self.radius = float(particle_radius)
        self.colour_field = colour_field
        self.tank_size = np.asarray(tank_size, float)
        if target == "serve":
            self.url = self.rec.serve_grpc(default_blueprint=blueprint())
            rr.serve_web_viewer(open_browser=False, connect_to=self.url)
        elif to_file:
            self.rec.save(target, default_blueprint=blueprint())
        else:
            self.rec.connect_grpc(target, default_blueprint=blueprint())
        size = self.tank_size
        self.rec.log("tank/walls", rr.Boxes3D(centers=[size / 2], half_sizes=[size / 2],
                                              colors=[[200, 200, 200]]), static=True)

    def _time(self, sim_time, ros_time_ns):
        self.rec.set_time("sim_time", duration=float(sim_time))
        self.rec.set_time("ros_time", timestamp=np.datetime64(int(ros_time_ns), "ns"))

    def log_particles(self, sim_time, ros_time_ns, positions, field_values=None):
        """Particles as points of their physical radius (model.md 5.13), coloured by a field."""
        self._time(sim_time, ros_time_ns)
        colours = colour_map(field_values) if field_values is not None and len(field_values) else None
        self.rec.log("tank/particles", rr.Points3D(positions, radii=self.radius, colors=colours))

    def log_surface(self, sim_time, ros_time_ns, vertices, triangles):
        """The water surface (``sph_ros.surface``) as a mesh."""
        self._time(sim_time, ros_time_ns)
        self.rec.log("tank/surface", rr.Mesh3D(vertex_positions=np.asarray(vertices, np.float32),
                                               triangle_indices=np.asarray(triangles, np.uint32),
                                               albedo_factor=[40, 115, 215, 200]))

    def log_series(self, sim_time, ros_time_ns, values):
        """Scalars by ``SERIES`` name; ``wrench`` (force, torque: six numbers) as ``WRENCH_SERIES``."""
        self._time(sim_time, ros_time_ns)
        values = {**values, **dict(zip(WRENCH_SERIES, values.get("wrench", ())))}
        for key in SERIES:
            if key in values:
                self.rec.log(f"metrics/{key}", rr.Scalars(float(values[key])))

    def log_event(self, sim_time, ros_time_ns, text, level="INFO"):
        self._time(sim_time, ros_time_ns)
        self.rec.log("events", rr.TextLog(text, level=level))

    def close(self):
        self.rec.flush()
        self.rec.disconnect()
