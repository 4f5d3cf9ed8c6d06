"""The ``tank`` node: steps the solver at a fixed rate and publishes the water.

Thin by design: timing, messages, parameters and validation live here; the
physics is ``sph_ros.solver``. Topics (relative to the node, so ``/tank/...``):

- ``~/particles`` sensor_msgs/PointCloud2 (x, y, z and the selected fields)
- ``~/tank_marker`` visualization_msgs/Marker, transient local
- ``/diagnostics`` diagnostic_msgs/DiagnosticArray, about once a second
- ``~/push`` geometry_msgs/Twist: linear = body acceleration (m/s²), angular.z =
  swirl (rad/s²); holds for ``command_timeout`` like cmd_vel
- ``~/vortex`` geometry_msgs/Point (x, y in the tank frame): stir from above
- ``~/droplet`` geometry_msgs/Point: add a droplet there
- services ``~/reset`` (std_srvs/Trigger) and ``~/pause`` (std_srvs/SetBool)
"""
from __future__ import annotations

import math
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Point, Twist
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterEvent, ParameterType, SetParametersResult)
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)
from rclpy.serialization import serialize_message
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Header
from std_srvs.srv import SetBool, Trigger
from visualization_msgs.msg import Marker

from ..realtime import RealtimeLoop
from ..scene import PRESSURE_SOLVERS, load_scene
from ..solver import FLUID_PARAMETERS, ParticleCapacityError, Solver
from ..recording.bag import Qos
from . import messages
from .recorder import Recorder

LIVE_FLUID = [name for name, spec in FLUID_PARAMETERS.items() if spec.live]
WARN_PERIOD_S = 2.0
# string parameters and the values they accept
CHOICES = {"qos": ("reliable", "best_effort"), "pressure_solver": PRESSURE_SOLVERS,
           "mcap_compression": ("zstd", "lz4", "none"), "rerun_colour_field": ("speed", "density", "pressure")}  # rate limit of the warnings about refused commands


def _float_descriptor(description, low, high, read_only=False):
    return ParameterDescriptor(type=ParameterType.PARAMETER_DOUBLE, description=description,
                               read_only=read_only,
                               floating_point_range=[FloatingPointRange(from_value=low, to_value=high)])


class TankNode(Node):
    """Water in a tank on the ROS graph.

    The solver runs in a ``RealtimeLoop`` thread; this node's callbacks only
    validate, hand work to that thread, and publish its latest snapshot at
    ``rate_hz`` whether or not the solver keeps up."""

    def __init__(self, **kwargs):
        super().__init__("tank", **kwargs)
        scene_name = self.declare_parameter(
            "scene", "dam_break_3d", ParameterDescriptor(
                type=ParameterType.PARAMETER_STRING, read_only=True,
                description="scene name (config/scenes) or path to a scene YAML")).value
        max_particles = self.declare_parameter(
            "max_particles", 0, ParameterDescriptor(
                type=ParameterType.PARAMETER_INTEGER, read_only=True,
                description="hard cap on particles (droplets beyond it are refused); 0 = the scene's",
                integer_range=[IntegerRange(from_value=0, to_value=10_000_000)])).value
        t0 = time.perf_counter()
        scene = load_scene(scene_name, {"max_particles": max_particles} if max_particles else None)
        self.solver = Solver(scene)
        self.solver.step()  # compiles, or loads the Numba cache
        self.solver.reset()
        self.get_logger().info(
            f"scene {scene.name}: {self.solver.n} particles, tank {scene.tank_size} m; "
            f"solver ready in {time.perf_counter() - t0:.1f} s")

        self._last_warn = {}
        self._push_until = self._vortex_until = math.inf  # inf: nothing to lapse
        self._published_serial, self._stamp = None, None
        self._safeguards_seen = 0
        self._publish_wall, self._publishes, self._clouds_seen = 0.0, 0, 0
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._declare_node_parameters(scene)
        self.loop = RealtimeLoop(self.solver, 1.0 / self.get_parameter("rate_hz").value,
                                 on_diverged=self._on_diverged)
        # apply launch-time fluid overrides (validated when declared) before the first step
        self.loop.submit(lambda s: s.set_parameters(**{n: self.get_parameter(n).value for n in LIVE_FLUID}))

        fid = self.get_parameter("frame_id").value
        self._header = lambda stamp=None: Header(frame_id=fid, stamp=stamp or self.get_clock().now().to_msg())
        reliability = (ReliabilityPolicy.BEST_EFFORT if self.get_parameter("qos").value == "best_effort"
                       else ReliabilityPolicy.RELIABLE)
        self.cloud_pub = self.create_publisher(
            PointCloud2, "~/particles",
            QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=2, reliability=reliability))
        latched = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.marker_pub = self.create_publisher(Marker, "~/tank_marker", latched)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._start_recorders(scene, reliability)
        marker = messages.tank_marker(scene.tank_size, self._header(), scene.dim)
        self.marker_pub.publish(marker)
        self.recorder.message("/tank/tank_marker", serialize_message(marker))

        self.create_subscription(Twist, "~/push", self._on_push, 10)
        self.create_subscription(Point, "~/vortex", self._on_vortex, 10)
        self.create_subscription(Point, "~/droplet", self._on_droplet, 10)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.create_service(SetBool, "~/pause", self._on_pause)

        # publishing follows the wall clock even with use_sim_time: this node makes the
        # world; the stamps follow the node clock
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._timer = self.create_timer(self.loop.period, self._publish, clock=self._steady)
        self.create_timer(1.0, self._publish_diagnostics, clock=self._steady)
        self.loop.start()

    def destroy_node(self):
        self.loop.stop()
        self.recorder.close()
        return super().destroy_node()

    def _start_recorders(self, scene, reliability):
        p = self.get_parameter
        self.recorder = Recorder(self.get_logger(), p("mcap_path").value, p("mcap_compression").value,
                                 p("rerun").value, scene.tank_size, scene.fluid.particle_radius(scene.dim),
                                 p("rerun_colour_field").value)
        cloud_qos = Qos("best_effort" if reliability == ReliabilityPolicy.BEST_EFFORT else "reliable", depth=2)
        for topic, type_name, qos in (
                ("/tank/particles", "sensor_msgs/msg/PointCloud2", cloud_qos),
                ("/tank/tank_marker", "visualization_msgs/msg/Marker", Qos(durability="transient_local", depth=1)),
                ("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", Qos()),
                ("/tank/push", "geometry_msgs/msg/Twist", Qos()),
                ("/tank/vortex", "geometry_msgs/msg/Point", Qos()),
                ("/tank/droplet", "geometry_msgs/msg/Point", Qos()),
                ("/parameter_events", "rcl_interfaces/msg/ParameterEvent", Qos(depth=1000))):
            self.recorder.add_topic(topic, type_name, qos)
        if self.recorder.bag is not None:
            self.create_subscription(ParameterEvent, "/parameter_events", self._on_parameter_event, 100)

    def _on_parameter_event(self, event):
        if event.node == self.get_fully_qualified_name():
            self.recorder.message("/parameter_events", serialize_message(event))
            changed = ", ".join(f"{q.name}" for q in event.changed_parameters)
            if changed:
                self._record_event(f"parameters changed: {changed}")

    def _record_event(self, text):
        self.recorder.event(self.loop.latest.sim_time, self.get_clock().now().nanoseconds, text)

    def _record_command(self, topic, msg, text):
        self.recorder.message(topic, serialize_message(msg))
        self._record_event(text)

    # ------------------------------------------------------------ parameters
    def _declare_node_parameters(self, scene):
        d = self.declare_parameter
        d("rate_hz", 60.0, _float_descriptor("publish and step rate, Hz (one period of simulated "
                                             "time per period of wall time)", 1.0, 1000.0))
        d("frame_id", "tank", ParameterDescriptor(
            type=ParameterType.PARAMETER_STRING, read_only=True,
            description="frame of the cloud and marker: tank frame, metres, z up (REP-103)"))
        d("point_fields", ["speed"], ParameterDescriptor(
            type=ParameterType.PARAMETER_STRING_ARRAY,
            description=f"optional per-particle fields besides x y z, any of "
                        f"{sorted(messages.POINT_FIELDS)}; [''] for none"))
        d("qos", "reliable", ParameterDescriptor(
            type=ParameterType.PARAMETER_STRING, read_only=True,
            description="reliability of ~/particles: reliable (also serves best-effort "
                        "subscribers) or best_effort"))
        d("command_timeout", 0.5, _float_descriptor("seconds a push or vortex command holds", 0.01, 60.0))
        d("vortex_radius", 0.1, _float_descriptor("radius of the stirred area, m", 0.01, 10.0))
        d("vortex_strength", 8.0, _float_descriptor("peak tangential acceleration of a vortex, m/s²",
                                                    0.0, 1000.0))
        d("droplet_radius", 0.04, _float_descriptor("radius of a droplet, m", 0.005, 1.0))
        text = ParameterType.PARAMETER_STRING
        d("pressure_solver", scene.pressure_solver, ParameterDescriptor(
            type=text, description="pressure solver: wcsph (p = k(ρ − ρ₀), model.md) or pcisph "
                                   "(Solenthaler & Pajarola 2009); switchable while running"))
        d("mcap_path", "", ParameterDescriptor(
            type=text, read_only=True, description="the .mcap to record (rosbag2-compatible); empty = off"))
        d("mcap_compression", "zstd", ParameterDescriptor(
            type=text, read_only=True, description="chunk compression of the bag: zstd, lz4 or none"))
        d("mcap_decimation", 1, ParameterDescriptor(
            type=ParameterType.PARAMETER_INTEGER, description="record every k-th particle cloud",
            integer_range=[IntegerRange(from_value=1, to_value=10_000)]))
        d("rerun", "off", ParameterDescriptor(
            type=text, read_only=True,
            description="Rerun logging: off, a path ending in .rrd, serve (web viewer), or a viewer address"))
        d("rerun_decimation", 2, ParameterDescriptor(
            type=ParameterType.PARAMETER_INTEGER, description="log every k-th particle cloud to Rerun",
            integer_range=[IntegerRange(from_value=1, to_value=10_000)]))
        d("rerun_colour_field", "speed", ParameterDescriptor(
            type=text, read_only=True, description="colour of the Rerun points: speed, density or pressure"))
        for name in LIVE_FLUID:
            spec = FLUID_PARAMETERS[name]
            d(name, getattr(scene.fluid, name), _float_descriptor(
                f"{spec.symbol}: {spec.description}, {spec.unit}", spec.low, spec.high))

    def _on_set_parameters(self, params):
        changes = {}
        for p in params:
            v = p.value
            if p.name in LIVE_FLUID:
                try:
                    changes[p.name] = FLUID_PARAMETERS[p.name].check(v)
                except ValueError as exc:
                    return SetParametersResult(successful=False, reason=str(exc))
            elif p.name in CHOICES and v not in CHOICES[p.name]:
                return SetParametersResult(successful=False,
                                           reason=f"{p.name} must be one of {', '.join(CHOICES[p.name])}")
            elif p.name == "pressure_solver" and hasattr(self, "loop") and v != self.solver.pressure_solver:
                self.loop.submit(lambda s: s.set_pressure_solver(v))
            elif p.name == "point_fields":
                try:
                    messages.check_point_fields([f for f in v if f])
                except ValueError as exc:
                    return SetParametersResult(successful=False, reason=str(exc))
            elif p.name == "rate_hz" and hasattr(self, "loop"):
                self.loop.period = 1.0 / v
                self._timer.cancel()
                self._timer = self.create_timer(1.0 / v, self._publish, clock=self._steady)
        if changes:
            try:  # the solver's own checks (e.g. a term the scene disables), without applying
                self.solver.checked_parameters(**changes)
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            if hasattr(self, "loop"):
                self.loop.submit(lambda s: self._apply_fluid(s, changes))
        return SetParametersResult(successful=True)

    def _apply_fluid(self, solver, changes):
        try:
            solver.set_parameters(**changes)
            self.get_logger().info(f"applied {changes}")
        except ValueError as exc:  # validated already; a change in between may still refuse
            self.get_logger().error(f"parameters {changes} not applied: {exc}")

    # -------------------------------------------------------------- commands
    def _refuse(self, kind, reason):
        now = time.monotonic()
        if now - self._last_warn.get(kind, -math.inf) >= WARN_PERIOD_S:
            self._last_warn[kind] = now
            self.get_logger().warning(f"{kind} refused: {reason}")

    def _on_push(self, msg):
        linear = (msg.linear.x, msg.linear.y, msg.linear.z)
        swirl = msg.angular.z
        self._record_command("/tank/push", msg, f"push {linear} m/s², swirl {swirl} rad/s²")
        if not all(math.isfinite(v) for v in linear + (swirl,)):
            return self._refuse("push", f"non-finite Twist linear={linear} angular.z={swirl}")
        if self.solver.dim == 2:
            linear, swirl = (linear[0], 0.0, linear[2]), 0.0
        self.loop.submit(lambda s: s.set_body_acceleration(linear, swirl))
        self._push_until = time.monotonic() + self.get_parameter("command_timeout").value

    def _on_vortex(self, msg):
        self._record_command("/tank/vortex", msg, f"vortex at ({msg.x:.3f}, {msg.y:.3f}) m")
        if self.solver.dim == 2:
            return self._refuse("vortex", "a 2D scene has no vertical axis to stir about")
        radius, strength = self.get_parameter("vortex_radius").value, self.get_parameter("vortex_strength").value

        def stir(s):
            try:
                s.set_vortex(msg.x, msg.y, radius, strength)
            except ValueError as exc:
                self._refuse("vortex", str(exc))
        self.loop.submit(stir)
        self._vortex_until = time.monotonic() + self.get_parameter("command_timeout").value

    def _on_droplet(self, msg):
        self._record_command("/tank/droplet", msg, f"droplet at ({msg.x:.3f}, {msg.y:.3f}, {msg.z:.3f}) m")
        radius = self.get_parameter("droplet_radius").value

        def drop(s):
            try:
                added = s.add_droplet((msg.x, msg.y, msg.z), radius)
            except (ValueError, ParticleCapacityError) as exc:
                return self._refuse("droplet", str(exc))
            self.get_logger().info(f"droplet of {added} particles at ({msg.x:.3f}, {msg.y:.3f}, "
                                   f"{msg.z:.3f}); {s.n} particles")
        self.loop.submit(drop)

    def _on_reset(self, request, response):
        values = {name: self.get_parameter(name).value for name in LIVE_FLUID}

        def reset(s):
            s.reset()
            s.set_parameters(**values)
        try:
            self.loop.submit(reset).wait(10.0)
        except (TimeoutError, ValueError) as exc:
            response.success, response.message = False, str(exc)
            return response
        self._push_until = self._vortex_until = math.inf
        response.success, response.message = True, f"back to the start of {self.solver.scene.name}"
        return response

    def _on_pause(self, request, response):
        paused = bool(request.data)
        self.loop.submit(lambda s: setattr(self.loop, "paused", paused), changes_state=False).wait(10.0)
        response.success, response.message = True, "paused" if paused else "running"
        return response

    def _on_diverged(self, exc):
        self.get_logger().error(f"{exc}; paused with the last finite state (call ~/reset)")

    # ------------------------------------------------------------ publishing
    def _lapse_commands(self):
        now = time.monotonic()
        if now > self._push_until:
            self._push_until = math.inf
            self.loop.submit(lambda s: s.set_body_acceleration((0.0, 0.0, 0.0), 0.0))
        if now > self._vortex_until:
            self._vortex_until = math.inf
            self.loop.submit(lambda s: s.clear_vortex())

    def _publish(self):
        self._lapse_commands()
        t0 = time.perf_counter()
        snap = self.loop.latest
        if snap.serial != self._published_serial:  # a new state: stamp it now
            self._published_serial, self._stamp = snap.serial, self.get_clock().now().to_msg()
        fields = [f for f in self.get_parameter("point_fields").value if f]
        cloud = messages.point_cloud(messages.cloud_columns(snap, fields), self._header(self._stamp))
        self.cloud_pub.publish(cloud)
        self._publishes += 1
        self._record_cloud(cloud, snap)
        self._publish_wall += time.perf_counter() - t0

    def _record_cloud(self, cloud, snap):
        self._clouds_seen += 1
        if self.recorder.bag is not None and self._clouds_seen % self.get_parameter("mcap_decimation").value == 0:
            self.recorder.message("/tank/particles", serialize_message(cloud))
        if self.recorder.rerun is not None and self._clouds_seen % self.get_parameter("rerun_decimation").value == 0:
            stamp = self._stamp.sec * 1_000_000_000 + self._stamp.nanosec
            self.recorder.particles(snap, stamp, self.get_parameter("rerun_colour_field").value)
            e = np.abs(snap.densities / self.solver.fluid.rest_density - 1.0)
            self.recorder.series(snap.sim_time, stamp, {
                "particles": len(snap.positions), "dt_s": self.solver.last_dt,
                "max_density_error": float(e.max()), "mean_density_error": float(e.mean()),
                "kinetic_energy_j": 0.5 * self.solver.fluid.particle_mass * float(np.sum(snap.velocities ** 2))})

    def _publish_diagnostics(self):
        st, s, snap = self.loop.stats(), self.solver, self.loop.latest
        rtf = st["sim"] / st["wall"]
        e = np.abs(snap.densities / s.fluid.rest_density - 1.0)
        safeguards = s.retries + s.dt_floor_hits
        level, message = DiagnosticStatus.OK, "running"
        if self.loop.paused:
            level, message = DiagnosticStatus.WARN, "paused"
        elif rtf < 0.95:
            level, message = DiagnosticStatus.WARN, f"behind real time (factor {rtf:.2f})"
        if safeguards > self._safeguards_seen:
            level, message = DiagnosticStatus.WARN, (f"safeguard fired: {s.retries} steps redone, "
                                                     f"{s.dt_floor_hits} at dt_min")
        self._safeguards_seen = safeguards
        values = {"particles": len(snap.positions), "dt_s": s.last_dt,
                  "substeps_per_period": st["steps"] / max(st["advances"], 1),
                  "step_ms": 1e3 * st["step_wall"] / max(st["advances"], 1),
                  "publish_ms": 1e3 * self._publish_wall / max(self._publishes, 1),
                  "publish_rate_hz": self._publishes / st["wall"],
                  "new_states_per_s": st["advances"] / st["wall"], "realtime_factor": rtf,
                  "max_density_error": float(e.max()), "mean_density_error": float(e.mean()),
                  "sim_time_s": snap.sim_time, "steps_redone": s.retries, "dt_min_hits": s.dt_floor_hits}
        values["recorder_dropped"] = self.recorder.dropped
        self._publish_wall, self._publishes = 0.0, 0
        diag = messages.diagnostics(self._header(), "sph_ros: tank", level, message, values)
        self.diag_pub.publish(diag)
        self.recorder.message("/diagnostics", serialize_message(diag))
        self.recorder.series(snap.sim_time, self.get_clock().now().nanoseconds,
                             {"realtime_factor": rtf, "substeps": values["substeps_per_period"]})


def run(stop, args=None):
    """Spin the node until ``stop`` (a list the signal handlers append to) is non-empty.

    rclpy's own signal handlers are off: ours (``install_stop_handlers``) also cover
    SIGTERM and a start-up with SIGINT ignored."""
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        node = TankNode()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while rclpy.ok() and not stop:
            executor.spin_once(timeout_sec=0.1)
    except ExternalShutdownException:
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
