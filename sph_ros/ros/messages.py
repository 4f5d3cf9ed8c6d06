"""Solver state to ROS messages: the particle cloud, the tank marker, diagnostics.

Plain functions of numpy arrays and scalars, so they are tested without a graph.
"""
from __future__ import annotations

import array

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.serialization import serialize_message
from geometry_msgs.msg import Point, WrenchStamped
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Header
from visualization_msgs.msg import Marker

# Optional per-particle fields a user may select, each as (PointCloud2 names, unit).
POINT_FIELDS = {
    "density": (("density",), "kg/m³"),
    "pressure": (("pressure",), "Pa"),
    "speed": (("speed",), "m/s"),
    "velocity": (("vx", "vy", "vz"), "m/s"),
    "id": (("id",), "uint32: the particle's identity, the same in every cloud"),
}
INTEGER_FIELDS = ("id",)  # uint32 in the cloud; the others float32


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
        elif name == "id":
            columns["id"] = solver.particle_ids
    return columns


def point_cloud(columns, header):
    """PointCloud2 of 4-byte fields in the order given (float32, ``INTEGER_FIELDS`` uint32),
    dense, little-endian."""
    names = list(columns)
    n = len(columns["x"])
    packed = np.empty((n, len(names)), np.float32)
    for k, name in enumerate(names):
        if name in INTEGER_FIELDS:
            packed.view(np.uint32)[:, k] = columns[name]
        else:
            packed[:, k] = columns[name]
    msg = PointCloud2()
    msg.header = header
    msg.height, msg.width = 1, n
    msg.fields = [PointField(name=name, offset=4 * k, count=1,
                             datatype=PointField.UINT32 if name in INTEGER_FIELDS else PointField.FLOAT32)
                  for k, name in enumerate(names)]
    msg.is_bigendian = False
    msg.point_step = 4 * len(names)
    msg.row_step = msg.point_step * n
    msg.is_dense = True
    # array.array is rclpy's fast path for uint8[]; numpy or memoryview assignment copies per element
    msg.data = array.array("B", packed.tobytes())
    return msg


def decode_cloud(msg):
    """(n, k) float32 array of a cloud from ``point_cloud`` and its field names (for tests/tools);
    a uint32 column reads as ``raw[:, k].view(np.uint32)``."""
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


def wrench(values, header):
    """WrenchStamped of six numbers: force (N) then torque (N·m)."""
    msg = WrenchStamped()
    msg.header = header
    f, t = msg.wrench.force, msg.wrench.torque
    f.x, f.y, f.z, t.x, t.y, t.z = (float(v) for v in values)
    return msg


SENTINEL = 1.2345678901234567e300  # a coordinate no surface has: marks where the points go


def surface_message(positions, particle_radius, rest_density, tank_size, frame_id, stamp_ns):
    """(Marker bytes, vertices, triangles) of the water surface of the particles at ``positions``
    (``surface.reconstruct``), stamped ``stamp_ns``: the whole mesh message is built in the
    surface worker, where it holds no lock of the node's (2.1 ms of 18 700 triangles)."""
    from ..surface import reconstruct
    vertices, triangles = reconstruct(positions, particle_radius, rest_density, tank_size)
    header = Header(frame_id=frame_id)
    header.stamp.sec, header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return surface_marker(vertices, triangles, header), vertices, triangles


def surface_marker(vertices, triangles, header):
    """The serialised CDR bytes of a Marker TRIANGLE_LIST (water blue, in the header's frame)
    of the mesh, for ``Publisher.publish``: built with numpy, since 60 000 Point objects take
    ~0.1 s to make and as long again to serialise, all under Python's lock."""
    m = Marker()
    m.header = header
    m.ns, m.id = "water_surface", 0
    m.type, m.action = Marker.TRIANGLE_LIST, Marker.ADD
    m.pose.orientation.w = 1.0
    m.scale.x = m.scale.y = m.scale.z = 1.0
    m.color.r, m.color.g, m.color.b, m.color.a = 0.15, 0.45, 0.85, 0.8
    m.points = [Point(x=SENTINEL, y=SENTINEL, z=SENTINEL)]
    template = serialize_message(m)
    # the one point's 24 bytes follow the sequence length; everything after them does not move
    # with the count, since a point is a multiple of the 8-byte alignment
    start = template.index(np.array([SENTINEL] * 3, "<f8").tobytes())
    one = np.array([1], "<u4").tobytes()
    # the uint32 length sits right before the points, or before 4 bytes of padding to 8
    length_at = start - 4 if template[start - 4:start] == one else start - 8
    corners = np.ascontiguousarray(vertices[triangles].reshape(-1, 3), "<f8")
    count = np.array([len(corners)], "<u4").tobytes()
    return (template[:length_at] + count + template[length_at + 4:start] + corners.tobytes()
            + template[start + 24:])


def diagnostics(header, name, level, message, values):
    """A DiagnosticArray with one status whose key-values are ``values`` (dict)."""
    status = DiagnosticStatus(level=level, name=name, message=message, hardware_id="sph_ros")
    status.values = [KeyValue(key=k, value=f"{v:.6g}" if isinstance(v, float) else str(v))
                     for k, v in values.items()]
    out = DiagnosticArray()
    out.header = header
    out.status = [status]
    return out
