"""Shared set-up. DDS stays on localhost, in a domain of this test session's own (chosen
before anything imports rclpy); solver tests need no ROS at all."""
import numba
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


def assert_thread_count_changes_nothing(scene, overrides=None, duration=0.1):
    """Run ``scene`` on one thread and on all: gather loops write only their own rows, so the
    states must agree to the bit."""
    from sph_ros.scene import load_solver
    threads = numba.get_num_threads()
    results = []
    try:
        for t in (1, threads):
            numba.set_num_threads(t)
            s = load_solver(scene, overrides)
            s.advance(duration)
            results.append(state_by_id(s))
    finally:
        numba.set_num_threads(threads)
    np.testing.assert_array_equal(results[0][0], results[1][0])
    np.testing.assert_array_equal(results[0][1], results[1][1])
