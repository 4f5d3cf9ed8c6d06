"""Helpers for tests that start the real node: a unique domain, the installed
executable, and waiting on conditions with timeouts (never fixed sleeps)."""
import os
import signal
import subprocess
import tempfile
import time
from pathlib import Path


ROOT = Path(__file__).resolve().parent.parent


def isolate_domain():
    """A ROS_DOMAIN_ID of this test session's own (from its process id), DDS on localhost only;
    call before rclpy.init. Nodes started by ``start`` inherit it."""
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ["ROS_DOMAIN_ID"] = str(10 + os.getpid() % 200)


def executable(name):
    """The colcon-installed executable, as ``ros2 run sph_ros NAME`` would start it."""
    path = ROOT / "install" / "sph_ros" / "lib" / "sph_ros" / name
    assert os.access(path, os.X_OK), f"{path} missing: run colcon build (make test does)"
    return str(path)


def start(name, *ros_args, ignore_sigint=False, env=None):
    """Start an installed executable with --ros-args (``env``: extra environment variables);
    output goes to a log file."""
    log = tempfile.NamedTemporaryFile("w+", suffix=".log", delete=False)
    cmd = [executable(name)] + (["--ros-args", *ros_args] if ros_args else [])
    pre = (lambda: signal.signal(signal.SIGINT, signal.SIG_IGN)) if ignore_sigint else None
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env={**os.environ, **(env or {})},
                            preexec_fn=pre, start_new_session=True)
    proc.log_path = log.name
    return proc


def output(proc):
    return Path(proc.log_path).read_text()


def stop(proc, sig=signal.SIGINT, timeout=20):
    """Send ``sig`` and return the exit code (kills the group if it hangs)."""
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        return proc.wait(timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        return "hung"


def spin_until(node, condition, timeout):
    """Spin ``node`` until ``condition()`` holds; False after ``timeout`` seconds."""
    import rclpy
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.02)
        if condition():
            return True
    return False


def call(node, client, request, timeout=15):
    assert client.wait_for_service(timeout_sec=timeout), f"service {client.srv_name} not available"
    future = client.call_async(request)
    assert spin_until(node, future.done, timeout), f"{client.srv_name} did not answer"
    return future.result()
