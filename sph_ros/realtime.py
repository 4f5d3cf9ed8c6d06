"""Run a solver against the wall clock in a thread of its own (no ROS here).

The thread advances the simulation one period at a time and then waits for
the next period boundary. A period that ends late by less than ``MAX_LAG``
periods (the machine busy for a moment) is made up: the next starts at once, on
the same schedule. A solver that cannot simulate a whole period in one stops at
the period's end (``OVERRUN``), so the states still come once a period and the
real-time factor simply drops below 1; one whose single step outlasts a period
(further behind than ``MAX_LAG``) starts the next period at once and does not
catch up, so lag never piles up. After each advance it leaves an
immutable ``Snapshot`` that any other thread may read, or wait for
(``wait_for_state``), without touching the solver.

The solver is used by this thread only (its Numba parallel code must not be
called from two threads at once): everything else reaches it through
``submit``, whose functions run between steps.
"""
from __future__ import annotations

import queue
import threading
import time
from dataclasses import dataclass

import numpy as np

from .solver import SimulationDiverged
from .solver.solver import wall_wrench


@dataclass(frozen=True)
class Snapshot:
    """A copy of the state after an advance and the solver's figures with it, all taken on
    the solver thread (arrays and figures in the solver's units)."""

    positions: np.ndarray
    velocities: np.ndarray
    densities: np.ndarray
    pressures: np.ndarray
    sim_time: float          # s
    wall_time: float         # time.time() when taken
    serial: int              # counts snapshots: a new number means a new state
    dt: float                # s, the last step's Δt
    steps_redone: int        # steps redone with a smaller Δt since the start or reset
    dt_min_hits: int         # adaptive steps held at dt_min since the start or reset
    pressure_solver: str
    fluid: object            # the FluidParameters in force
    kinetic_energy: float    # J (2D: J per metre of depth)
    max_density_error: float   # max |ρ/ρ₀ − 1|
    mean_density_error: float  # mean |ρ/ρ₀ − 1|
    iterations: int = 0        # PCISPH corrections or DFSPH density-solve iterations, last step
    divergence_iterations: int = 0   # DFSPH divergence-solve iterations, last step
    density_solve_error: float = 0.0  # PCISPH max / DFSPH mean predicted compression after them
    divergence_error: float = 0.0     # DFSPH mean Dρ/Dt Δt/ρ₀ after its solve
    max_compression: float = 0.0      # max ρ/ρ₀ − 1 (what a live switch to PCISPH would meet)
    momenta: tuple = (0.0,) * 6       # Σ m v (kg·m/s), Σ x × m v (kg·m²/s): ``Solver.momenta``
    external_impulse: tuple = (0.0,) * 6  # ``Solver.external_impulse`` (N·s, N·m·s)
    epoch: int = 0                    # ``Solver.epoch``: the balance holds between equal epochs
    particle_ids: np.ndarray | None = None  # each row's particle identity (uint32), stable across states
    steps_shortened: int = 0          # steps redone shorter for time_step.max_compression since the start or reset

    def wall_wrench(self, earlier):
        """Force (N) and torque (N·m, about the tank-frame origin) the water exerted on the tank
        since the ``earlier`` snapshot (``solver.wall_wrench``), or None where no balance
        spans the two (a reset, droplet or new state between them, or no time passed)."""
        if earlier is None or earlier.epoch != self.epoch or self.sim_time <= earlier.sim_time:
            return None
        return wall_wrench((earlier.sim_time, earlier.momenta, earlier.external_impulse),
                           (self.sim_time, self.momenta, self.external_impulse))

    @classmethod
    def of(cls, solver, serial):
        worst, mean = solver.density_error() if solver.n else (0.0, 0.0)
        return cls(solver.positions.copy(), solver.velocities.copy(), solver.densities.copy(),
                   solver.pressures.copy(), solver.time, time.time(), serial, solver.last_dt,
                   solver.retries, solver.dt_floor_hits, solver.pressure_solver, solver.fluid,
                   solver.kinetic_energy(), worst, mean, solver.last_iterations,
                   solver.last_divergence_iterations, solver.last_compression, solver.last_divergence_error,
                   solver.max_compression(), tuple(solver.momenta()), tuple(solver.external_impulse),
                   solver.epoch, solver.particle_ids.astype(np.uint32), solver.shortened_steps)


class Request:
    """A function to run on the solver thread; ``wait`` returns its result or raises its error."""

    def __init__(self, fn, changes_state):
        self.fn, self.changes_state = fn, changes_state
        self._done, self._result, self._error = threading.Event(), None, None

    def run(self, solver):
        try:
            self._result = self.fn(solver)
        except Exception as exc:  # handed to the waiting caller, who decides
            self._error = exc

    def finish(self):
        """Release ``wait``."""
        self._done.set()

    def wait(self, timeout=None):
        if not self._done.wait(timeout):
            raise TimeoutError("the simulation thread did not answer in time")
        if self._error is not None:
            raise self._error
        return self._result


# An advance that cannot finish its period stops at the period's scheduled end, so that the
# states keep coming once a period while the simulation falls behind; one whose remaining
# steps end within this many periods past that end finishes instead. The water tank at rest
# took two steps of about 7 ms a 1/60 s period (at its Δt cap of 1/120 s then) and the second often ended late:
# cutting it left 10 ms simulated per 16.7 ms (real-time factor 0.58 without ROS). Before, every
# advance could run 1.25 periods: behind real time (the water dam break's collapse) that gave a
# state every 1.15–1.2 periods (51–53 states/s at 60 Hz).
OVERRUN = 0.25
# A period that ended late by less than this many periods is made up from the next ones. With
# none made up, the surface mesh's worker (10 Hz, on the same two cores) cost 0.6 of the 60
# states a second: each late period shifted the schedule by its lateness (node_bench, 4536
# particles: 59.97 new states/s with the surface off, 59.39 with it on).
MAX_LAG = 1.0


class RealtimeLoop:
    """Steps ``solver`` by ``period`` s of simulated time per ``period`` s of wall time."""

    def __init__(self, solver, period, on_diverged=None):
        self.solver = solver
        self.period = period
        self._paused = threading.Event()
        self.on_diverged = on_diverged
        self._requests = queue.SimpleQueue()
        self._stop = threading.Event()
        self._serial = 0
        self._stats_lock = threading.Lock()
        self._reset_stats()
        self._new_state = threading.Condition()
        self.latest = self._snapshot()
        self._thread = threading.Thread(target=self._run, name="sph_ros-solver", daemon=True)

    @property
    def paused(self):
        return self._paused.is_set()

    def set_paused(self, paused):
        """Pause or resume from any thread; takes effect before the next advance (the one
        under way, if any, still ends in a snapshot)."""
        if paused:
            self._paused.set()
        else:
            self._paused.clear()

    def start(self):
        self._thread.start()

    def stop(self, timeout=10.0):
        self._stop.set()
        self._thread.join(timeout)

    def submit(self, fn, changes_state=True):
        """Queue ``fn(solver)`` to run between steps; returns its ``Request``. A request that
        may change the state (a droplet, a reset) refreshes the snapshot before its caller
        hears back, so what the caller checks next (a parameter set) sees the new state."""
        request = Request(fn, changes_state)
        self._requests.put(request)
        return request

    def wait_for_state(self, after_serial, timeout):
        """The latest snapshot once its serial differs from ``after_serial``, or None after
        ``timeout`` s without one. A consumer waiting here wakes with each new state; only one
        that wakes after two states has come sees the second alone (a timer polling at twice
        the rate missed one of two states that came close together)."""
        with self._new_state:
            if self._new_state.wait_for(lambda: self.latest.serial != after_serial, timeout):
                return self.latest
            return None

    def _set_latest(self):
        snap = self._snapshot()
        with self._new_state:
            self.latest = snap
            self._new_state.notify_all()

    def stats(self):
        """Figures since the last call: simulated and wall seconds, advances, steps, the
        seconds spent stepping and the longest advance, the advances cut at their deadline
        (each left simulated time out) and those that ended too late to be made up (each
        shifted the schedule); then starts counting anew."""
        with self._stats_lock:
            out = dict(self._stats, wall=time.perf_counter() - self._stats["since"])
            self._reset_stats()
        return out

    def _reset_stats(self):
        self._stats = {"since": time.perf_counter(), "sim": 0.0, "advances": 0, "steps": 0,
                       "step_wall": 0.0, "longest_advance": 0.0, "cut": 0,
                       "behind": 0}

    def _snapshot(self):
        self._serial += 1
        return Snapshot.of(self.solver, self._serial)

    def _drain(self):
        while True:
            try:
                request = self._requests.get_nowait()
            except queue.Empty:
                return
            request.run(self.solver)
            if request.changes_state:
                self._set_latest()
            request.finish()

    def _run(self):
        next_tick = time.perf_counter()
        while not self._stop.is_set():
            self._drain()
            if self.paused:
                self._stop.wait(0.01)
                next_tick = time.perf_counter()
                continue
            t0 = time.perf_counter()
            sim0, steps0 = self.solver.time, self.solver.steps
            period_end = next_tick + self.period
            try:
                self.solver.advance(self.period, deadline=period_end, finish_by=period_end + OVERRUN * self.period)
            except SimulationDiverged as exc:
                self.set_paused(True)
                if self.on_diverged:
                    self.on_diverged(exc)
            t1 = time.perf_counter()
            self._set_latest()
            cut = self.solver.time < sim0 + self.period - 1e-12  # the advance stopped at its deadline
            next_tick += self.period
            now = time.perf_counter()
            behind = now - next_tick > MAX_LAG * self.period
            with self._stats_lock:
                st = self._stats
                st["sim"] += self.solver.time - sim0
                st["advances"] += 1
                st["steps"] += self.solver.steps - steps0
                st["step_wall"] += t1 - t0
                st["longest_advance"] = max(st["longest_advance"], t1 - t0)
                st["cut"] += cut
                st["behind"] += behind
            if behind:
                next_tick = now  # cannot keep up: start the next period now, never catch up
            elif next_tick > now:
                self._stop.wait(next_tick - now)
