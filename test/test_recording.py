"""Recording: bags that independent readers agree on, Rerun files, recovery, replay, failures."""
import os
import signal
import subprocess
import threading
import time

import numpy as np
import pytest
import yaml

from rosgraph import ROOT, executable, output, spin_until, start, stop


from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import Point, Twist  # noqa: E402
from mcap.reader import make_reader  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
from rosbags.highlevel import AnyReader  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402

from sph_ros.recording.bag import Bag, BagError, BagWriter, Qos, recover  # noqa: E402
from sph_ros.ros.messages import decode_cloud  # noqa: E402
from sph_ros.ros.recorder import Recorder  # noqa: E402

SCENE = str(ROOT / "test" / "scenes" / "calm_tank.yaml")
RERUN = str(ROOT / ".venv" / "bin" / "rerun")
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def rosbags_messages(path, msgtype):
    with AnyReader([path], default_typestore=TYPESTORE) as reader:
        conns = [c for c in reader.connections if c.msgtype == msgtype]
        return [(c.topic, t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages(connections=conns)]


def mcap_messages(path, msgtype):
    """The plain mcap reader plus rclpy's deserialiser: for types where rosbags refuses the
    8 trailing padding bytes Fast-CDR leaves after some messages (ParameterEvent here)."""
    from rclpy.serialization import deserialize_message
    from sph_ros.recording.msgdefs import message_class
    with open(path, "rb") as f:
        return [(ch.topic, m.log_time, deserialize_message(m.data, message_class(msgtype)))
                for sc, ch, m in make_reader(f).iter_messages() if sc.name == msgtype]


def cloud_xyz(msg):
    raw = np.frombuffer(bytes(msg.data), np.uint8).reshape(-1, msg.point_step)
    off = {f.name: f.offset for f in msg.fields}
    return np.stack([raw[:, off[k]:off[k] + 4].copy().view("<f4").ravel() for k in "xyz"], 1)


def stamp_ns(header):
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def rrd_entities(path):
    import rerun.chunk as rc
    return {chunk.entity_path for chunk in rc.RrdReader(str(path)).stream()}


def rrd_points(path):
    """ros_time (ns) -> (n, 3) positions logged to /tank/particles, read back from the .rrd."""
    import rerun.chunk as rc
    out = {}
    for chunk in rc.RrdReader(str(path)).stream():
        if chunk.entity_path != "/tank/particles":
            continue
        batch = chunk.to_record_batch()
        times, positions = batch.column("ros_time"), batch.column("Points3D:positions")
        for t, p in zip(times, positions):
            out[t.value] = np.asarray(p.values.flatten()).reshape(-1, 3)
    return out


def run_cli(*args):
    return subprocess.run([RERUN, *args], capture_output=True, text=True, timeout=120)


# ------------------------------------------------------------------ no graph
def test_no_rerun_segment_is_left_empty(tmp_path):
    """With segments far shorter than a writer's start-up each call gets a segment of its
    own, and each keeps its cloud. Before: the first, whose start-up the constructor waits
    for, was cut before its first cloud and left empty; and a segment cut while its writer
    was still starting lost all it had (the parent dropped the queue, whose semaphore the
    spawned writer then could not open). On a busy machine the long-file test's 0.5 s
    segments met the first."""
    from sph_ros.recording.rrd_segments import RrdSegments
    log = RrdSegments(str(tmp_path / "tank.rrd"), (1.2, 0.5, 0.7), 0.01, segment_s=1e-6)
    positions = np.random.default_rng(1).random((20, 3))
    stamps = [1_000_000_000 + i * 16_666_667 for i in range(4)]
    for i, stamp in enumerate(stamps):
        log.log_particles(i / 60, stamp, positions + i, positions[:, 0])
    log.close()
    assert len(log.segments) == len(stamps)
    for segment, stamp in zip(log.segments, stamps):
        assert list(rrd_points(segment)) == [stamp], segment


def test_a_long_rerun_file_is_cut_into_segments_that_lose_nothing(tmp_path):
    """A long .rrd recording is cut into segments, each written by a process of its own (the
    SDK's memory for a file goes back to the system when its segment closes). Every logged
    cloud is in exactly one segment; each segment verifies and has the tank."""
    from sph_ros.recording.rrd_segments import RrdSegments
    log = RrdSegments(str(tmp_path / "tank.rrd"), (1.2, 0.5, 0.7), 0.01, segment_s=0.5)
    positions = np.random.default_rng(0).random((50, 3))
    stamps, writers = [], {}
    for i in range(60):
        stamps.append(1_000_000_000 + i * 16_666_667)
        log.log_particles(i / 60, stamps[-1], positions + i, positions[:, 0])
        writers[log.segments[-1]] = log.writer_pid  # after each call: any of them may open a segment
        log.log_series(i / 60, stamps[-1], {"kinetic_energy_j": float(i)})
        writers[log.segments[-1]] = log.writer_pid
        time.sleep(0.025)
    log.close()
    assert len(log.segments) >= 3 and log.segments[0] == str(tmp_path / "tank.rrd")
    assert log.segments[1] == str(tmp_path / "tank.001.rrd")
    assert sorted(writers) == sorted(log.segments) and os.getpid() not in writers.values()
    assert len(set(writers.values())) == len(writers)  # a process per segment
    assert sorted(os.listdir(tmp_path)) == sorted(os.path.basename(p) for p in log.segments)  # no spare file
    seen = []
    for segment in log.segments:
        assert run_cli("rrd", "verify", segment).returncode == 0, segment
        assert "/tank/walls" in rrd_entities(segment)
        points = rrd_points(segment)
        seen += list(points)
        for stamp, xyz in points.items():
            np.testing.assert_allclose(xyz, positions + stamps.index(stamp), rtol=1e-6)
    assert sorted(seen) == stamps


def test_rerun_segments_off_keeps_one_file(tmp_path):
    from sph_ros.recording.rrd_segments import RrdSegments
    log = RrdSegments(str(tmp_path / "tank.rrd"), (1.2, 0.5, 0.7), 0.01, segment_s=0)
    for i in range(5):
        log.log_series(i / 60, i, {"kinetic_energy_j": float(i)})
        time.sleep(0.02)
    log.close()
    assert log.segments == [str(tmp_path / "tank.rrd")] and sorted(os.listdir(tmp_path)) == ["tank.rrd"]


def test_an_rrd_that_cannot_be_written_is_a_clear_error(tmp_path):
    from sph_ros.recording.rrd_segments import RrdSegments
    with pytest.raises(OSError, match="no/such"):
        RrdSegments(str(tmp_path / "no" / "such" / "tank.rrd"), (1.2, 0.5, 0.7), 0.01)


def test_writer_round_trip_with_independent_readers(tmp_path):
    from sph_ros.ros.messages import point_cloud
    from std_msgs.msg import Header
    path = tmp_path / "unit.mcap"
    bag = BagWriter(path, chunk_size=64 * 1024)
    bag.add_topic("/tank/particles", "sensor_msgs/msg/PointCloud2", Qos("best_effort", depth=2))
    bag.add_topic("/tank/push", "geometry_msgs/msg/Twist")
    rng = np.random.default_rng(0)
    sent = []
    for k in range(30):
        xyz = rng.uniform(0, 1, (500, 3)).astype(np.float32)
        header = Header(frame_id="tank")
        header.stamp.sec, header.stamp.nanosec = 100 + k, 5
        msg = point_cloud({"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2]}, header)
        assert bag.write("/tank/particles", serialize_message(msg), 10**9 * (100 + k))
        sent.append(xyz)
    twist = Twist()
    twist.linear.x = 2.5
    bag.write("/tank/push", serialize_message(twist), 10**9 * 101)
    bag.close()
    got = rosbags_messages(path, "sensor_msgs/msg/PointCloud2")
    assert len(got) == 30
    for (topic, t, msg), xyz in zip(got, sent):
        np.testing.assert_array_equal(cloud_xyz(msg), xyz)
    assert rosbags_messages(path, "geometry_msgs/msg/Twist")[0][2].linear.x == 2.5
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary.statistics.message_count == 31 and summary.statistics.chunk_count > 1
        for channel in summary.channels.values():
            assert channel.message_encoding == "cdr"
            assert summary.schemas[channel.schema_id].encoding == "ros2msg"
            assert channel.metadata["topic_type_hash"].startswith("RIHS01_")
            assert yaml.safe_load(channel.metadata["offered_qos_profiles"])[0]["history"] == "keep_last"
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    info = yaml.safe_load(meta["rosbag2"]["serialized_metadata"])["rosbag2_bagfile_information"]
    assert info["message_count"] == 31 and info["storage_identifier"] == "mcap" and info["ros_distro"] == "jazzy"
    assert {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]} == {
        "/tank/particles": 30, "/tank/push": 1}
    assert Bag(path).topics["/tank/particles"].qos.reliability == "best_effort"
    check = run_cli("mcap", "check", str(path))
    assert check.returncode == 0, check.stdout + check.stderr


def test_truncated_bag_is_a_clear_error_and_recovers(tmp_path):
    path = tmp_path / "full.mcap"
    bag = BagWriter(path, chunk_size=4096)
    bag.add_topic("/tank/push", "geometry_msgs/msg/Twist")
    for k in range(400):
        m = Twist()
        m.linear.x = float(k)
        bag.write("/tank/push", serialize_message(m), 10**9 + k * 10**6)
    bag.close()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size * 2 // 3])
    with pytest.raises(BagError, match="recover"):
        list(Bag(cut).messages())
    count, clean = recover(cut, tmp_path / "saved.mcap")
    assert not clean and 100 < count < 400
    values = [m.linear.x for _, _, m in rosbags_messages(tmp_path / "saved.mcap", "geometry_msgs/msg/Twist")]
    assert values == [float(k) for k in range(count)]  # a prefix, in order, nothing invented


def test_full_disk_and_unwritable_path_stop_recording_cleanly(tmp_path):
    full = BagWriter("/dev/full")
    full.add_topic("/tank/push", "geometry_msgs/msg/Twist")
    payload = serialize_message(Twist())
    results = [full.write("/tank/push", payload * 1, 10**9 + k) for k in range(20000)]
    full.close()
    assert not all(results) and full.error and "disk is full" in full.error
    nowhere = BagWriter(tmp_path / "no" / "such" / "dir.mcap")
    assert nowhere.error and "No such file" in nowhere.error
    assert nowhere.write("/x", b"", 0) is False


# ------------------------------------------------------------- a real run
class Probe:
    def __init__(self, name):
        self.node = Node(name)
        self.clouds = []
        self.node.create_subscription(PointCloud2, "/tank/particles", self.clouds.append, 50)
        self.push = self.node.create_publisher(Twist, "/tank/push", 10)
        self.droplet = self.node.create_publisher(Point, "/tank/droplet", 10)
        self.params = self.node.create_client(SetParameters, "/tank/set_parameters")


@pytest.fixture(scope="module")
def recorded(ros, tmp_path_factory):
    d = tmp_path_factory.mktemp("run")
    bag, rrd = d / "tank.mcap", d / "tank.rrd"
    proc = start("tank", "-p", f"scene:={SCENE}", "-p", f"mcap_path:={bag}", "-p", f"rerun:={rrd}",
                 "-p", "rerun_decimation:=1")
    probe = Probe("recording_probe")
    assert spin_until(probe.node, lambda: len(probe.clouds) > 5, 120), output(proc)
    m = Twist()
    m.linear.x = 3.0
    probe.push.publish(m)
    probe.droplet.publish(Point(x=0.3, y=0.15, z=0.3))
    assert probe.params.wait_for_service(10)
    future = probe.params.call_async(SetParameters.Request(
        parameters=[Parameter("viscosity", Parameter.Type.DOUBLE, 5.0).to_parameter_msg()]))
    assert spin_until(probe.node, future.done, 10) and future.result().results[0].successful
    assert spin_until(probe.node, lambda: len(probe.clouds) > 150, 60)
    rc = stop(proc)
    probe.node.destroy_node()
    assert rc == 0, output(proc)
    return bag, rrd, probe.clouds, output(proc)


def test_bag_holds_what_was_published(recorded):
    bag, _, received, log = recorded
    clouds = rosbags_messages(bag, "sensor_msgs/msg/PointCloud2")
    assert len(clouds) >= 150
    by_stamp = {stamp_ns(m.header): cloud_xyz(m) for _, _, m in clouds}
    matched = 0
    for msg in received:  # each cloud a subscriber got is in the bag with the same values
        xyz, names = decode_cloud(msg)
        key = stamp_ns(msg.header)
        if key in by_stamp:
            np.testing.assert_array_equal(by_stamp[key], xyz[:, :3])
            matched += 1
    assert matched >= 0.9 * len(received)
    times = [t for _, t, _ in clouds]
    assert times == sorted(times) and (times[-1] - times[0]) / 1e9 > 1.0
    pushes = rosbags_messages(bag, "geometry_msgs/msg/Twist")
    assert [m.linear.x for _, _, m in pushes] == [3.0]
    drops = [(t, m) for t, _, m in rosbags_messages(bag, "geometry_msgs/msg/Point") if t == "/tank/droplet"]
    assert len(drops) == 1 and drops[0][1].x == pytest.approx(0.3)
    events = mcap_messages(bag, "rcl_interfaces/msg/ParameterEvent")
    assert any(p.name == "viscosity" and p.value.double_value == 5.0
               for _, _, e in events for p in e.changed_parameters)
    assert rosbags_messages(bag, "diagnostic_msgs/msg/DiagnosticArray")
    assert rosbags_messages(bag, "visualization_msgs/msg/Marker")[0][2].type == 5  # LINE_LIST
    assert "MCAP closed" in log


def test_bag_passes_rerun_mcap_check_and_acceptance(recorded):
    bag, rrd, _, _ = recorded
    check = run_cli("mcap", "check", str(bag))
    assert check.returncode == 0, check.stdout + check.stderr
    acceptance = ROOT.parent / "shared" / "acceptance" / "bag_check.py"
    if not acceptance.is_file():
        pytest.skip(f"the shared acceptance probe is not beside this checkout ({acceptance})")
    probe = subprocess.run([str(ROOT / ".venv" / "bin" / "python"), str(acceptance), str(bag), str(rrd), RERUN],
                           capture_output=True, text=True, timeout=300)
    assert probe.returncode == 0, probe.stdout + probe.stderr


def test_rrd_verifies_and_holds_the_logged_positions(recorded):
    bag, rrd, _, _ = recorded
    verify = run_cli("rrd", "verify", str(rrd))
    assert verify.returncode == 0, verify.stdout + verify.stderr
    points = rrd_points(rrd)
    assert len(points) > 50
    by_stamp = {stamp_ns(m.header): cloud_xyz(m) for _, _, m in rosbags_messages(bag, "sensor_msgs/msg/PointCloud2")}
    common = set(points) & set(by_stamp)
    assert len(common) > 50  # Rerun got each state the bag got, at the same ROS time
    for key in list(common)[:20]:
        np.testing.assert_array_equal(points[key], by_stamp[key])


def test_replay_republishes_in_order_with_the_recorded_spacing(recorded, ros):
    bag, _, _, _ = recorded
    recorded_times = [t for _, t, _ in rosbags_messages(bag, "sensor_msgs/msg/PointCloud2")][:120]
    got = []
    node = Node("replay_probe")
    node.create_subscription(PointCloud2, "/tank/particles", lambda m: got.append((time.monotonic(), m)), 200)
    proc = subprocess.Popen([executable("replay"), str(bag), "--topics", "/tank/particles"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert spin_until(node, lambda: len(got) >= 120, 60)
    finally:
        proc.send_signal(signal.SIGINT)
        out = proc.communicate(timeout=30)[0]
        node.destroy_node()
    assert proc.returncode == 0 and "Traceback" not in out, out
    stamps = [stamp_ns(m.header) for _, m in got]
    assert stamps == sorted(stamps)                      # in order
    arrivals = np.diff([t for t, _ in got[:120]])
    spacing = np.diff(recorded_times) * 1e-9
    assert abs(np.sum(arrivals) - np.sum(spacing[:len(arrivals)])) < 0.25 * np.sum(spacing[:len(arrivals)])


def test_replay_converts_to_rerun_and_refuses_corrupt_bags(recorded, tmp_path):
    bag, _, _, _ = recorded
    out = tmp_path / "replayed.rrd"
    done = subprocess.run([executable("replay"), str(bag), "--rerun", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    assert run_cli("rrd", "verify", str(out)).returncode == 0
    assert len(rrd_points(out)) >= 150
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(bag.read_bytes()[: bag.stat().st_size // 2])
    bad = subprocess.run([executable("replay"), str(broken)], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "recover" in bad.stderr and "Traceback" not in bad.stderr + bad.stdout


def test_killed_recording_is_recoverable(ros, tmp_path):
    bag = tmp_path / "killed.mcap"
    proc = start("tank", "-p", f"scene:={SCENE}", "-p", f"mcap_path:={bag}")
    probe = Probe("kill_probe")
    try:
        assert spin_until(probe.node, lambda: len(probe.clouds) > 200, 120), output(proc)
    finally:
        probe.node.destroy_node()
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(10)
    saved = tmp_path / "saved.mcap"
    done = subprocess.run([executable("recover"), str(bag), str(saved)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    clouds = rosbags_messages(saved, "sensor_msgs/msg/PointCloud2")
    assert len(clouds) > 50 and all(np.isfinite(cloud_xyz(m)).all() for _, _, m in clouds)
    assert run_cli("mcap", "check", str(saved)).returncode == 0


def test_full_disk_keeps_the_node_running(ros):
    proc = start("tank", "-p", f"scene:={SCENE}", "-p", "mcap_path:=/dev/full")
    probe = Probe("full_probe")
    try:
        assert spin_until(probe.node, lambda: "disk is full" in output(proc), 120), output(proc)
        probe.clouds.clear()
        assert spin_until(probe.node, lambda: len(probe.clouds) > 30, 30), "stopped publishing"
    finally:
        probe.node.destroy_node()
        assert stop(proc) == 0, output(proc)
    assert "Traceback" not in output(proc)


def test_two_tanks_in_namespaces_record_their_own_bags(ros, tmp_path):
    """Remapped names reach the bag and the diagnostics: two tanks on one graph do not collide."""
    spaces = ("robot1", "robot2")
    procs = {ns: start("tank", "-r", f"__ns:=/{ns}", "-p", f"scene:={SCENE}",
                       "-p", f"mcap_path:={tmp_path / ns}.mcap") for ns in spaces}
    node = Node("two_tanks_probe")
    clouds = {ns: [] for ns in spaces}
    names = set()
    for ns in spaces:
        node.create_subscription(PointCloud2, f"/{ns}/tank/particles", clouds[ns].append, 10)
    node.create_subscription(DiagnosticArray, "/diagnostics",
                             lambda m: names.update(st.name for st in m.status), 10)
    push = node.create_publisher(Twist, "/robot1/tank/push", 10)
    try:
        assert spin_until(node, lambda: all(len(c) > 20 for c in clouds.values()), 120), \
            output(procs["robot1"]) + output(procs["robot2"])
        m = Twist()
        m.linear.x = 2.0
        push.publish(m)
        assert spin_until(node, lambda: {"sph_ros: /robot1/tank", "sph_ros: /robot2/tank"} <= names, 10), names
        seen = len(clouds["robot1"])  # the push is recorded on receipt: give it 30 states to arrive
        assert spin_until(node, lambda: len(clouds["robot1"]) > seen + 30, 10)
    finally:
        node.destroy_node()
        codes = {ns: stop(p) for ns, p in procs.items()}
    assert codes == {"robot1": 0, "robot2": 0}
    for ns in spaces:
        bag = Bag(tmp_path / f"{ns}.mcap")
        assert {f"/{ns}/tank/particles", f"/{ns}/tank/push", f"/{ns}/tank/tank_marker"} <= set(bag.topics)
        assert not any(t.startswith("/tank/") for t in bag.topics), sorted(bag.topics)
        assert len(rosbags_messages(tmp_path / f"{ns}.mcap", "sensor_msgs/msg/PointCloud2")) > 10
    assert [m.linear.x for _, _, m in rosbags_messages(tmp_path / "robot1.mcap", "geometry_msgs/msg/Twist")] == [2.0]
    assert rosbags_messages(tmp_path / "robot2.mcap", "geometry_msgs/msg/Twist") == []


class ListLogger:
    def __init__(self):
        self.lines = []

    def info(self, text):
        self.lines.append(("info", text))

    warning = error = info


def test_recorder_closes_the_bag_on_its_own_thread(tmp_path, monkeypatch):
    """When close() stops waiting for a slow disk, the bag is still closed by the one thread
    that writes it (never under a write in progress) and stays readable."""
    closed_on = []
    write, close = BagWriter.write, BagWriter.close

    def slow_write(self, *args):
        time.sleep(0.01)
        return write(self, *args)

    def noted_close(self):
        closed_on.append(threading.current_thread().name)
        return close(self)
    monkeypatch.setattr(BagWriter, "write", slow_write)
    monkeypatch.setattr(BagWriter, "close", noted_close)
    path = tmp_path / "slow.mcap"
    recorder = Recorder(ListLogger(), mcap_path=str(path))
    recorder.add_topic("/tank/push", "geometry_msgs/msg/Twist")
    for _ in range(200):  # two seconds of writing
        recorder.message("/tank/push", serialize_message(Twist()))
    recorder.close(timeout=0.3)
    assert closed_on == ["sph_ros-recorder"]
    assert recorder.dropped > 100  # what was still queued is dropped, and counted
    assert 0 < len(mcap_messages(path, "geometry_msgs/msg/Twist")) < 100
