"""Solver state to ROS messages: the particle cloud, the tank marker, diagnostics.

Plain functions of numpy arrays and scalars, so they are tested without a graph.
"""
from __future__ import annotations

import array

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point
from sensor_msgs.msg import PointCloud2, PointField
from visualization_msgs.msg import Marker

# Optional per-particle fields a user may select, each as (PointCloud2 names, unit).
POINT_FIELDS = {
    "density": (("density",), "kg/m³"),
    "pressure": (("pressure",), "Pa"),
    "speed": (("speed",), "m/s"),
    "velocity": (("vx", "vy", "vz"), "m/s"),
}


def check_point_fields(names):
    """Raise ValueError naming any unknown optional field."""
    unknown = [n for n in names if n not in POINT_FIELDS]
    if unknown:
        raise ValueError(f"unknown point field(s) {unknown}; choose from {sorted(POINT_FIELDS)}")
    if len(set(names)) != len(names):
        raise ValueError(f"point fields repeat: {list(names)}")


def cloud_columns(solver, names):
    """float32 columns x, y, z and the selected optional fields; only those are computed."""
    columns = {"x": solver.positions[:, 0], "y": solver.positions[:, 1], "z": solver.positions[:, 2]}
    for name in names:
        if name == "density":
            columns["density"] = solver.densities
        elif name == "pressure":
            columns["pressure"] = solver.pressures
        elif name == "speed":
            columns["speed"] = np.linalg.norm(solver.velocities, axis=1)
        elif name == "velocity":
            for k, axis in enumerate(("vx", "vy", "vz")):
                columns[axis] = solver.velocities[:, k]
    return columns


def point_cloud(columns, header):
    """PointCloud2 of float32 fields in the order given, dense, little-endian."""
    names = list(columns)
    n = len(columns["x"])
    packed = np.empty((n, len(names)), np.float32)
    for k, name in enumerate(names):
        packed[:, k] = columns[name]
    msg = PointCloud2()
    msg.header = header
    msg.height, msg.width = 1, n
    msg.fields = [PointField(name=name, offset=4 * k, datatype=PointField.FLOAT32, count=1)
                  for k, name in enumerate(names)]
    msg.is_bigendian = False
    msg.point_step = 4 * len(names)
    msg.row_step = msg.point_step * n
    msg.is_dense = True
    # array.array is rclpy's fast path for uint8[]; numpy or memoryview assignment copies per element
    msg.data = array.array("B", packed.tobytes())
    return msg


def decode_cloud(msg):
    """(n, k) float32 array of a cloud from ``point_cloud`` and its field names (for tests/tools)."""
    names = [f.name for f in msg.fields]
    raw = np.frombuffer(bytes(msg.data), np.float32).reshape(msg.width * msg.height, len(names))
    return raw, names


def tank_marker(tank_size, header, dim):
    """The tank's edges as a LINE_LIST (2D: the rectangle in the x–z plane)."""
    lx, ly, lz = tank_size
    m = Marker()
    m.header = header
    m.ns, m.id = "tank", 0
    m.type, m.action = Marker.LINE_LIST, Marker.ADD
    m.pose.orientation.w = 1.0
    m.scale.x = 0.005
    m.color.r = m.color.g = m.color.b = 0.8
    m.color.a = 1.0
    corners = [(x, y, z) for x in (0.0, lx) for y in ((0.0,) if dim == 2 else (0.0, ly)) for z in (0.0, lz)]
    for a in range(len(corners)):
        for b in range(a + 1, len(corners)):
            if sum(corners[a][k] != corners[b][k] for k in range(3)) == 1:
                m.points += [Point(x=corners[a][0], y=corners[a][1], z=corners[a][2]),
                             Point(x=corners[b][0], y=corners[b][1], z=corners[b][2])]
    return m


def diagnostics(header, name, level, message, values):
    """A DiagnosticArray with one status whose key-values are ``values`` (dict)."""
    status = DiagnosticStatus(level=level, name=name, message=message, hardware_id="sph_ros")
    status.values = [KeyValue(key=k, value=f"{v:.6g}" if isinstance(v, float) else str(v))
                     for k, v in values.items()]
    out = DiagnosticArray()
    out.header = header
    out.status = [status]
    return out
