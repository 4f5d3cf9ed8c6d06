"""Stop requests from SIGINT and SIGTERM, shared by the executables (no ROS here)."""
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
