"""The tank on a robot over real DDS: ~/imu drives the tank frame, ~/wrench reports the load
on the tank, ~/surface draws the water (a node of water, DFSPH, probed from outside)."""
import signal
import subprocess
import time

import numpy as np
import pytest

from rosgraph import call, executable, output, spin_until, start, stop, ROOT

from geometry_msgs.msg import WrenchStamped  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from sensor_msgs.msg import Imu, PointCloud2  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from visualization_msgs.msg import Marker  # noqa: E402

from sph_ros.recording.bag import BagWriter  # noqa: E402
from sph_ros.ros.messages import decode_cloud  # noqa: E402
from sph_ros.scene import load_scene  # noqa: E402
from sph_ros.surface import enclosed_volume, open_edges  # noqa: E402

SPIN = load_scene(str(ROOT / "test" / "scenes" / "spin_3d_water.yaml"))
TANK = np.array(SPIN.tank_size)
PARTICLES = 363  # the scene's 11 × 11 × 3 lattice, wall to wall (asserted below)
MASS = PARTICLES * SPIN.fluid.particle_mass  # kg
G = -SPIN.fluid.gravity[2]


class RobotProbe:
    def __init__(self, name, tank="/tank"):
        self.node = Node(name)
        self.wrenches, self.clouds, self.surfaces, self.arrivals = [], [], [], []
        self.node.create_subscription(WrenchStamped, f"{tank}/wrench", self._on_wrench, 100)
        self.node.create_subscription(PointCloud2, f"{tank}/particles", self.clouds.append, 10)
        self.node.create_subscription(Marker, f"{tank}/surface", self.surfaces.append, 10)
        self.imu = self.node.create_publisher(Imu, f"{tank}/imu", 10)
        self.reset_client = self.node.create_client(Trigger, f"{tank}/reset")

    def _on_wrench(self, msg):
        self.wrenches.append(msg)
        self.arrivals.append((time.monotonic(), msg))

    def force_since(self, since):
        """Mean force (N) of the wrenches that arrived after ``since`` (time.monotonic())."""
        w = [m for t, m in self.arrivals if t >= since]
        assert len(w) > 10, f"{len(w)} wrenches since then"
        return np.array([[m.wrench.force.x, m.wrench.force.y, m.wrench.force.z] for m in w]).mean(0)

    def until(self, cond, timeout=20):
        return spin_until(self.node, cond, timeout)

    def drive(self, seconds, f=(0.0, 0.0, G), omega=(0.0, 0.0, 0.0), rate=100.0, ramp_s=0.0):
        """Publish the IMU reading (f, ω) at ``rate`` Hz for ``seconds``, spinning meanwhile;
        f's horizontal part grows from 0 over ``ramp_s`` s (a robot speeding up smoothly
        excites little sloshing)."""
        msg = Imu()
        msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = omega
        start = time.monotonic()
        while time.monotonic() < start + seconds:
            share = min(1.0, (time.monotonic() - start) / ramp_s) if ramp_s > 0 else 1.0
            msg.linear_acceleration.x, msg.linear_acceleration.y = share * f[0], share * f[1]
            msg.linear_acceleration.z = f[2]
            msg.header.stamp = self.node.get_clock().now().to_msg()
            self.imu.publish(msg)
            spin_until(self.node, lambda: False, 1.0 / rate)

    def mean_force(self, last):
        """Mean force (N) of the last ``last`` wrenches."""
        w = self.wrenches[-last:]
        return np.array([[m.wrench.force.x, m.wrench.force.y, m.wrench.force.z] for m in w]).mean(0)

    def cloud(self):
        self.clouds.clear()
        assert self.until(lambda: self.clouds, 10)
        points, names = decode_cloud(self.clouds[-1])
        return points, names

    def reset(self):
        assert call(self.node, self.reset_client, Trigger.Request()).success


@pytest.fixture(scope="module")
def robot(ros):
    proc = start("tank", "-p", f"scene:={ROOT / 'test' / 'scenes' / 'spin_3d_water.yaml'}",
                 "-p", "point_fields:=[velocity,id]", "-p", "command_timeout:=0.5",
                 "-p", f"imu_position:=[{TANK[0] / 2},{TANK[1] / 2},0.0]", "-p", "surface_rate_hz:=0.0")
    probe = RobotProbe("robot_probe")
    try:
        assert probe.until(lambda: len(probe.wrenches) > 30, 180), "no wrench within 180 s:\n" + output(proc)
        yield proc, probe
    finally:  # a failed start too: no tank left running for the next module
        probe.node.destroy_node()
        assert stop(proc) == 0, output(proc)


def test_the_wrench_at_rest_is_the_weight(robot):
    proc, probe = robot
    probe.reset()
    points, names = probe.cloud()
    assert len(points) == PARTICLES and names == ["x", "y", "z", "vx", "vy", "vz", "id"]
    ids = points[:, names.index("id")].view(np.uint32)
    assert sorted(ids.tolist()) == list(range(PARTICLES))  # each particle once, by its identity
    probe.wrenches.clear()
    assert probe.until(lambda: len(probe.wrenches) >= 60, 10)
    msg = probe.wrenches[-1]
    assert msg.header.frame_id == "tank"
    force = probe.mean_force(60)
    assert np.linalg.norm(force - (0, 0, -MASS * G)) < 0.01 * MASS * G, force
    torque = np.array([[m.wrench.torque.x, m.wrench.torque.y, m.wrench.torque.z] for m in probe.wrenches[-60:]]).mean(0)
    weight_torque = np.cross(probe.cloud()[0][:, :3].mean(0), (0, 0, -MASS * G))
    assert np.linalg.norm(torque - weight_torque) < 0.01 * np.linalg.norm(weight_torque), torque


def test_an_accelerating_tank_tilts_the_water_and_pushes_back(robot):
    """An IMU reading f = (3, 0, g), reached over 1.5 s (two sloshing periods of this tank):
    the tank accelerates along +x, the water leans to −x and the tank carries −M·3 N along x
    besides the weight (mean over the last 2 s of 5)."""
    proc, probe = robot
    probe.reset()
    x_before = probe.cloud()[0][:, 0].mean()
    probe.drive(3.0, f=(3.0, 0.0, G), ramp_s=1.5)
    since = time.monotonic()
    probe.drive(2.0, f=(3.0, 0.0, G))
    force = probe.force_since(since)
    assert force[0] == pytest.approx(-3.0 * MASS, rel=0.1), force
    assert force[2] == pytest.approx(-MASS * G, rel=0.03), force
    points, _ = probe.cloud()
    assert points[:, 0].mean() < x_before - 0.01
    # no IMU for command_timeout: the scene's gravity again, the water levels out
    spin_until(probe.node, lambda: False, 3.0)
    assert abs(probe.mean_force(60)[0]) < 0.5 * MASS


def test_a_spinning_tank_spins_the_water_up(robot):
    """ω = 2 rad/s about the vertical through the IMU (the tank's centre): the water, at rest in
    the room, turns against ω in the tank frame at first, then the tank takes it along."""
    proc, probe = robot
    probe.reset()
    centre = np.array([TANK[0] / 2, TANK[1] / 2, 0.0])

    def relative_spin():
        p, names = probe.cloud()
        r, v = p[:, :3] - centre, p[:, [names.index(k) for k in ("vx", "vy", "vz")]]
        return (r[:, 0] * v[:, 1] - r[:, 1] * v[:, 0]).sum() / (r[:, 0] ** 2 + r[:, 1] ** 2).sum()

    probe.drive(0.1, omega=(0.0, 0.0, 2.0))
    early = relative_spin()  # rad/s: the mean angular velocity relative to the tank
    assert -2.0 < early < -0.4
    probe.drive(4.0, omega=(0.0, 0.0, 2.0))
    later = relative_spin()  # after ~4 s (−0.12 rad/s in the solver alone after 3 s)
    assert early < later and abs(later) < 0.6 * abs(early)  # spun up towards the tank's ω


def test_a_robots_imu_bag_replayed_onto_the_tank_shakes_it(robot, tmp_path):
    """A bag of a robot's /imu (here: 3 s accelerating at 3 m/s² along x, 100 Hz), replayed
    in a loop with ``replay`` and remapped onto /tank/imu, loads the tank as live readings do."""
    proc, probe = robot
    probe.reset()
    bag = tmp_path / "robot.mcap"
    writer = BagWriter(str(bag), "zstd")
    writer.add_topic("/imu", "sensor_msgs/msg/Imu")
    msg = Imu()
    msg.linear_acceleration.x, msg.linear_acceleration.z = 3.0, G
    start_ns = time.time_ns()
    for k in range(300):
        stamp = start_ns + k * 10_000_000
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        writer.write("/imu", serialize_message(msg), stamp)
    writer.close()
    replay = subprocess.Popen([executable("replay"), str(bag), "--loop", "--ros-args", "-r", "/imu:=/tank/imu"],
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        # once the load has answered (the replay's start-up takes a second or two), 1 s of it
        assert probe.until(lambda: len(probe.wrenches) > 30 and probe.mean_force(30)[0] < -1.5 * MASS, 30)
        since = time.monotonic() + 1.0
        spin_until(probe.node, lambda: False, 2.0)
        force = probe.force_since(since)
    finally:
        replay.send_signal(signal.SIGINT)
        out = replay.communicate(timeout=20)[0]
    assert replay.returncode == 0 and "replayed" in out, out
    assert force[0] == pytest.approx(-3.0 * MASS, rel=0.1), force


def test_bad_imu_readings_are_refused_and_change_nothing(robot):
    proc, probe = robot
    probe.reset()
    refusals = output(proc).count("imu refused")
    probe.drive(0.3, f=(float("nan"), 0.0, G))
    probe.drive(0.3, f=(2000.0, 0.0, 0.0))
    probe.drive(0.3, omega=(0.0, 0.0, 150.0))
    assert probe.until(lambda: output(proc).count("imu refused") >= refusals + 2, 5)
    # rate-limited: one warning per kind of refusal, not one per message (90 were sent)
    assert output(proc).count("imu refused") <= refusals + 3
    probe.wrenches.clear()
    assert probe.until(lambda: len(probe.wrenches) >= 30, 10)
    force = probe.mean_force(30)
    assert np.linalg.norm(force - (0, 0, -MASS * G)) < 0.03 * MASS * G, force


def test_the_surface_encloses_the_water(ros):
    """~/surface on the settled water at rest (hydrostatic_3d_water, DFSPH): triangles, inside
    the tank box, closed, and enclosing N m/ρ₀ within 5 %."""
    scene = load_scene("hydrostatic_3d_water")
    # a namespace of its own: the module's tank is still on /tank
    proc = start("tank", "-p", "scene:=hydrostatic_3d_water", "-p", "surface_rate_hz:=5.0", "-r", "__ns:=/surface")
    probe = RobotProbe("surface_probe", "/surface/tank")
    try:
        assert probe.until(lambda: len(probe.surfaces) >= 3, 180), output(proc)
        cloud, _ = probe.cloud()
        msg = probe.surfaces[-1]
        assert msg.type == Marker.TRIANGLE_LIST and msg.header.frame_id == "tank" and msg.ns == "water_surface"
        corners = np.array([[p.x, p.y, p.z] for p in msg.points])
        assert len(corners) % 3 == 0 and len(corners) > 300
        assert (corners >= -1e-9).all() and (corners <= np.array(scene.tank_size) + 1e-9).all()
        vertices, index = np.unique(corners.round(9), axis=0, return_inverse=True)
        triangles = index.reshape(-1, 3)
        assert open_edges(triangles) == 0
        water = len(cloud) * scene.fluid.particle_mass / scene.fluid.rest_density
        assert enclosed_volume(vertices, triangles) == pytest.approx(water, rel=0.05)
    finally:
        probe.node.destroy_node()
        assert stop(proc) == 0, output(proc)


def test_the_surface_keeps_coming_when_the_solver_is_behind(ros):
    """The water dam break at its 4536 particles runs behind real time on 2 cores (factor
    ~0.7): the solver leaves no idle CPU, and the idle-priority worker made 0.2 meshes a
    second. A mesh kept waiting half a second now makes the solver thread wait for it."""
    proc = start("tank", "-p", "scene:=dam_break_3d_water", "-p", "surface_rate_hz:=10.0", "-r", "__ns:=/behind")
    probe = RobotProbe("behind_probe", "/behind/tank")
    try:
        # two meshes first: with a cold Numba cache the solver thread still compiles (holding
        # Python's lock) after the first, and a fresh clone's CI saw 2 meshes in the next 5 s
        assert probe.until(lambda: len(probe.surfaces) >= 2, 180), output(proc)
        probe.surfaces.clear()
        probe.until(lambda: False, 10.0)
        # measured 1.8 a second; the starved worker this guards against made 0.2
        assert len(probe.surfaces) >= 5, f"{len(probe.surfaces)} meshes in 10 s"
    finally:
        probe.node.destroy_node()
        assert stop(proc) == 0, output(proc)


# what each RViz display of rviz/tank.rviz subscribes to (rviz_default_plugins)
RVIZ_DISPLAY_TYPES = {"rviz_default_plugins/PointCloud2": "sensor_msgs/msg/PointCloud2",
                      "rviz_default_plugins/Marker": "visualization_msgs/msg/Marker",
                      "rviz_default_plugins/Wrench": "geometry_msgs/msg/WrenchStamped"}


def _launch_nodes(path):
    """(package, executable, parameter names) of each launch_ros ``Node(...)`` in a launch file,
    read from its syntax tree (``launch`` is not on PyPI, so the file cannot be run here)."""
    import ast
    nodes = []
    for call_ in ast.walk(ast.parse(path.read_text())):
        if isinstance(call_, ast.Call) and getattr(call_.func, "id", None) == "Node":
            kw = {k.arg: k.value for k in call_.keywords}
            names = [key.value for d in ast.walk(kw["parameters"]) if isinstance(d, ast.Dict)
                     for key in d.keys] if "parameters" in kw else []
            nodes.append((kw["package"].value, kw["executable"].value, names))
    return nodes


def _launch_defaults(path):
    """{name: default_value} of each ``DeclareLaunchArgument`` in a launch file."""
    import ast
    return {call_.args[0].value: {k.arg: k.value for k in call_.keywords}["default_value"].value
            for call_ in ast.walk(ast.parse(path.read_text()))
            if isinstance(call_, ast.Call) and getattr(call_.func, "id", None) == "DeclareLaunchArgument"
            and isinstance({k.arg: k.value for k in call_.keywords}.get("default_value"), ast.Constant)}


def test_the_rviz_layout_and_the_launch_file_fit_the_node(robot):
    """rviz/tank.rviz shows topics the running tank publishes, with the types its displays
    take, in the tank's frame; launch/tank.launch.py starts an installed executable with
    parameters the node declares, and the files it names are installed."""
    import yaml
    from rcl_interfaces.srv import ListParameters
    _, probe = robot
    layout = yaml.safe_load((ROOT / "rviz" / "tank.rviz").read_text())["Visualization Manager"]
    wanted = {d["Topic"]["Value"]: RVIZ_DISPLAY_TYPES[d["Class"]] for d in layout["Displays"] if "Topic" in d}
    assert set(wanted) == {"/tank/particles", "/tank/tank_marker", "/tank/surface", "/tank/wrench"}
    assert probe.until(lambda: set(wanted) <= dict(probe.node.get_topic_names_and_types()).keys(), 10)
    published = dict(probe.node.get_topic_names_and_types())
    for topic, kind in wanted.items():
        assert kind in published[topic], (topic, published[topic])
    assert layout["Global Options"]["Fixed Frame"] == "tank"
    cloud = next(d for d in layout["Displays"] if d["Class"].endswith("PointCloud2"))
    defaults = yaml.safe_load((ROOT / "config" / "tank.yaml").read_text())["/tank"]["ros__parameters"]
    assert cloud["Channel Name"] in defaults["point_fields"]

    declared = call(probe.node, probe.node.create_client(ListParameters, "/tank/list_parameters"),
                    ListParameters.Request()).result.names
    nodes = _launch_nodes(ROOT / "launch" / "tank.launch.py")
    ours = [n for n in nodes if n[0] == "sph_ros"]
    assert [n[1] for n in ours] == ["tank"] and executable("tank")
    assert ours[0][2] and set(ours[0][2]) <= set(declared), (ours[0][2], declared)
    # the launch file passes its own scene argument: its default is the node's
    from sph_ros.scene import DEFAULT_SCENE
    assert _launch_defaults(ROOT / "launch" / "tank.launch.py")["scene"] == defaults["scene"] == DEFAULT_SCENE
    share = ROOT / "install" / "sph_ros" / "share" / "sph_ros"
    for installed in ("config/tank.yaml", "rviz/tank.rviz", "launch/tank.launch.py"):
        assert (share / installed).is_file(), installed
