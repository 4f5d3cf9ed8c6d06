"""Shared set-up. DDS stays on localhost, in a domain of this test session's own (chosen
before anything imports rclpy); solver tests need no ROS at all."""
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
