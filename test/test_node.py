"""The real tank node over real DDS (localhost, a domain of its own), probed from outside."""
import math
import signal
import time

import numpy as np
import pytest

from rosgraph import call, output, spin_until, start, stop, ROOT


from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import Point, Twist  # noqa: E402
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import GetParameters, SetParameters, SetParametersAtomically  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402
from std_srvs.srv import SetBool, Trigger  # noqa: E402
from visualization_msgs.msg import Marker  # noqa: E402

from sph_ros.ros.messages import decode_cloud  # noqa: E402
from sph_ros.ros.tank_node import MESHING_SPIN_COUNT, spin_less_while_meshing  # noqa: E402

SCENE = str(ROOT / "test" / "scenes" / "calm_tank.yaml")
TANK = np.array([0.6, 0.3, 0.4])


class Probe:
    count = 0

    def __init__(self):
        Probe.count += 1
        self.node = Node(f"test_probe_{Probe.count}")
        self.clouds = []
        self.diagnostics = []
        self.last_cloud_at = -math.inf
        self.node.create_subscription(PointCloud2, "/tank/particles", self._on_cloud, 10)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self.diagnostics.append, 10)
        self.push = self.node.create_publisher(Twist, "/tank/push", 10)
        self.vortex = self.node.create_publisher(Point, "/tank/vortex", 10)
        self.droplet = self.node.create_publisher(Point, "/tank/droplet", 10)
        self.set_client = self.node.create_client(SetParameters, "/tank/set_parameters")
        self.get_client = self.node.create_client(GetParameters, "/tank/get_parameters")
        self.atomic_client = self.node.create_client(SetParametersAtomically, "/tank/set_parameters_atomically")
        self.reset_client = self.node.create_client(Trigger, "/tank/reset")
        self.pause_client = self.node.create_client(SetBool, "/tank/pause")

    def _on_cloud(self, msg):
        self.clouds.append(msg)
        self.last_cloud_at = time.monotonic()

    def quiet(self, gap=0.3, timeout=5):
        """Wait until no cloud has arrived for ``gap`` s (a paused tank has ended its last advance)."""
        return self.until(lambda: time.monotonic() - self.last_cloud_at > gap, timeout)

    def until(self, cond, timeout=20):
        return spin_until(self.node, cond, timeout)

    def next_cloud(self, timeout=10):
        self.clouds.clear()
        assert self.until(lambda: self.clouds, timeout), "no cloud"
        points, names = decode_cloud(self.clouds[-1])
        return points, names

    def set(self, name, value):
        req = SetParameters.Request()
        req.parameters = [Parameter(name=name, value=ParameterValue(
            type=ParameterType.PARAMETER_DOUBLE, double_value=value))]
        return call(self.node, self.set_client, req).results[0]

    def set_many(self, parameters):
        """One atomic set of several parameters; its single result."""
        req = SetParametersAtomically.Request(parameters=parameters)
        return call(self.node, self.atomic_client, req).result

    def get(self, name):
        return call(self.node, self.get_client, GetParameters.Request(names=[name])).values[0].double_value

    def pause(self, on):
        assert call(self.node, self.pause_client, SetBool.Request(data=on)).success


@pytest.fixture(scope="module")
def tank_node(ros):
    proc = start("tank", "-p", f"scene:={SCENE}", "-p", "point_fields:=[velocity,density]",
                 "-p", "command_timeout:=0.4")
    probe = Probe()
    assert probe.until(lambda: probe.clouds, 180), "no cloud within 180 s:\n" + output(proc)
    yield proc, probe
    probe.node.destroy_node()
    assert stop(proc) == 0, output(proc)


RESTORED = {"viscosity": 3.5, "surface_tension": 0.0728, "stiffness": 3.0, "rate_hz": 60.0}


@pytest.fixture
def tank(tank_node):
    """The module's node, handed back to the next test as it started: parameters, pressure
    solver, running, at the scene's start."""
    yield tank_node
    proc, probe = tank_node
    restore = [double_parameter(k, v) for k, v in RESTORED.items()] + [string_parameter("pressure_solver", "wcsph")]
    assert probe.set_many(restore).successful
    probe.pause(False)
    assert call(probe.node, probe.reset_client, Trigger.Request()).success


def com_and_velocity(probe):
    p, names = probe.next_cloud()
    xyz = p[:, :3]
    v = p[:, [names.index(k) for k in ("vx", "vy", "vz")]]
    return xyz.mean(0), v


def test_cloud_is_sane(tank):
    proc, probe = tank
    p, names = probe.next_cloud()
    assert names == ["x", "y", "z", "vx", "vy", "vz", "density"]
    msg = probe.clouds[-1]
    assert msg.header.frame_id == "tank" and msg.point_step == 28 and not msg.is_bigendian
    assert len(p) > 900 and np.isfinite(p).all()
    assert (p[:, :3] >= -1e-6).all() and (p[:, :3] <= TANK + 1e-6).all()
    assert 500 < np.median(p[:, 6]) < 2000  # kg/m³


def test_publish_rate_and_diagnostics(tank):
    proc, probe = tank
    probe.diagnostics.clear()
    assert probe.until(lambda: len(probe.diagnostics) >= 2, 10)
    status = probe.diagnostics[-1].status[0]
    values = {kv.key: kv.value for kv in status.values}
    for key in ("particles", "dt_s", "substeps_per_period", "step_ms", "realtime_factor", "max_density_error",
                "mean_density_error", "publish_rate_hz"):
        assert key in values
    assert int(values["particles"]) > 900
    # of 60 Hz, with the test process beside it decoding every cloud: one window in five
    # here read 49 Hz, so the rate must be reached within the next five windows, not in each
    rates = [float(diagnostic_values(probe)["publish_rate_hz"]) for _ in range(5)]
    assert max(rates) > 50 and min(rates) > 30, rates


def test_marker_is_latched(tank):
    proc, probe = tank
    got = []
    qos = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    sub = probe.node.create_subscription(Marker, "/tank/tank_marker", got.append, qos)
    assert probe.until(lambda: got, 10), "a late subscriber must get the marker"
    assert got[0].type == Marker.LINE_LIST and len(got[0].points) == 24  # 12 edges
    assert max(pt.x for pt in got[0].points) == pytest.approx(0.6)
    probe.node.destroy_subscription(sub)


def test_push_moves_the_water_and_lapses(tank):
    proc, probe = tank
    com0, _ = com_and_velocity(probe)
    pushes = 0

    def pushed():
        nonlocal pushes
        m = Twist()
        m.linear.x = 6.0
        probe.push.publish(m)
        pushes += 1
        com, _ = com_and_velocity(probe)
        return com[0] - com0[0] > 0.01
    assert probe.until(pushed, 10), "a +x push did not move the centre of mass 1 cm in +x"
    # no more commands: after command_timeout the push lapses and the water swings back
    assert probe.until(lambda: com_and_velocity(probe)[0][0] - com0[0] < 0.005, 15)


def test_vortex_stirs(tank):
    proc, probe = tank
    centre = (0.3, 0.15)

    def spin():
        probe.vortex.publish(Point(x=centre[0], y=centre[1], z=0.3))
        p, names = probe.next_cloud()
        r = p[:, :2] - centre
        vx, vy = p[:, names.index("vx")], p[:, names.index("vy")]
        near = np.hypot(r[:, 0], r[:, 1]) < 0.1
        return (r[near, 0] * vy[near] - r[near, 1] * vx[near]).mean() > 1e-3  # m²/s
    assert probe.until(spin, 10), "no counter-clockwise angular momentum about the vortex"


def test_droplet_adds_particles_and_reset_restores(tank):
    proc, probe = tank
    n0 = len(probe.next_cloud()[0])
    probe.droplet.publish(Point(x=0.3, y=0.15, z=0.3))
    assert probe.until(lambda: probe.clouds and len(decode_cloud(probe.clouds[-1])[0]) > n0, 10)
    assert call(probe.node, probe.reset_client, Trigger.Request()).success
    assert probe.until(lambda: probe.clouds and len(decode_cloud(probe.clouds[-1])[0]) < n0 + 1, 10)


@pytest.mark.parametrize("name", ["viscosity", "surface_tension", "stiffness"])
def test_parameters_set_read_back_and_refuse(tank, name):
    proc, probe = tank
    for bad in (-1.0, float("nan"), 1e12):
        result = probe.set(name, bad)
        assert not result.successful and result.reason, (name, bad)
    value = {"viscosity": 7.0, "surface_tension": 0.1, "stiffness": 5.0}[name]
    assert probe.set(name, value).successful
    assert probe.get(name) == value
    assert probe.next_cloud() is not None and np.isfinite(probe.next_cloud()[0]).all()


def diagnostic_values(probe, timeout=10):
    """The key-values of the next /diagnostics status from the tank."""
    probe.diagnostics.clear()
    assert probe.until(lambda: probe.diagnostics, timeout), "no diagnostics"
    return {kv.key: kv.value for kv in probe.diagnostics[-1].status[0].values}


def wait_for_diagnostic(probe, key, value, timeout=10):
    """True once a /diagnostics status from the tank reports ``key`` = ``value``."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if diagnostic_values(probe, timeout).get(key) == value:
            return True
    return False


def string_parameter(name, value):
    return Parameter(name=name, value=ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value))


def double_parameter(name, value):
    return Parameter(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value))


def test_pressure_solver_switches_live_and_reset_keeps_it(tank):
    proc, probe = tank
    refused = probe.set_many([string_parameter("pressure_solver", "sph")])
    assert not refused.successful and "pressure_solver must be one of" in refused.reason
    # the collapsing column at k = 3 is soon tens of % compressed (/diagnostics says how much):
    # PCISPH would remove that in one step. Right after the fixture's reset it is not yet.
    end = time.monotonic() + 20
    while float(diagnostic_values(probe)["max_compression"]) < 0.2:
        assert time.monotonic() < end, "the dam break never compressed by 20 %"
    refused = probe.set_many([string_parameter("pressure_solver", "pcisph")])
    assert not refused.successful and "cannot take over this state live" in refused.reason
    assert wait_for_diagnostic(probe, "pressure_solver", "wcsph")
    # from rest (paused, then reset) the layer is not compressed: PCISPH takes it over
    probe.pause(True)
    assert call(probe.node, probe.reset_client, Trigger.Request()).success
    assert probe.set_many([string_parameter("pressure_solver", "pcisph")]).successful
    probe.pause(False)
    assert wait_for_diagnostic(probe, "pressure_solver", "pcisph")
    assert call(probe.node, probe.reset_client, Trigger.Request()).success  # keeps pcisph
    assert wait_for_diagnostic(probe, "pressure_solver", "pcisph")
    p, _ = probe.next_cloud()
    assert np.isfinite(p).all()
    assert probe.set_many([string_parameter("pressure_solver", "wcsph")]).successful
    assert wait_for_diagnostic(probe, "pressure_solver", "wcsph")


def test_a_parameter_set_is_taken_or_refused_whole(tank):
    proc, probe = tank
    assert probe.set("viscosity", 3.5).successful and probe.set("surface_tension", 0.0728).successful
    # refused as a whole: nothing of it applies, not even the valid rate_hz before the bad value
    refused = probe.set_many([double_parameter("rate_hz", 20.0), double_parameter("viscosity", 6.0),
                              double_parameter("stiffness", -1.0)])
    assert not refused.successful and "stiffness" in refused.reason
    assert probe.get("viscosity") == 3.5 and probe.get("rate_hz") == 60.0
    assert float(diagnostic_values(probe)["new_states_per_s"]) > 40  # still stepping at 60 Hz
    # taken as a whole: every value of the set reaches the solver, not only the last one
    assert probe.set_many([string_parameter("pressure_solver", "wcsph"), double_parameter("viscosity", 6.0),
                           double_parameter("surface_tension", 0.2)]).successful
    assert wait_for_diagnostic(probe, "viscosity", "6") and wait_for_diagnostic(probe, "surface_tension", "0.2")
    assert probe.set("viscosity", 3.5).successful and probe.set("surface_tension", 0.0728).successful


def test_each_state_is_published_once(tank):
    proc, probe = tank
    probe.clouds.clear()
    assert probe.until(lambda: len(probe.clouds) >= 60, 10)
    stamps = [(m.header.stamp.sec, m.header.stamp.nanosec) for m in probe.clouds]
    assert len(set(stamps)) == len(stamps)  # no state sent twice
    probe.pause(True)
    assert probe.quiet()  # the advance under way may still end in one state
    probe.clouds.clear()
    assert not probe.until(lambda: probe.clouds, 1.0), "a paused tank has no new state to send"
    probe.pause(False)
    assert probe.until(lambda: probe.clouds, 5)


def test_stiff_and_viscous_stays_stable(tank):
    proc, probe = tank
    assert probe.set("stiffness", 3000.0).successful and probe.set("viscosity", 100.0).successful
    # the solver ramps k up (the splash of a sudden rise is kept out); /diagnostics shows k in force
    first = float(diagnostic_values(probe)["stiffness"])
    later = float(diagnostic_values(probe)["stiffness"])
    assert 3.0 <= first < later < 3000.0
    for _ in range(20):
        p, _ = probe.next_cloud()
        assert np.isfinite(p).all() and (p[:, :3] <= TANK + 1e-6).all()


def test_bad_commands_change_nothing(tank):
    proc, probe = tank
    assert call(probe.node, probe.reset_client, Trigger.Request()).success
    probe.pause(True)
    assert probe.quiet()  # the advance under way may still end in one state
    before, _ = decode_cloud(probe.clouds[-1])
    probe.clouds.clear()
    refusals = output(proc).count("refused")
    bad_twist = Twist()
    bad_twist.linear.x = float("nan")
    probe.push.publish(bad_twist)
    probe.droplet.publish(Point(x=5.0, y=0.1, z=0.2))            # outside the tank
    probe.droplet.publish(Point(x=0.3, y=float("inf"), z=0.2))
    probe.droplet.publish(Point(x=0.3, y=0.15, z=0.05))          # into the water
    probe.vortex.publish(Point(x=-1.0, y=0.1, z=0.0))
    assert probe.until(lambda: output(proc).count("refused") >= refusals + 5, 10)  # each its own warning
    for msg in probe.clouds:  # a refused droplet may re-send the paused state: unchanged
        np.testing.assert_array_equal(before, decode_cloud(msg)[0])
    probe.pause(False)
    assert probe.until(lambda: probe.clouds and not np.array_equal(decode_cloud(probe.clouds[-1])[0], before), 10)
    p, _ = probe.next_cloud()
    assert np.isfinite(p).all() and len(p) == len(before)
    log = output(proc)
    assert "push refused: non-finite" in log and "droplet refused" in log and "vortex refused" in log
    assert "is in the water" in log


@pytest.mark.parametrize("sig, ignore_sigint", [(signal.SIGINT, False), (signal.SIGTERM, False),
                                                (signal.SIGINT, True)])
def test_signals_exit_cleanly(ros, sig, ignore_sigint):
    proc = start("tank", "-p", f"scene:={SCENE}", ignore_sigint=ignore_sigint)
    probe = Probe()
    try:  # this node's own start-up line, not a cloud from the module's other node
        assert probe.until(lambda: "solver ready" in output(proc), 120), output(proc)
    finally:
        probe.node.destroy_node()
    assert stop(proc, sig) == 0, output(proc)
    assert "Traceback" not in output(proc)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_during_the_first_compile_exits_at_once(ros, tmp_path, sig):
    """A cold Numba cache takes ~20 s to fill; a stop request meanwhile must not wait for it."""
    cache = tmp_path / "numba_cache"
    proc = start("tank", "-p", f"scene:={SCENE}", env={"NUMBA_CACHE_DIR": str(cache)})
    compiling = lambda: cache.is_dir() and any(p.is_file() for p in cache.rglob("*"))  # noqa: E731
    deadline = time.monotonic() + 60
    while not compiling() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)  # polling the cache directory: nothing to spin on before the node exists
    assert compiling() and proc.poll() is None, output(proc)
    t0 = time.monotonic()
    rc = stop(proc, sig)
    elapsed = time.monotonic() - t0
    print(f"exit {elapsed:.3f} s after {signal.Signals(sig).name} during the first compile")
    assert rc == 0 and elapsed < 1.5, (elapsed, output(proc))
    assert "stopped during start-up" in output(proc) and "solver ready" not in output(proc)


@pytest.mark.parametrize("args, words", [(("-p", "pressure_solver:=sph"), "pressure_solver must be one of"),
                                         (("-p", "stiffness:=-5.0"), "stiffness"),
                                         (("-p", "scene:=no_such_scene"), "unknown scene")])
def test_unusable_start_parameters_say_why(ros, args, words):
    proc = start("tank", *args)
    assert proc.wait(60) == 2, output(proc)
    assert "cannot start" in output(proc) and words in output(proc) and "Traceback" not in output(proc)


def test_use_sim_time_stamps(ros):
    """With use_sim_time and no /clock the stamps stay at zero: the node clock is used."""
    proc = start("tank", "-p", f"scene:={SCENE}", "-p", "use_sim_time:=true")
    probe = Probe()
    zero = []
    probe.node.create_subscription(
        PointCloud2, "/tank/particles",
        lambda m: zero.append(m) if m.header.stamp.sec == 0 and m.header.stamp.nanosec == 0 else None, 10)
    try:
        assert probe.until(lambda: zero, 120), output(proc)
    finally:
        probe.node.destroy_node()
        assert stop(proc) == 0


def test_solver_code_runs_on_no_thread_that_outlives_the_start(ros, monkeypatch):
    """The solver is built, compiled and prepared on a warm-up thread that ends, then runs
    on its own thread: while another live thread (here the node's) had launched OpenMP
    regions, the solver thread's ran 35 % slower (node_bench, the water scene at 4536
    particles: real-time factor 0.29 before, 0.48 after)."""
    import threading
    from rclpy.parameter import Parameter as NodeParameter
    from sph_ros.ros.tank_node import TankNode
    from sph_ros.solver import solver as solver_module
    callers = set()
    original = solver_module.Solver.sort_and_density

    def spy(self, *args, **kwargs):
        callers.add(threading.current_thread().name)
        return original(self, *args, **kwargs)
    monkeypatch.setattr(solver_module.Solver, "sort_and_density", spy)
    node = TankNode(parameter_overrides=[NodeParameter("scene", value=SCENE)])
    try:
        time.sleep(0.5)
    finally:
        node.destroy_node()
    assert callers == {"sph_ros-warm-up", "sph_ros-solver"}


def test_openmp_spins_less_only_while_meshing_and_never_over_the_users_choice():
    meshing = {}
    assert spin_less_while_meshing(True, meshing) and meshing == {"GOMP_SPINCOUNT": MESHING_SPIN_COUNT}
    for chosen in ({"GOMP_SPINCOUNT": "7"}, {"OMP_WAIT_POLICY": "ACTIVE"}):
        environ = dict(chosen)
        assert not spin_less_while_meshing(True, environ) and environ == chosen
    off = {}
    assert not spin_less_while_meshing(False, off) and off == {}
