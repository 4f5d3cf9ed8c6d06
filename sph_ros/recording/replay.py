"""Replay a rosbag2 MCAP bag: republish its topics with their timing and QoS, or convert it
to a Rerun recording.

    replay BAG.mcap [--rate 2] [--loop] [--topics /tank/particles /tank/push] [--start-offset 3]
    replay BAG.mcap --rerun out.rrd
    replay ROBOT.mcap --topics /imu --ros-args -r /imu:=/tank/imu   # a robot's IMU into the tank

Works on any rosbag2 MCAP whose types are installed (our own bags or others').
A corrupt or truncated bag is a clear error that points to ``recover``.
"""
from __future__ import annotations

import argparse
import sys
import time

from ..signals import install_stop_handlers
from .bag import Bag, BagError


def to_rerun(bag, out, topics=None):
    """Write the bag's point clouds (and commands as events) to an .rrd; returns clouds written."""
    import numpy as np
    from rclpy.serialization import deserialize_message

    from .msgdefs import message_class
    from .rerun_log import RerunLogger

    clouds = [t for t, info in bag.topics.items() if info.type_name == "sensor_msgs/msg/PointCloud2"
              and (not topics or t in topics)]
    if not clouds:
        raise BagError(f"{bag.path} holds no sensor_msgs/msg/PointCloud2 topic to convert")
    classes = {t: message_class(info.type_name) for t, info in bag.topics.items()}
    marker_size = None
    for topic, _, data in bag.messages(topics=[t for t, i in bag.topics.items()
                                               if i.type_name == "visualization_msgs/msg/Marker"]):
        marker = deserialize_message(data, classes[topic])
        pts = np.array([[p.x, p.y, p.z] for p in marker.points]) if marker.points else None
        if pts is not None:
            marker_size = pts.max(0)
        break
    logger = None
    count, t0 = 0, None
    for topic, log_time, data in bag.messages():
        if t0 is None:
            t0 = log_time
        info = bag.topics[topic]
        if info.type_name == "sensor_msgs/msg/PointCloud2" and topic in clouds:
            msg = deserialize_message(data, classes[topic])
            xyz, extra = decode_xyz(msg)
            if logger is None:
                size = marker_size if marker_size is not None else xyz.max(0)
                logger = RerunLogger(str(out), size, particle_radius(xyz))
            logger.log_particles((log_time - t0) * 1e-9, log_time, xyz, extra)
            count += 1
        elif logger is not None and info.type_name in ("geometry_msgs/msg/Twist", "geometry_msgs/msg/Point"):
            logger.log_event((log_time - t0) * 1e-9, log_time, f"{topic}: {deserialize_message(data, classes[topic])}")
    if logger is not None:
        logger.close()
    return count


def decode_xyz(msg):
    """(n, 3) float positions and an optional colour field ('speed' or 'density') of a cloud."""
    import numpy as np
    n = msg.width * msg.height
    raw = np.frombuffer(bytes(msg.data), np.uint8).reshape(n, msg.point_step)
    dtype = np.dtype("<f4") if not msg.is_bigendian else np.dtype(">f4")
    fields = {f.name: f.offset for f in msg.fields if f.datatype == 7}  # FLOAT32

    def column(name):
        o = fields[name]
        return raw[:, o:o + 4].copy().view(dtype).ravel().astype(float)
    xyz = np.stack([column(k) for k in "xyz"], 1)
    extra = next((column(k) for k in ("speed", "density", "pressure") if k in fields), None)
    return xyz, extra


def particle_radius(xyz):
    """Half the median nearest-neighbour spacing of a sample (a bag need not be ours)."""
    import numpy as np
    sample = xyz[:: max(1, len(xyz) // 500)]
    if len(sample) < 2:
        return 0.01
    d = np.sqrt(((sample[:, None, :] - sample[None, :, :]) ** 2).sum(-1))
    np.fill_diagonal(d, np.inf)
    return float(np.median(d.min(1)) / 2)


def republish(bag, rate=1.0, loop=False, topics=None, start_offset=0.0, stop=None):
    """Publish the bag's messages with their recorded spacing divided by ``rate``."""
    import rclpy
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    from .msgdefs import message_class

    chosen = [t for t in bag.topics if not topics or t in topics]
    missing = [t for t in (topics or []) if t not in bag.topics]
    if missing:
        raise BagError(f"{bag.path} has no topic(s) {missing}; it has {sorted(bag.topics)}")
    node = Node("replay")
    publishers = {}
    for t in chosen:
        info = bag.topics[t]
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=max(1, info.qos.depth),
            reliability=(ReliabilityPolicy.BEST_EFFORT if info.qos.reliability == "best_effort"
                         else ReliabilityPolicy.RELIABLE),
            durability=(DurabilityPolicy.TRANSIENT_LOCAL if info.qos.durability == "transient_local"
                        else DurabilityPolicy.VOLATILE))
        publishers[t] = node.create_publisher(message_class(info.type_name), t, qos)
    sent = 0
    try:
        while True:
            first, wall0 = None, None
            for topic, log_time, data in bag.messages(topics=chosen):
                if first is None:
                    first = log_time + int(start_offset * 1e9)
                if log_time < first:
                    continue
                if wall0 is None:
                    wall0 = time.monotonic()
                due = wall0 + (log_time - first) * 1e-9 / rate
                while not (stop and stop()):
                    wait = due - time.monotonic()
                    if wait <= 0:
                        break
                    rclpy.spin_once(node, timeout_sec=min(wait, 0.05))
                if stop and stop():
                    return sent
                publishers[topic].publish(data)  # the recorded CDR bytes, as ros2 bag play does
                sent += 1
            if not loop:
                return sent
    finally:
        node.destroy_node()


def main(argv=None):
    stop = install_stop_handlers()
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("bag", help="a rosbag2 .mcap file")
    p.add_argument("--rate", type=float, default=1.0, help="speed factor (2 = twice as fast)")
    p.add_argument("--loop", action="store_true", help="start again at the end")
    p.add_argument("--topics", nargs="+", help="only these topics")
    p.add_argument("--start-offset", type=float, default=0.0, help="skip this many seconds")
    p.add_argument("--rerun", metavar="OUT.rrd", help="convert to a Rerun recording instead of publishing")
    argv = sys.argv[1:] if argv is None else list(argv)
    # --ros-args (remapping, as for any ROS executable) go to rclpy, the rest to argparse
    from rclpy.utilities import remove_ros_args
    args = p.parse_args(remove_ros_args(["replay", *argv])[1:])
    if not (args.rate > 0):
        p.error("--rate must be > 0")
    try:
        bag = Bag(args.bag)
        if args.rerun:
            n = to_rerun(bag, args.rerun, args.topics)
            print(f"wrote {n} point clouds to {args.rerun}")
            return 0
        import rclpy
        from rclpy.signals import SignalHandlerOptions
        rclpy.init(args=["replay", *argv], signal_handler_options=SignalHandlerOptions.NO)
        try:
            n = republish(bag, args.rate, args.loop, args.topics, args.start_offset, stop=lambda: bool(stop))
        finally:
            rclpy.try_shutdown()
        print(f"replayed {n} messages from {args.bag}")
        return 0
    except BagError as exc:
        print(f"replay: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
