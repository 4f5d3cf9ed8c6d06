"""The real tank node over real DDS (localhost, a domain of its own), probed from outside."""
import signal

import numpy as np
import pytest

from rosgraph import call, output, spin_until, start, stop, ROOT


import rclpy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import Point, Twist  # noqa: E402
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import GetParameters, SetParameters  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402
from std_srvs.srv import SetBool, Trigger  # noqa: E402
from visualization_msgs.msg import Marker  # noqa: E402

from sph_ros.ros.messages import decode_cloud  # noqa: E402

SCENE = str(ROOT / "test" / "scenes" / "calm_tank.yaml")
TANK = np.array([0.6, 0.3, 0.4])


class Probe:
    count = 0

    def __init__(self):
        Probe.count += 1
        self.node = Node(f"test_probe_{Probe.count}")
        self.clouds = []
        self.diagnostics = []
        self.node.create_subscription(PointCloud2, "/tank/particles", self.clouds.append, 10)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self.diagnostics.append, 10)
        self.push = self.node.create_publisher(Twist, "/tank/push", 10)
        self.vortex = self.node.create_publisher(Point, "/tank/vortex", 10)
        self.droplet = self.node.create_publisher(Point, "/tank/droplet", 10)
        self.set_client = self.node.create_client(SetParameters, "/tank/set_parameters")
        self.get_client = self.node.create_client(GetParameters, "/tank/get_parameters")
        self.reset_client = self.node.create_client(Trigger, "/tank/reset")
        self.pause_client = self.node.create_client(SetBool, "/tank/pause")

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

    def get(self, name):
        return call(self.node, self.get_client, GetParameters.Request(names=[name])).values[0].double_value

    def pause(self, on):
        assert call(self.node, self.pause_client, SetBool.Request(data=on)).success


@pytest.fixture(scope="module")
def tank(ros):
    proc = start("tank", "-p", f"scene:={SCENE}", "-p", "point_fields:=[velocity,density]",
                 "-p", "command_timeout:=0.4")
    probe = Probe()
    assert probe.until(lambda: probe.clouds, 180), "no cloud within 180 s:\n" + output(proc)
    yield proc, probe
    probe.node.destroy_node()
    assert stop(proc) == 0, output(proc)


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
    assert float(values["publish_rate_hz"]) > 50  # of 60 Hz, with the test process beside it
    assert int(values["particles"]) > 900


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


def test_pressure_solver_switches_live(tank):
    proc, probe = tank
    req = SetParameters.Request()
    for value, ok in (("pcisph", True), ("sph", False), ("wcsph", True)):
        req.parameters = [Parameter(name="pressure_solver", value=ParameterValue(
            type=ParameterType.PARAMETER_STRING, string_value=value))]
        result = call(probe.node, probe.set_client, req).results[0]
        assert result.successful == ok, (value, result.reason)
        p, _ = probe.next_cloud()
        assert np.isfinite(p).all()
    assert "pressure_solver must be one of" in result.reason or result.successful


def test_stiff_and_viscous_stays_stable(tank):
    proc, probe = tank
    assert probe.set("stiffness", 3000.0).successful and probe.set("viscosity", 100.0).successful
    for _ in range(20):
        p, _ = probe.next_cloud()
        assert np.isfinite(p).all() and (p[:, :3] <= TANK + 1e-6).all()
    assert probe.set("stiffness", 3.0).successful and probe.set("viscosity", 3.5).successful


def test_bad_commands_change_nothing(tank):
    proc, probe = tank
    assert call(probe.node, probe.reset_client, Trigger.Request()).success
    probe.pause(True)
    before, _ = probe.next_cloud()
    bad_twist = Twist()
    bad_twist.linear.x = float("nan")
    probe.push.publish(bad_twist)
    probe.droplet.publish(Point(x=5.0, y=0.1, z=0.2))            # outside the tank
    probe.droplet.publish(Point(x=0.3, y=float("inf"), z=0.2))
    probe.vortex.publish(Point(x=-1.0, y=0.1, z=0.0))
    probe.until(lambda: "refused" in output(proc), 10)
    after, _ = probe.next_cloud()
    np.testing.assert_array_equal(before, after)                 # paused and untouched
    probe.pause(False)
    assert probe.until(lambda: not np.array_equal(probe.next_cloud()[0], before), 10)
    p, _ = probe.next_cloud()
    assert np.isfinite(p).all() and len(p) == len(before)
    log = output(proc)
    assert "push refused: non-finite" in log and "droplet refused" in log and "vortex refused" in log


def test_pause_freezes(tank):
    proc, probe = tank
    probe.pause(True)
    a, _ = probe.next_cloud()
    b, _ = probe.next_cloud()
    probe.pause(False)
    np.testing.assert_array_equal(a, b)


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
