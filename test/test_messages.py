"""Conversions from solver state to ROS messages (no graph needed)."""
import numpy as np
import pytest
from std_msgs.msg import Header

from sph_ros.ros.messages import (check_point_fields, cloud_columns, decode_cloud, point_cloud,
                                  tank_marker)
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
