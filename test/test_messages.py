"""Conversions from solver state to ROS messages (no graph needed)."""
import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import PointField
from std_msgs.msg import Header
from visualization_msgs.msg import Marker

from sph_ros.ros.messages import (check_point_fields, cloud_columns, decode_cloud, point_cloud,
                                  surface_marker, surface_message, tank_marker)
from sph_ros.scene import load_solver


@pytest.fixture(scope="module")
def solver():
    s = load_solver("dam_break_2d")
    s.advance(0.05)
    return s


def test_cloud_round_trip(solver):
    msg = point_cloud(cloud_columns(solver, ["speed", "velocity", "pressure"]), Header(frame_id="tank"))
    data, names = decode_cloud(msg)
    assert names == ["x", "y", "z", "speed", "vx", "vy", "vz", "pressure"]
    assert msg.width == solver.n and msg.point_step == 32 and msg.row_step == 32 * solver.n
    np.testing.assert_array_equal(data[:, :3], solver.positions.astype(np.float32))
    np.testing.assert_allclose(data[:, 3], np.linalg.norm(solver.velocities, axis=1), rtol=1e-6)
    np.testing.assert_array_equal(data[:, 7], solver.pressures.astype(np.float32))


def test_only_selected_fields_are_computed(solver):
    assert list(cloud_columns(solver, [])) == ["x", "y", "z"]
    assert list(cloud_columns(solver, ["density"])) == ["x", "y", "z", "density"]


def test_unknown_field_is_named():
    with pytest.raises(ValueError, match="temperature"):
        check_point_fields(["speed", "temperature"])
    with pytest.raises(ValueError, match="repeat"):
        check_point_fields(["speed", "speed"])


@pytest.mark.parametrize("dim, edges", [(3, 12), (2, 4)])
def test_marker_draws_the_box_edges(dim, edges):
    size = (1.2, 0.5 if dim == 3 else 0.0, 0.7)
    m = tank_marker(size, Header(frame_id="tank"), dim)
    assert len(m.points) == 2 * edges
    for a, b in zip(m.points[::2], m.points[1::2]):
        lengths = sorted(abs(u - v) for u, v in ((a.x, b.x), (a.y, b.y), (a.z, b.z)))
        assert lengths[0] == lengths[1] == 0.0 and lengths[2] in (1.2, 0.5, 0.7)


def test_the_id_field_is_each_particles_uint32_identity(solver):
    msg = point_cloud(cloud_columns(solver, ["id", "speed"]), Header(frame_id="tank"))
    data, names = decode_cloud(msg)
    assert names == ["x", "y", "z", "id", "speed"]
    assert [f.datatype for f in msg.fields][3] == PointField.UINT32
    np.testing.assert_array_equal(data[:, 3].view(np.uint32), solver.particle_ids)
    np.testing.assert_allclose(data[:, 4], np.linalg.norm(solver.velocities, axis=1), rtol=1e-6)


@pytest.mark.parametrize("frame_id", ["tank", "robot1/tank", "t", "abcde"])
def test_surface_marker_bytes_are_a_triangle_list_marker(frame_id):
    """The numpy-built CDR bytes read back as the Marker they stand for, whatever the header's
    length does to the alignment of the points."""
    rng = np.random.default_rng(1)
    vertices, triangles = rng.uniform(0, 1, (40, 3)), rng.integers(0, 40, (25, 3))
    msg = deserialize_message(surface_marker(vertices, triangles, Header(frame_id=frame_id)), Marker)
    assert msg.type == Marker.TRIANGLE_LIST and msg.header.frame_id == frame_id and msg.ns == "water_surface"
    np.testing.assert_array_equal([[p.x, p.y, p.z] for p in msg.points], vertices[triangles].reshape(-1, 3))
    assert msg.color.a > 0 and msg.pose.orientation.w == 1.0 and msg.colors == [] and msg.text == ""


def test_surface_message_is_the_stamped_mesh_of_the_particles():
    """What the surface worker hands the node: the Marker of the particles' surface, with the
    stamp and frame asked for, and the mesh it was made from."""
    s = load_solver("hydrostatic_3d_water")
    stamp_ns = 1_765_000_000_123_456_789
    data, vertices, triangles = surface_message(s.positions, s.fluid.particle_radius(3), s.fluid.rest_density,
                                                s.scene.tank_size, "robot1/tank", stamp_ns)
    msg = deserialize_message(data, Marker)
    assert msg.header.frame_id == "robot1/tank"
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1_765_000_000, 123_456_789)
    assert len(triangles) > 1000 and (vertices <= np.array(s.scene.tank_size) + 1e-12).all()
    np.testing.assert_array_equal([[p.x, p.y, p.z] for p in msg.points], vertices[triangles].reshape(-1, 3))
