"""The thin rclpy layer: the tank node and the conversions to ROS messages."""
import signal


def install_stop_handlers():
    """Turn SIGINT and SIGTERM into a request to stop: the returned list gets the signal.

    Installed before anything heavy is imported, so a Ctrl-C during start-up exits
    cleanly too; a background process from a non-interactive shell starts with
    SIGINT ignored, which this also overrides."""
    requests = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda number, frame: requests.append(number))
    return requests


def tank_main(args=None):
    """Entry point of ``ros2 run sph_ros tank``."""
    stop = install_stop_handlers()
    from .tank_node import run
    return run(stop, args)
