"""Shared set-up. DDS stays on localhost, in a domain of this test session's own (chosen
before anything imports rclpy); solver tests need no ROS at all."""
import numpy as np
import pytest

from rosgraph import isolate_domain

isolate_domain()


@pytest.fixture(scope="module")
def ros():
    """rclpy initialised for one test module."""
    import rclpy
    rclpy.init()
    yield
    rclpy.try_shutdown()


# ---------------------------------------------------------------- helpers shared by solver tests
def inside_tank(s):
    size = np.array(s.scene.tank_size)
    return bool(((s.positions >= 0) & (s.positions <= size)).all())


def state_by_id(s):
    order = np.argsort(s.particle_ids)
    return s.positions[order].copy(), s.velocities[order].copy()
