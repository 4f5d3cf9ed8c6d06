"""The ``tank`` node: steps the solver at a fixed rate and publishes the water.

Thin by design: timing, messages, parameters and validation live here; the
physics is ``sph_ros.solver``. Data flows one way: the solver thread leaves a
``Snapshot`` (state and figures), and everything this node publishes, records
and reports comes from snapshots. Topics (relative to the node, so
``/tank/...`` by default, remappable):

- ``~/particles`` sensor_msgs/PointCloud2 (x, y, z and the selected fields), one per new state
- ``~/tank_marker`` visualization_msgs/Marker, transient local
- ``/diagnostics`` diagnostic_msgs/DiagnosticArray, about once a second
- ``~/push`` geometry_msgs/Twist: linear = body acceleration (m/s²), angular.z =
  swirl (rad/s²); holds for ``command_timeout`` like cmd_vel
- ``~/vortex`` geometry_msgs/Point (x, y in the tank frame): stir from above
- ``~/droplet`` geometry_msgs/Point: add a droplet there
- ``~/imu`` sensor_msgs/Imu: the tank frame moves as an IMU fixed to it measures (REP-145:
  specific force and angular velocity, axes of the tank frame), in place of the scene's
  gravity; holds for ``command_timeout``
- ``~/wrench`` geometry_msgs/WrenchStamped: force and torque (about the frame's origin) the
  water exerts on the tank, one per new state
- ``~/surface`` visualization_msgs/Marker TRIANGLE_LIST: the water surface (splashsurf), at
  ``surface_rate_hz`` on a thread of its own, 3D scenes
- services ``~/reset`` (std_srvs/Trigger) and ``~/pause`` (std_srvs/SetBool)
"""
from __future__ import annotations

import math
import os
import re
import sys
import threading
import time
from concurrent.futures import CancelledError  # (its TimeoutError is the built-in one since 3.11)
from concurrent.futures import wait as wait_for_futures

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Point, Twist, WrenchStamped
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterEvent, ParameterType, SetParametersResult)
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)
from rclpy.serialization import serialize_message
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import Imu, PointCloud2
from std_msgs.msg import Header
from std_srvs.srv import SetBool, Trigger
from visualization_msgs.msg import Marker

from ..realtime import RealtimeLoop
from ..recording.bag import Qos
from ..scene import DEFAULT_SCENE, PRESSURE_SOLVERS, load_scene
from ..surface import SurfaceWorker
from ..solver import FLUID_PARAMETERS, Solver
from ..solver.solver import check_fluid_change, check_frame_motion, check_pressure_solver
from . import messages
from .recorder import Recorder

LIVE_FLUID = [name for name, spec in FLUID_PARAMETERS.items() if spec.live]
WARN_PERIOD_S = 2.0      # rate limit of the warnings about refused commands
SERVICE_TIMEOUT_S = 10.0  # how long ~/reset waits for the solver thread
# Python's GIL switch interval: the solver thread takes the GIL between its Numba calls (~20 a
# step), and waited up to the default 5 ms for it each time while the executor handled an IMU
# stream: 100 readings/s on the 363-particle spin test tank took the real-time factor from 0.99
# to 0.02; at 0.5 ms, 0.73
SWITCH_INTERVAL_S = 0.0005
# string parameters and the values they accept
CHOICES = {"qos": ("reliable", "best_effort"), "pressure_solver": PRESSURE_SOLVERS,
           "mcap_compression": ("zstd", "lz4", "none"), "rerun_colour_field": ("speed", "density", "pressure")}


class StartupInterrupted(Exception):
    """SIGINT or SIGTERM arrived while the solver was being compiled."""


def _float_descriptor(description, low, high, read_only=False):
    return ParameterDescriptor(type=ParameterType.PARAMETER_DOUBLE, description=description,
                               read_only=read_only,
                               floating_point_range=[FloatingPointRange(from_value=low, to_value=high)])


# With the surface mesh on, the solver's OpenMP threads spin this many rounds after each
# parallel region before they sleep, not libgomp's 300 000, which on this host outlast the
# idle end of a 1/60 s period and left the mesh process (it gets only idle CPU) almost none.
# node_bench --settle 25 --seconds 30 --surface-rates 10, water at rest (2026-12-17): 1.9 and
# 4.7 meshes/s at 55.5 and 59.8 clouds/s with 300 000, 6.8 at 58.6 with 50 000, 6.6 and 7.5
# at 53-55 with 20 000; from the start (the collapse, --seconds 15) 0.37/0.43 of real time
# with 300 000 against 0.42/0.53. With the surface off the default stays: no gain at rest
# (59.6-59.9 clouds/s either way without spinning), and the collapse ran 0.52-0.54 at 20 000
# against 0.58-0.62.
MESHING_SPIN_COUNT = "50000"


def spin_less_while_meshing(meshing, environ=os.environ):
    """Set GOMP_SPINCOUNT for a node that meshes the surface, unless the user chose how
    OpenMP waits; read once, when the first parallel region starts libgomp's threads, so
    this runs before the solver is built. Returns whether it set it."""
    if not meshing or "GOMP_SPINCOUNT" in environ or "OMP_WAIT_POLICY" in environ:
        return False
    environ["GOMP_SPINCOUNT"] = MESHING_SPIN_COUNT
    return True


def ready_solver(scene, stop, prepare=None):
    """A ``Solver`` on ``scene`` with every kernel of its first step compiled (or loaded from
    Numba's cache), then ``prepare(solver)``, all on a thread of its own so that ``stop`` (the
    signal list) is answered within 50 ms meanwhile; raises StartupInterrupted then.

    The thread ends before the solver thread starts and the caller's thread runs no solver
    code: while another live thread has launched OpenMP-parallel regions, the solver
    thread's own ran 35 % slower (4.1 → 5.6 ms a DFSPH step at 4536 particles)."""
    done, out = threading.Event(), []

    def work():
        try:
            solver = Solver(scene)  # the first evaluation compiles most kernels
            solver.step()           # and the first step the rest
            if prepare is not None:
                prepare(solver)
            out.append(solver)
        except BaseException as exc:  # handed to the waiting thread
            out.append(exc)
        finally:
            done.set()
    threading.Thread(target=work, name="sph_ros-warm-up", daemon=True).start()
    while not done.wait(0.05):
        if stop:
            raise StartupInterrupted()
    if isinstance(out[0], BaseException):
        raise out[0]
    return out[0]


class TankNode(Node):
    """Water in a tank on the ROS graph.

    The solver runs in a ``RealtimeLoop`` thread; this node's callbacks only
    validate, hand work to that thread, and publish each new snapshot once."""

    def __init__(self, stop=(), **kwargs):
        super().__init__("tank", **kwargs)
        t0 = time.perf_counter()
        scene = self._declare_parameters()
        self.scene = scene
        reason = self._refusal({name: self.get_parameter(name).value for name in self._checked_names()},
                               scene.fluid, (scene.pressure_solver, 0.0))  # at start: at rest
        if reason:
            raise ValueError(f"parameter refused at start: {reason}")
        fluid, pressure_solver = self._fluid_values(), self.get_parameter("pressure_solver").value

        def prepare(solver):
            solver.reset(**fluid)
            solver.set_pressure_solver(pressure_solver)
        surface_rate = self.get_parameter("surface_rate_hz").value
        meshing = surface_rate > 0 and scene.dim == 3  # a 2D scene has no surface mesh
        spin_less_while_meshing(meshing)
        solver = ready_solver(scene, stop, prepare)
        self.get_logger().info(
            f"scene {scene.name}: {solver.n} particles, tank {scene.tank_size} m; "
            f"solver ready in {time.perf_counter() - t0:.1f} s")

        self._last_warn = {}
        self._push_until = self._vortex_until = self._imu_until = math.inf  # inf: nothing to lapse
        self._wrench_from = None  # the snapshot the next wrench is balanced from
        self._imu_latest, self._imu_pending = None, False  # the last IMU reading, and whether one is queued
        self._published_serial, self._stamp = None, None
        self._safeguards_seen = 0
        self._diverged = False
        self._publish_wall, self._publishes, self._clouds_seen = 0.0, 0, 0
        self._publish_figures = threading.Lock()  # the publisher adds to them, /diagnostics reads them
        self._last_wrench = ()
        self.loop = RealtimeLoop(solver, 1.0 / self.get_parameter("rate_hz").value,
                                 on_diverged=self._on_diverged)

        fid = self.get_parameter("frame_id").value
        self._header = lambda stamp=None: Header(frame_id=fid, stamp=stamp or self.get_clock().now().to_msg())
        self._status_name = f"sph_ros: {self.get_fully_qualified_name()}"
        reliability = (ReliabilityPolicy.BEST_EFFORT if self.get_parameter("qos").value == "best_effort"
                       else ReliabilityPolicy.RELIABLE)
        cloud_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=2, reliability=reliability)
        latched = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.cloud_pub = self.create_publisher(PointCloud2, "~/particles", cloud_qos)
        self.marker_pub = self.create_publisher(Marker, "~/tank_marker", latched)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.wrench_pub = self.create_publisher(WrenchStamped, "~/wrench", 10)
        self.surface_pub = self.create_publisher(Marker, "~/surface", 2)
        subs = [self.create_subscription(Twist, "~/push", self._on_push, 10),
                self.create_subscription(Point, "~/vortex", self._on_vortex, 10),
                self.create_subscription(Point, "~/droplet", self._on_droplet, 10),
                self.create_subscription(Imu, "~/imu", self._on_imu, 50)]
        # commands are recorded under the names they arrived on (remapping included)
        self._command_topic = {msg_type: sub.topic_name for msg_type, sub in
                               zip(("push", "vortex", "droplet", "imu"), subs)}
        self._start_recorders(scene, reliability, subs)
        self._broadcast_tank_frame(fid)
        marker = messages.tank_marker(scene.tank_size, self._header(), scene.dim)
        self.marker_pub.publish(marker)
        self.recorder.message(self.marker_pub.topic_name, serialize_message(marker))

        # the services wait on the solver thread: a group of their own, so that publishing goes on
        services = MutuallyExclusiveCallbackGroup()
        self.create_service(Trigger, "~/reset", self._on_reset, callback_group=services)
        self.create_service(SetBool, "~/pause", self._on_pause, callback_group=services)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)

        # publishing follows the solver's states, on the wall clock even with use_sim_time:
        # this node makes the world; the stamps follow the node clock
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(1.0, self._publish_diagnostics, clock=self._steady)
        self._closing = threading.Event()
        self._publisher = threading.Thread(target=self._publish_states, name="sph_ros-publisher", daemon=True)
        self.loop.start()
        self._publisher.start()
        self.surface = None
        if meshing:
            self.surface = SurfaceThread(self, surface_rate)
        elif surface_rate > 0:
            self.get_logger().info("~/surface is off: a 2D scene has no surface mesh")

    def _broadcast_tank_frame(self, frame_id):
        """parent_frame → tank, identity, on /tf_static, if tf2_ros is there to do it."""
        parent = self.get_parameter("parent_frame").value
        if not parent:
            return
        try:
            from geometry_msgs.msg import TransformStamped
            from tf2_ros.static_transform_broadcaster import StaticTransformBroadcaster
        except ImportError:
            self.get_logger().info(f"no /tf_static {parent} → {frame_id}: tf2_ros is not importable (ROS from "
                                   f"PyPI has none); set the viewer's fixed frame to '{frame_id}'")
            return
        t = TransformStamped()
        t.header = self._header()
        t.header.frame_id, t.child_frame_id = parent, frame_id
        t.transform.rotation.w = 1.0
        self._tf_static = StaticTransformBroadcaster(self)
        self._tf_static.sendTransform(t)

    def destroy_node(self):
        if self.surface is not None:
            self.surface.stop()
        self._closing.set()
        self._publisher.join(5.0)
        self.loop.stop()
        self.recorder.close()
        return super().destroy_node()

    def _start_recorders(self, scene, reliability, subscriptions):
        p = self.get_parameter
        self.recorder = Recorder(self.get_logger(), p("mcap_path").value, p("mcap_compression").value,
                                 p("rerun").value, scene.tank_size, scene.fluid.particle_radius(scene.dim),
                                 p("rerun_colour_field").value, p("rerun_segment_s").value)
        cloud_qos = Qos("best_effort" if reliability == ReliabilityPolicy.BEST_EFFORT else "reliable", depth=2)
        topics = [(self.cloud_pub.topic_name, "sensor_msgs/msg/PointCloud2", cloud_qos),
                  (self.marker_pub.topic_name, "visualization_msgs/msg/Marker",
                   Qos(durability="transient_local", depth=1)),
                  (self.diag_pub.topic_name, "diagnostic_msgs/msg/DiagnosticArray", Qos()),
                  (self.wrench_pub.topic_name, "geometry_msgs/msg/WrenchStamped", Qos()),
                  (self.surface_pub.topic_name, "visualization_msgs/msg/Marker", Qos(depth=2))]
        topics += [(sub.topic_name, type_name, Qos()) for sub, type_name in
                   zip(subscriptions, ("geometry_msgs/msg/Twist", "geometry_msgs/msg/Point",
                                       "geometry_msgs/msg/Point", "sensor_msgs/msg/Imu"))]
        topics.append(("/parameter_events", "rcl_interfaces/msg/ParameterEvent", Qos(depth=1000)))
        for topic, type_name, qos in topics:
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

    def _record_command(self, kind, msg, text):
        self.recorder.message(self._command_topic[kind], serialize_message(msg))
        self._record_event(text)

    # ------------------------------------------------------------ parameters
    def _declare_parameters(self):
        """Declare every parameter (descriptors with ranges and units); returns the scene."""
        d = self.declare_parameter
        text = ParameterType.PARAMETER_STRING
        scene_name = d("scene", DEFAULT_SCENE, ParameterDescriptor(
            type=text, read_only=True, description="scene name (config/scenes) or path to a scene YAML")).value
        max_particles = d("max_particles", 0, ParameterDescriptor(
            type=ParameterType.PARAMETER_INTEGER, read_only=True,
            description="hard cap on particles (droplets beyond it are refused); 0 = the scene's",
            integer_range=[IntegerRange(from_value=0, to_value=10_000_000)])).value
        scene = load_scene(scene_name, {"max_particles": max_particles} if max_particles else None)
        d("rate_hz", 60.0, _float_descriptor("publish and step rate, Hz (one period of simulated "
                                             "time per period of wall time)", 1.0, 1000.0))
        d("frame_id", "tank", ParameterDescriptor(
            type=text, read_only=True,
            description="frame of the cloud and marker: tank frame, metres, z up (REP-103)"))
        d("point_fields", ["speed"], ParameterDescriptor(
            type=ParameterType.PARAMETER_STRING_ARRAY,
            description=f"optional per-particle fields besides x y z, any of "
                        f"{sorted(messages.POINT_FIELDS)}; [''] for none"))
        d("parent_frame", "world", ParameterDescriptor(
            type=text, read_only=True,
            description="frame the tank hangs from: a static identity transform parent_frame → frame_id on "
                        "/tf_static where tf2_ros is importable (full ROS installs); empty = none"))
        d("qos", "reliable", ParameterDescriptor(
            type=text, read_only=True,
            description="reliability of ~/particles: reliable (also serves best-effort "
                        "subscribers) or best_effort"))
        d("command_timeout", 0.5, _float_descriptor("seconds a push or vortex command holds", 0.01, 60.0))
        d("vortex_radius", 0.1, _float_descriptor("radius of the stirred area, m", 0.01, 10.0))
        d("vortex_strength", 8.0, _float_descriptor("peak tangential acceleration of a vortex, m/s²",
                                                    0.0, 1000.0))
        d("droplet_radius", 0.04, _float_descriptor("radius of a droplet, m", 0.005, 1.0))
        d("surface_rate_hz", 10.0, _float_descriptor(
            "rate of the ~/surface mesh (splashsurf, in a process of its own), Hz; 0 = off; 3D scenes",
            0.0, 60.0, read_only=True))
        d("imu_position", [0.0, 0.0, 0.0], ParameterDescriptor(
            type=ParameterType.PARAMETER_DOUBLE_ARRAY,
            description="where the IMU of ~/imu sits in the tank frame, m (x, y, z; its axes are the tank's)"))
        d("pressure_solver", scene.pressure_solver, ParameterDescriptor(
            type=text, description="pressure solver: wcsph (p = k(ρ − ρ₀), Müller et al. 2003) or pcisph "
                                   "(Solenthaler & Pajarola 2009) on kernel mueller2003, dfsph (Bender & "
                                   "Koschier 2015) or pcisph on cubic_spline; switchable while running "
                                   "within a kernel"))
        d("mcap_path", "", ParameterDescriptor(
            type=text, read_only=True, description="the .mcap to record (rosbag2-compatible); empty = off"))
        d("mcap_compression", "zstd", ParameterDescriptor(
            type=text, read_only=True, description="chunk compression of the bag: zstd, lz4 or none"))
        d("mcap_decimation", 1, ParameterDescriptor(
            type=ParameterType.PARAMETER_INTEGER, description="record every k-th particle cloud (and surface mesh)",
            integer_range=[IntegerRange(from_value=1, to_value=10_000)]))
        d("rerun", "off", ParameterDescriptor(
            type=text, read_only=True,
            description="Rerun logging: off, a path ending in .rrd, serve (web viewer), or a viewer address"))
        d("rerun_decimation", 2, ParameterDescriptor(
            type=ParameterType.PARAMETER_INTEGER,
            description="log every k-th particle cloud (and surface mesh) to Rerun",
            integer_range=[IntegerRange(from_value=1, to_value=10_000)]))
        d("rerun_segment_s", 600.0, _float_descriptor(
            "wall seconds per .rrd segment (tank.rrd, tank.001.rrd, …), each written by a process that "
            "ends with it, returning the Rerun SDK's memory; 0 = one file", 0.0, 86_400.0, read_only=True))
        d("rerun_colour_field", "speed", ParameterDescriptor(
            type=text, read_only=True, description="colour of the Rerun points: speed, density or pressure"))
        for name in LIVE_FLUID:
            spec = FLUID_PARAMETERS[name]
            d(name, getattr(scene.fluid, name), _float_descriptor(
                f"{spec.symbol}: {spec.description}, {spec.unit}", spec.low, spec.high))
        return scene

    def _checked_names(self):
        return [*CHOICES, "point_fields", "imu_position", *LIVE_FLUID]

    def _fluid_values(self):
        return {name: self.get_parameter(name).value for name in LIVE_FLUID}

    def _refusal(self, values, fluid, state):
        """Why the parameter ``values`` (name → value) cannot be taken with ``fluid`` in force
        and ``state`` = (pressure solver, max ρ/ρ₀ − 1) of the running simulation, or None.
        Checks only: nothing is applied."""
        for name, value in values.items():
            if name in CHOICES and value not in CHOICES[name]:
                return f"{name} must be one of {', '.join(CHOICES[name])}, got {value!r}"
            if name == "pressure_solver":
                try:
                    check_pressure_solver(self.scene, state[0], value, state[1])
                except ValueError as exc:
                    return str(exc)
            if name == "point_fields":
                try:
                    messages.check_point_fields([f for f in value if f])
                except ValueError as exc:
                    return str(exc)
            if name == "imu_position" and (len(value) != 3 or not all(math.isfinite(c) for c in value)):
                return f"imu_position must be 3 finite numbers (m), got {list(value)}"
        changes = {}
        for name in LIVE_FLUID:
            if name in values:
                try:
                    changes[name] = FLUID_PARAMETERS[name].check(values[name])
                except ValueError as exc:
                    return str(exc)
        try:
            check_fluid_change(self.scene, fluid, changes)
        except ValueError as exc:
            return str(exc)
        return None

    def _on_set_parameters(self, params):
        """Validate the whole set (it is taken or refused as one); ``_after_set_parameters``
        applies it."""
        fluid = self.scene.fluid.updated(**self._fluid_values())
        snap = self.loop.latest
        reason = self._refusal({p.name: p.value for p in params}, fluid, (snap.pressure_solver, snap.max_compression))
        return SetParametersResult(successful=reason is None, reason=reason or "")

    def _after_set_parameters(self, params):
        values = {p.name: p.value for p in params}
        fluid = {name: values[name] for name in LIVE_FLUID if name in values}
        if fluid:
            self.loop.submit(lambda s: self._apply_fluid(s, fluid))
        if "pressure_solver" in values:
            name = values["pressure_solver"]
            self.loop.submit(lambda s: s.set_pressure_solver(name))
        if "rate_hz" in values:
            self.loop.period = 1.0 / values["rate_hz"]

    def _apply_fluid(self, solver, changes):
        try:
            solver.set_parameters(**changes)
            self.get_logger().info(f"applied {changes}")
        except ValueError as exc:  # validated already; a change in between may still refuse
            self.get_logger().error(f"parameters {changes} not applied: {exc}")

    # -------------------------------------------------------------- commands
    def _refuse(self, kind, reason):
        """Warn of a refused command, at most once per ``WARN_PERIOD_S`` for the same refusal
        (the same text up to its numbers), so a teleop stream does not flood the log."""
        now, key = time.monotonic(), (kind, re.sub(r"\d+(\.\d+)?", "#", reason))
        if now - self._last_warn.get(key, -math.inf) >= WARN_PERIOD_S:
            self._last_warn[key] = now
            self.get_logger().warning(f"{kind} refused: {reason}")

    def _submit_command(self, kind, fn, changes_state=True):
        """Run ``fn(solver)`` on the solver thread; a ValueError there is a refusal, logged.
        ``changes_state``: a new snapshot right after it (see ``RealtimeLoop.submit``)."""
        def run(solver):
            try:
                return fn(solver)
            except ValueError as exc:  # ParticleCapacityError included
                self._refuse(kind, str(exc))
            except Exception as exc:  # nobody waits on a command: say it here, and run on
                self.get_logger().error(f"{kind} failed: {exc!r}")
        self.loop.submit(run, changes_state)

    def _on_push(self, msg):
        linear = (msg.linear.x, msg.linear.y, msg.linear.z)
        swirl = msg.angular.z
        self._record_command("push", msg, f"push {linear} m/s², swirl {swirl} rad/s²")
        if not all(math.isfinite(v) for v in linear + (swirl,)):
            return self._refuse("push", f"non-finite Twist linear={linear} angular.z={swirl}")
        if self.scene.dim == 2:  # a teleop's Twist carries y and yaw: the x–z plane ignores them
            linear, swirl = (linear[0], 0.0, linear[2]), 0.0
        self._submit_command("push", lambda s: s.set_body_acceleration(linear, swirl))
        self._push_until = time.monotonic() + self.get_parameter("command_timeout").value

    def _on_vortex(self, msg):
        self._record_command("vortex", msg, f"vortex at ({msg.x:.3f}, {msg.y:.3f}) m")
        radius, strength = self.get_parameter("vortex_radius").value, self.get_parameter("vortex_strength").value
        self._submit_command("vortex", lambda s: s.set_vortex(msg.x, msg.y, radius, strength))
        self._vortex_until = time.monotonic() + self.get_parameter("command_timeout").value

    def _on_droplet(self, msg):
        self._record_command("droplet", msg, f"droplet at ({msg.x:.3f}, {msg.y:.3f}, {msg.z:.3f}) m")
        radius = self.get_parameter("droplet_radius").value

        def drop(s):
            requested = (msg.x, msg.y, msg.z)
            added = s.add_droplet(requested, radius)
            x, y, z = s.fit_droplet(requested, radius)
            moved = "" if (x, y, z) == requested else " (moved in to fit the tank)"
            self.get_logger().info(f"droplet of {added} particles at ({x:.3f}, {y:.3f}, {z:.3f}){moved}; "
                                   f"{s.n} particles")
        self._submit_command("droplet", drop)

    def _on_imu(self, msg):
        """The tank frame's motion from an IMU reading (REP-145, axes of the tank frame);
        ``Solver.set_frame_motion`` says how the water feels it."""
        f = (msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z)
        omega = (msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z)
        if self.recorder.bag is not None:  # serialising costs the executor, at IMU rates
            self.recorder.message(self._command_topic["imu"], serialize_message(msg))
        if self.scene.dim == 2:  # the x–z plane: f_y and rotation about x, z have no place in it
            f, omega = (f[0], 0.0, f[2]), (0.0, omega[1], 0.0)
        try:  # checked here, so that a bad reading never replaces the latest good one
            reading = check_frame_motion(self.scene.dim, f, omega, self.get_parameter("imu_position").value)
        except ValueError as exc:
            return self._refuse("imu", str(exc))
        self._imu_latest = reading
        if not self._imu_pending:  # readings come faster than steps: the solver takes the latest
            self._imu_pending = True
            self._submit_command("imu", self._apply_imu, changes_state=False)
        self._imu_until = time.monotonic() + self.get_parameter("command_timeout").value

    def _apply_imu(self, solver):
        """On the solver thread: the latest reading (the ω kick spans the ones left out)."""
        self._imu_pending = False
        solver.set_frame_motion(*self._imu_latest)

    def _on_reset(self, request, response):
        """Back to the scene's start with every parameter kept (fluid and pressure solver);
        waits for the solver thread in the services' own callback group, and answers a
        failure instead of raising."""
        fluid, solver_name = self._fluid_values(), self.get_parameter("pressure_solver").value

        def reset(s):
            s.reset(**fluid)
            s.set_pressure_solver(solver_name)
        try:
            self.loop.submit(reset).wait(SERVICE_TIMEOUT_S)
        except Exception as exc:  # a time-out or a refusal: the node runs on
            response.success, response.message = False, f"reset failed: {exc}"
            return response
        self._push_until = self._vortex_until = self._imu_until = math.inf
        if self._diverged:  # the loop paused itself on divergence; the reset state is fine
            self._diverged = False
            self.loop.set_paused(False)
        response.success, response.message = True, f"back to the start of {self.scene.name}"
        return response

    def _on_pause(self, request, response):
        self.loop.set_paused(bool(request.data))
        response.success, response.message = True, "paused" if request.data else "running"
        return response

    def _on_diverged(self, exc):
        self._diverged = True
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
        if now > self._imu_until:  # no IMU for command_timeout: the scene's gravity again
            self._imu_until = math.inf
            self.loop.submit(lambda s: s.clear_frame_motion())

    def _publish_states(self):
        """Publish each new state once, woken as the solver thread leaves it
        (``RealtimeLoop.wait_for_state``), and lapse the commands; a thread of its own, so that
        no callback delays a state."""
        while not self._closing.is_set():
            snap = self.loop.wait_for_state(self._published_serial, timeout=0.05)
            self._lapse_commands()
            if snap is not None and not self._closing.is_set():
                self._publish(snap)

    def _publish(self, snap):
        """Publish ``snap``, stamped when first seen."""
        t0 = time.perf_counter()
        self._published_serial, self._stamp = snap.serial, self.get_clock().now().to_msg()
        fields = [f for f in self.get_parameter("point_fields").value if f]
        cloud = messages.point_cloud(messages.cloud_columns(snap, fields), self._header(self._stamp))
        self.cloud_pub.publish(cloud)
        self._record_cloud(cloud, snap)
        self._publish_wrench(snap)
        with self._publish_figures:
            self._publishes += 1
            self._publish_wall += time.perf_counter() - t0

    def _publish_wrench(self, snap):
        """The load on the tank since the last published state (momentum balance,
        ``Snapshot.wall_wrench``); none across a reset or droplet."""
        wrench, self._wrench_from = snap.wall_wrench(self._wrench_from), snap
        if wrench is None:
            return
        msg = messages.wrench(wrench, self._header(self._stamp))
        self.wrench_pub.publish(msg)
        self.recorder.message(self.wrench_pub.topic_name, serialize_message(msg))
        self._last_wrench = wrench

    def _record_cloud(self, cloud, snap):
        self._clouds_seen += 1
        if self.recorder.bag is not None and self._clouds_seen % self.get_parameter("mcap_decimation").value == 0:
            self.recorder.message(self.cloud_pub.topic_name, serialize_message(cloud))
        if self.recorder.rerun is not None and self._clouds_seen % self.get_parameter("rerun_decimation").value == 0:
            stamp = self._stamp.sec * 1_000_000_000 + self._stamp.nanosec
            self.recorder.particles(snap, stamp, self.get_parameter("rerun_colour_field").value)
            self.recorder.series(snap.sim_time, stamp, {
                "particles": len(snap.positions), "dt_s": snap.dt,
                "max_density_error": snap.max_density_error, "mean_density_error": snap.mean_density_error,
                "kinetic_energy_j": snap.kinetic_energy, "solver_iterations": snap.iterations,
                "divergence_iterations": snap.divergence_iterations,
                "density_solve_error": snap.density_solve_error, "divergence_error": snap.divergence_error,
                "wrench": self._last_wrench})

    def _publish_diagnostics(self):
        st, snap = self.loop.stats(), self.loop.latest
        with self._publish_figures:
            publish_wall, publishes = self._publish_wall, self._publishes
            self._publish_wall, self._publishes = 0.0, 0
        rtf = st["sim"] / st["wall"]
        safeguards = snap.steps_redone + snap.dt_min_hits
        level, message = DiagnosticStatus.OK, "running"
        if self.loop.paused:
            level, message = DiagnosticStatus.WARN, "paused"
        elif rtf < 0.95:
            level, message = DiagnosticStatus.WARN, f"behind real time (factor {rtf:.2f})"
        if safeguards > self._safeguards_seen:
            level, message = DiagnosticStatus.WARN, (f"safeguard fired: {snap.steps_redone} steps redone, "
                                                     f"{snap.dt_min_hits} at dt_min")
        self._safeguards_seen = safeguards
        values = {"particles": len(snap.positions), "dt_s": snap.dt,
                  "substeps_per_period": st["steps"] / max(st["advances"], 1),
                  "step_ms": 1e3 * st["step_wall"] / max(st["advances"], 1),
                  "step_ms_max": 1e3 * st["longest_advance"], "periods_cut": st["cut"],
                  "periods_behind": st["behind"],
                  "publish_ms": 1e3 * publish_wall / max(publishes, 1),
                  "publish_rate_hz": publishes / st["wall"],
                  "new_states_per_s": st["advances"] / st["wall"], "realtime_factor": rtf,
                  "max_density_error": snap.max_density_error, "mean_density_error": snap.mean_density_error,
                  "max_compression": snap.max_compression, "kinetic_energy_j": snap.kinetic_energy,
                  "sim_time_s": snap.sim_time,
                  "pressure_solver": snap.pressure_solver, "solver_iterations": snap.iterations,
                  "divergence_iterations": snap.divergence_iterations,
                  "density_solve_error": snap.density_solve_error, "divergence_error": snap.divergence_error,
                  "viscosity": snap.fluid.viscosity,
                  "surface_tension": snap.fluid.surface_tension, "stiffness": snap.fluid.stiffness,
                  "steps_redone": snap.steps_redone, "steps_shortened": snap.steps_shortened,
                  "dt_min_hits": snap.dt_min_hits, "recorder_dropped": self.recorder.dropped}
        if self.surface is not None:
            values.update(self.surface.figures())
        diag = messages.diagnostics(self._header(), self._status_name, level, message, values)
        self.diag_pub.publish(diag)
        self.recorder.message(self.diag_pub.topic_name, serialize_message(diag))
        self.recorder.series(snap.sim_time, self.get_clock().now().nanoseconds,
                             {"realtime_factor": rtf, "substeps": values["substeps_per_period"]})


# s a mesh waits for the CPU time the solver leaves; then the solver thread waits for it (up
# to SURFACE_HOLD_S). A solver behind real time leaves none: the water tank (real-time factor
# 0.75) got 0.2 meshes a second from the idle-priority worker
SURFACE_STARVED_S = 0.5
SURFACE_HOLD_S = 1.0


class SurfaceThread:
    """Publishes the water surface of the latest state at ``rate`` Hz. splashsurf runs in a
    process of its own (``SurfaceWorker``): it holds Python's lock while it works, which in
    this process would stall the publisher. A late mesh skips ahead to the latest state. The
    worker takes only the CPU time the solver leaves; a mesh kept waiting SURFACE_STARVED_S
    (the solver behind real time, busy on every core) makes the solver thread wait for it,
    so that the surface still comes about twice a second at a cost of one mesh's time."""

    def __init__(self, node, rate):
        self.node, self.period = node, 1.0 / rate
        scene = node.scene
        self._args = (scene.fluid.particle_radius(scene.dim), scene.fluid.rest_density, tuple(scene.tank_size))
        self._frame_id = node.get_parameter("frame_id").value
        self._stop = threading.Event()
        self._count, self._seconds, self._since, self._failed = 0, 0.0, time.monotonic(), False
        self._holds = 0  # meshes the solver thread waited for
        self._worker = SurfaceWorker()
        self._thread = threading.Thread(target=self._run, name="sph_ros-surface", daemon=True)
        self._thread.start()

    def _run(self):
        serial, recorded = None, 0
        deadline = time.monotonic()
        while not self._stop.wait(max(0.0, deadline - time.monotonic())):
            deadline = max(deadline + self.period, time.monotonic())
            snap = self.node.loop.latest
            if snap.serial == serial:
                continue
            serial = snap.serial
            t0 = time.perf_counter()
            stamp = self.node.get_clock().now()  # when its state was taken, as near as can be
            try:
                future = self._worker.submit(messages.surface_message, snap.positions, *self._args,
                                             self._frame_id, stamp.nanoseconds)
                data, vertices, triangles = self._result(future)
            except Exception as exc:  # a worker that died or hung: say so once, the node runs on
                if not self._stop.is_set() and not self._failed:
                    self._failed = True
                    self.node.get_logger().error(f"surface reconstruction failed: {exc!r}")
                continue
            if self._stop.is_set():  # the node is closing: its publisher may be gone
                return
            self.node.surface_pub.publish(data)
            recorded += 1  # each recorder keeps every k-th mesh, as it keeps every k-th cloud
            if recorded % self.node.get_parameter("mcap_decimation").value == 0:
                self.node.recorder.message(self.node.surface_pub.topic_name, data)
            if recorded % self.node.get_parameter("rerun_decimation").value == 0:
                self.node.recorder.surface(snap.sim_time, stamp.nanoseconds, vertices, triangles)
            self._count += 1
            self._seconds += time.perf_counter() - t0

    def _result(self, future, timeout=30.0):
        """The worker's answer; waits in short slices so that ``stop`` ends the thread within
        one (the node is not destroyed under a thread still publishing). TimeoutError after
        ``timeout`` s (a hung worker); CancelledError once stopping."""
        now = time.monotonic()
        end, starved = now + timeout, now + SURFACE_STARVED_S
        while not self._stop.is_set():
            try:
                return future.result(timeout=min(0.1, max(0.0, end - time.monotonic())))
            except TimeoutError:
                now = time.monotonic()
                if now >= end:
                    raise
                if now >= starved:
                    starved = math.inf
                    self._holds += 1
                    self.node.loop.submit(lambda solver: wait_for_futures([future], SURFACE_HOLD_S),
                                          changes_state=False)
        raise CancelledError("the node is closing")

    def figures(self):
        """The surface's rate (Hz), milliseconds a mesh and the meshes the solver waited for,
        since the last call (/diagnostics)."""
        now = time.monotonic()
        out = {"surface_rate_hz": self._count / max(now - self._since, 1e-9),
               "surface_ms": 1e3 * self._seconds / max(self._count, 1), "surface_holds": self._holds}
        self._count, self._seconds, self._since, self._holds = 0, 0.0, now, 0
        return out

    def stop(self):
        self._stop.set()
        self._worker.close()
        self._thread.join(5.0)


def run(stop, args=None):
    """Spin the node until ``stop`` (a list the signal handlers append to) is non-empty.

    rclpy's own signal handlers are off: ours (``install_stop_handlers``) also cover
    SIGTERM and a start-up with SIGINT ignored. A stop during the first compile exits at
    once (nothing is open yet: the recorders start after it)."""
    if stop:  # arrived while importing
        return 0
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        try:
            node = TankNode(stop)
        except (ValueError, ParameterException) as exc:  # a scene or parameter that cannot be used
            print(f"[tank] cannot start: {exc}", file=sys.stderr, flush=True)
            return 2
        executor = MultiThreadedExecutor(num_threads=2)
        executor.add_node(node)
        while rclpy.ok() and not stop:
            executor.spin_once(timeout_sec=0.1)
    except StartupInterrupted:
        print("[tank] stopped during start-up", file=sys.stderr, flush=True)
        sys.stdout.flush()
        os._exit(0)  # the compile thread cannot be interrupted; nothing else is open
    except ExternalShutdownException:
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
