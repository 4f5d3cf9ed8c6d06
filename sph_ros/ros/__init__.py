"""The thin rclpy layer: the tank node and the conversions to ROS messages."""
from ..signals import install_stop_handlers


def tank_main(args=None):
    """Entry point of ``ros2 run sph_ros tank``."""
    stop = install_stop_handlers()
    from .tank_node import run
    return run(stop, args)
