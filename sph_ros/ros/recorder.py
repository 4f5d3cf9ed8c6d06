"""The node's recorders (MCAP bag and Rerun) behind one queue and one thread.

Callbacks and the publisher only enqueue (serialised bytes, snapshots, text);
compression and Rerun's encoding happen on the recorder thread, so a slow disk
never stalls the publish rate. A full queue drops the item and counts it (shown
in /diagnostics); an I/O error stops that recorder, says so once, and leaves
the node and the other recorder running.
"""
from __future__ import annotations

import queue
import threading
import time

import numpy as np

from ..recording.bag import BagWriter, Qos

QUEUE_SIZE = 256


class Recorder:
    def __init__(self, logger, mcap_path="", compression="zstd", rerun_target="off",
                 tank_size=(1, 1, 1), particle_radius=0.01, colour_field="speed", rerun_segment_s=None):
        self.log = logger
        self.bag = None
        self.rerun = None
        self.dropped = 0
        self.reported = set()
        if mcap_path:
            self.bag = BagWriter(mcap_path, compression)
            if self.bag.error:
                self._report("mcap", self.bag.error)
                self.bag = None
            else:
                self.log.info(f"recording MCAP to {mcap_path} ({compression})")
        if rerun_target and rerun_target != "off":
            try:
                if rerun_target.endswith(".rrd"):  # written by a process per segment
                    from ..recording.rrd_segments import RrdSegments
                    self.rerun = RrdSegments(rerun_target, tank_size, particle_radius, colour_field, **(
                        {} if rerun_segment_s is None else {"segment_s": rerun_segment_s}))
                else:
                    from ..recording.rerun_log import RerunLogger
                    self.rerun = RerunLogger(rerun_target, tank_size, particle_radius, colour_field)
                self.log.info(f"Rerun: {rerun_target}" + (f" at {self.rerun.url}" if self.rerun.url else ""))
            except Exception as exc:  # any SDK or I/O failure: the node runs on without Rerun
                self._report("rerun", f"Rerun logging off: {exc}")
        self._queue = queue.Queue(QUEUE_SIZE)
        self._abandon = threading.Event()  # close() gave up waiting: close without writing the rest
        self._thread = threading.Thread(target=self._run, name="sph_ros-recorder", daemon=True)
        self._thread.start()

    @property
    def active(self):
        return self.bag is not None or self.rerun is not None

    def _report(self, key, text):
        if key not in self.reported:
            self.reported.add(key)
            self.log.error(text)

    def _put(self, item):
        try:
            self._queue.put_nowait(item)
        except queue.Full:
            self.dropped += 1

    # --------------------------------------------------------------- enqueue
    def add_topic(self, topic, type_name, qos=Qos()):
        if self.bag is not None:
            self._put(("topic", topic, type_name, qos))

    def message(self, topic, data):
        """Serialised ``data`` on ``topic``, stamped now (as rosbag2 stamps on receipt)."""
        if self.bag is not None:
            self._put(("bag", topic, data, time.time_ns()))

    def particles(self, snapshot, ros_time_ns, field):
        if self.rerun is not None:
            self._put(("particles", snapshot, ros_time_ns, field))

    def series(self, sim_time, ros_time_ns, values):
        if self.rerun is not None:
            self._put(("series", sim_time, ros_time_ns, values))

    def surface(self, sim_time, ros_time_ns, vertices, triangles):
        if self.rerun is not None:
            self._put(("surface", sim_time, ros_time_ns, vertices, triangles))

    def event(self, sim_time, ros_time_ns, text):
        if self.rerun is not None:
            self._put(("event", sim_time, ros_time_ns, text))

    # ------------------------------------------------------------------ work
    def _run(self):
        """Write what is queued until ``None``; then close both files here, on the one thread
        that writes them, so a close never races a write."""
        while True:
            item = self._queue.get()
            if item is None:
                break
            if self._abandon.is_set():
                continue
            kind = item[0]
            if kind in ("topic", "bag") and self.bag is not None:
                if kind == "topic":
                    self.bag.add_topic(*item[1:])
                else:
                    self.bag.write(item[1], item[2], item[3])
                if self.bag.error:
                    self._report("mcap", self.bag.error + "; the simulation goes on, the bag so far "
                                 f"is kept (if unreadable: recover {self.bag.path} OUT.mcap)")
                    self.bag.close()
                    self.bag = None
            elif self.rerun is not None:
                try:
                    self._rerun(item)
                except Exception as exc:  # an SDK or sink failure stops Rerun logging only
                    self._report("rerun", f"Rerun logging stopped: {exc}")
                    self.rerun, failed = None, self.rerun
                    try:
                        failed.close()  # what it still can: a segment's file, its processes
                    except Exception:
                        pass
        self._close_files()

    def _rerun(self, item):
        kind = item[0]
        if kind == "particles":
            snap, stamp, field = item[1:]
            values = {"speed": lambda: np.linalg.norm(snap.velocities, axis=1),
                      "density": lambda: snap.densities, "pressure": lambda: snap.pressures}[field]()
            self.rerun.log_particles(snap.sim_time, stamp, snap.positions, values)
        elif kind == "series":
            self.rerun.log_series(*item[1:])
        elif kind == "surface":
            self.rerun.log_surface(*item[1:])
        elif kind == "event":
            self.rerun.log_event(*item[1:])

    def _close_files(self):
        if self.bag is not None:
            self.bag.close()
            if self.bag.error:
                self._report("mcap", self.bag.error)
            else:
                self.log.info(f"MCAP closed: {self.bag.path} ({self.bag.message_count} messages)")
        if self.rerun is not None:
            self.rerun.close()

    def close(self, timeout=30.0):
        """Write out what is queued (up to ``timeout`` s; then drop the rest, counted), then
        close the bag (metadata, summary) and Rerun, on the recorder thread."""
        self._queue.put(None)
        self._thread.join(timeout)
        if self._thread.is_alive():
            self.dropped += self._queue.qsize()
            self.log.warning(f"recorder still writing after {timeout:g} s: dropping the "
                             f"{self._queue.qsize()} queued items and closing")
            self._abandon.set()
            self._thread.join()
