"""Benchmark of the running tank node, seen from another process.

    node_bench --particles 5000 20000 50000 --seconds 10

For each size it writes a scene scaled from ``--scene`` to about that many
particles, starts the installed ``tank`` executable on it, and measures from a
subscriber in this process: the achieved publish rate, the end-to-end latency
(receive time − header stamp, one machine, one clock), the node's own figures
from /diagnostics (publish time per message, step time, real-time factor) and
the node's CPU use. Prints one JSON object per size and a summary table.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil
import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2

from ..bench import scene_with_particles
from ..scene import resolve_scene_path


def scaled_scene_file(scene_name, particles, directory):
    """A scene YAML extending ``scene_name``, tank and blocks scaled to ~``particles``."""
    scene = scene_with_particles(scene_name, particles)
    axes = (0, 1, 2) if scene.dim == 3 else (0, 2)

    def pick(v):
        return [round(v[a], 9) for a in axes]
    data = {"extends": str(resolve_scene_path(scene_name)),
            "tank": {"size": pick(scene.tank_size)},
            "fluid_blocks": [{"min": pick(b.min), "max": pick(b.max)} for b in scene.blocks],
            "max_particles": scene.max_particles}
    path = Path(directory) / f"{scene.name}_{particles}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def measure(exe, scene_path, seconds, node):
    proc = subprocess.Popen([exe, "--ros-args", "-p", f"scene:={scene_path}"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT, start_new_session=True)
    arrivals, latencies, diags = [], [], []

    def on_cloud(msg):
        now = time.time()
        arrivals.append((time.monotonic(), msg.width))
        latencies.append(now - (msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec))

    qos = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)
    subs = [node.create_subscription(PointCloud2, "/tank/particles", on_cloud, qos),
            node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 10)]
    try:
        end = time.monotonic() + 300
        while not arrivals and time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
        if not arrivals:
            raise RuntimeError(f"no cloud from {exe} within 300 s")
        arrivals.clear(), latencies.clear(), diags.clear()
        cpu = psutil.Process(proc.pid)
        cpu.cpu_percent()
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            rclpy.spin_once(node, timeout_sec=0.05)
        cpu_percent = cpu.cpu_percent()
        window = time.monotonic() - t0
    finally:
        for s in subs:
            node.destroy_subscription(s)
        proc.send_signal(signal.SIGINT)
        proc.wait(30)
    values = [{kv.key: float(kv.value) for kv in d.status[0].values} for d in diags if d.status]

    def mean(key):
        return sum(v[key] for v in values) / len(values) if values else float("nan")
    lat = sorted(latencies)
    return {"particles": arrivals[-1][1] if arrivals else 0, "received_rate_hz": len(arrivals) / window,
            "latency_ms_median": 1e3 * lat[len(lat) // 2], "latency_ms_p95": 1e3 * lat[int(0.95 * len(lat))],
            "publish_ms_per_message": mean("publish_ms"), "step_ms_per_tick": mean("step_ms"),
            "realtime_factor": mean("realtime_factor"), "node_publish_rate_hz": mean("publish_rate_hz"),
            "node_cpu_percent": cpu_percent, "window_s": window}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scene", default="dam_break_3d")
    p.add_argument("--particles", type=int, nargs="+", default=[5000, 20000, 50000])
    p.add_argument("--seconds", type=float, default=10.0, help="measuring window per size")
    args = p.parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    exe = str(Path(sys.argv[0]).resolve().parent / "tank")
    if not os.access(exe, os.X_OK):
        raise SystemExit(f"{exe} not found: run node_bench from install/sph_ros/lib/sph_ros")
    rclpy.init()
    node = Node("node_bench")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.particles:
            row = {"scene": args.scene, "target_particles": n,
                   **measure(exe, scaled_scene_file(args.scene, n, tmp), args.seconds, node)}
            print(json.dumps(row), flush=True)
            rows.append(row)
    node.destroy_node()
    rclpy.try_shutdown()
    print(f"{'particles':>9} {'rate Hz':>8} {'publish ms':>10} {'latency ms':>10} {'p95 ms':>7} "
          f"{'RTF':>5} {'CPU %':>6}")
    for r in rows:
        print(f"{r['particles']:9d} {r['received_rate_hz']:8.1f} {r['publish_ms_per_message']:10.2f} "
              f"{r['latency_ms_median']:10.2f} {r['latency_ms_p95']:7.2f} {r['realtime_factor']:5.2f} "
              f"{r['node_cpu_percent']:6.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
