"""An .rrd recording of the node, cut into segments (``tank.rrd``, ``tank.001.rrd``, …) of one
recording id, which the viewer merges when given them together (``rerun tank*.rrd``); each
segment carries the tank and the layout.

Each segment is written by a process of its own, which ends with its segment. The .rrd
writer keeps an index entry per chunk until its file closes (about 390 bytes a chunk,
measured: 140 000 scalar chunks held 54 MB, released at close), and rerun-sdk 0.41 keeps
every blueprint it sends (about 1 MB each) for the life of the process: in the node's own
process the recording grew 150 MB/h at first, and still 7.7 MB/h with one blueprint a run
and the index bounded by segments. A process that ends returns all of it, and the node's
process does not load the Rerun SDK at all for a file.
"""
from __future__ import annotations

import multiprocessing
import os
import queue
import signal
import time
import uuid
from pathlib import Path

import numpy as np

SEGMENT_S = 600.0  # wall s: 10 min of the node's logging is about 6 000 chunks, 2.5 MB of index
# items a segment's queue holds (the start of its process, about a second, included)
SEGMENT_QUEUE = 1024


def _segment_process(items, answers, index, logger_args):
    """A segment's process: a ``RerunLogger`` on its file, fed ``(method, *args)`` from
    ``items`` until ``None`` (or the node's end: the pipe closes), then the file is closed.
    ``answers`` gets ``(index, None)`` once the file is open and ``(index, error text)`` on a
    failure. SIGINT and SIGTERM are the node's to handle: it closes the segment itself."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    try:
        from .rerun_log import RerunLogger  # the Rerun SDK only in this process
        logger = RerunLogger(*logger_args)
    except Exception as exc:
        answers.put((index, f"{exc}"))
        return
    answers.put((index, None))
    try:  # started idle (``RrdSegments._open_segment``); the writing itself keeps pace at normal priority
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except PermissionError:  # an unprivileged process may not leave SCHED_IDLE (RLIMIT_NICE): it writes idle
        pass
    try:
        while True:
            try:
                item = items.get()
            except (EOFError, OSError):  # the node is gone: close what was written
                break
            if item is None:
                break
            getattr(logger, item[0])(*item[1:])
        logger.close()
    except Exception as exc:
        answers.put((index, f"{exc}"))


class RrdSegments:
    """An .rrd recording cut into segments of ``segment_s`` wall seconds (0 = one file),
    each written by a process of its own (module docstring), with ``RerunLogger``'s logging
    methods. A segment's process starts when its segment does (about a second, during which
    its queue holds what is logged). Errors of a segment's process are raised by the next call."""

    def __init__(self, target, tank_size, particle_radius, colour_field="speed", segment_s=SEGMENT_S,
                 open_timeout=60.0):
        self.target, self.url = target, None
        self.segment_s = float(segment_s)
        self._args = (tuple(float(x) for x in tank_size), float(particle_radius), colour_field, "sph_ros",
                      str(uuid.uuid4()))  # one recording id: the viewer merges the segments
        self._context = multiprocessing.get_context("spawn")  # no threads or ROS state inherited
        self._answers = self._context.Queue()
        self.segments, self._closing, self._current = [], [], None
        self._open_segment()
        try:
            _, error = self._answers.get(timeout=open_timeout)  # the first file opened, or why not
        except queue.Empty:
            error = f"the process writing {target} did not open it within {open_timeout:g} s"
        if error is not None:
            self.close()
            raise OSError(error)

    def _open_segment(self):
        """End the current segment's process (it writes what it has and closes its file) and
        start the next (``tank.rrd``, ``tank.001.rrd``, …)."""
        if self._current is not None:
            self._current[1].put(None)
            # its queue too, until the process ends: a spawned process opens the queue's
            # semaphore only once it has started, and with the parent's last reference gone
            # it found none (FileNotFoundError) and its segment was lost
            self._closing.append(self._current[:2])
        self._closing = [(p, q) for p, q in self._closing if p.is_alive()]
        k, path = len(self.segments), Path(self.target)
        path = str(path if k == 0 else path.with_name(f"{path.stem}.{k:03d}{path.suffix}"))
        items = self._context.Queue(SEGMENT_QUEUE)
        process = self._context.Process(target=_segment_process, name=f"sph_ros-rrd-{k}", daemon=True,
                                        args=(items, self._answers, k, (path, *self._args)))
        process.start()
        # its start-up (Python, numpy, the Rerun SDK: about a second of CPU) only in time the
        # node leaves: at normal priority it took the real-time factor to 0.7-0.8 for 2 s
        os.sched_setscheduler(process.pid, os.SCHED_IDLE, os.sched_param(0))
        self._current = (process, items, path)
        self.segments.append(path)
        self._started, self._sent = time.monotonic(), 0

    def _send(self, *item):
        while True:  # a failure in any segment's process stops the recording
            try:
                index, error = self._answers.get_nowait()
            except queue.Empty:
                break
            if error is not None:
                raise OSError(f"{self.segments[index]}: {error}")
        process, items, path = self._current
        if process.exitcode is not None:
            raise OSError(f"the process writing {path} ended (exit code {process.exitcode})")
        # a new segment only when there is something to write and this one has had something,
        # so none is left empty (the first one's start-up may outlast segment_s on a busy machine)
        if self.segment_s > 0 and self._sent and time.monotonic() - self._started >= self.segment_s:
            self._open_segment()
        self._current[1].put(item)
        self._sent += 1

    def log_particles(self, sim_time, ros_time_ns, positions, field_values=None):
        self._send("log_particles", sim_time, ros_time_ns, np.asarray(positions, np.float32),
                   None if field_values is None else np.asarray(field_values, np.float32))

    def log_surface(self, sim_time, ros_time_ns, vertices, triangles):
        self._send("log_surface", sim_time, ros_time_ns, np.asarray(vertices, np.float32),
                   np.asarray(triangles, np.uint32))

    def log_series(self, sim_time, ros_time_ns, values):
        self._send("log_series", sim_time, ros_time_ns, values)

    def log_event(self, sim_time, ros_time_ns, text, level="INFO"):
        self._send("log_event", sim_time, ros_time_ns, text, level)

    @property
    def writer_pid(self):
        """Process id of the segment now written."""
        return self._current[0].pid

    def close(self, timeout=60.0):
        """Close the current segment (its process writes all it was sent first); waits up to
        ``timeout`` s for every segment's process to end."""
        process, items, _ = self._current
        if process.exitcode is None:
            items.put(None)
        for p in [process, *(p for p, _ in self._closing)]:
            p.join(timeout)
