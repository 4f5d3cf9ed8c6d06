"""The real-time loop: requests run between steps, lag never piles up (no ROS)."""
import threading
import time
from contextlib import contextmanager

import numpy as np
import pytest

from sph_ros.realtime import RealtimeLoop
from sph_ros.scene import load_solver
from sph_ros.solver.solver import takes_another_step


class SlowSolver:
    """Stands in for a solver whose advance takes ``cost`` seconds of wall time."""

    def __init__(self, cost):
        real = load_solver("dam_break_2d")  # what a snapshot reads besides the arrays
        self.fluid, self.pressure_solver = real.fluid, real.pressure_solver
        self.cost, self.time, self.steps, self.n = cost, 0.0, 0, 1
        self.last_dt, self.retries, self.dt_floor_hits, self.shortened_steps = 0.0, 0, 0, 0
        self.last_iterations = self.last_divergence_iterations = 0
        self.last_compression = self.last_divergence_error = 0.0
        self.positions = self.velocities = np.zeros((1, 3))
        self.densities = self.pressures = np.zeros(1)
        self.external_impulse, self.epoch, self.particle_ids = np.zeros(6), 0, np.zeros(1, np.uint32)
        self.calls = []

    def kinetic_energy(self):
        return 0.0

    def momenta(self):
        return np.zeros(6)

    def density_error(self):
        return 0.0, 0.0

    def max_compression(self):
        return 0.0

    def advance(self, duration, deadline=None, finish_by=None):
        self.calls.append(threading.current_thread().name)
        time.sleep(self.cost)
        self.time += duration
        self.steps += 1


class SteppingSolver(SlowSolver):
    """Advances in ``substeps`` steps of ``cost`` s each, stopping early by
    ``Solver.advance``'s rule."""

    def __init__(self, cost, substeps=3):
        super().__init__(cost)
        self.substeps = substeps

    def advance(self, duration, deadline=None, finish_by=None):
        self.calls.append(threading.current_thread().name)
        for taken in range(1, self.substeps + 1):
            t0 = time.perf_counter()
            time.sleep(self.cost)
            self.time += duration / self.substeps
            self.steps += 1
            now = time.perf_counter()
            if deadline is not None and taken < self.substeps and not takes_another_step(
                    now, now - t0, self.substeps - taken, deadline, finish_by):
                break


def wait_until(cond, timeout=10):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.005)
    return False


@contextmanager
def running(solver, period):
    """A started ``RealtimeLoop`` on ``solver``, stopped on the way out."""
    loop = RealtimeLoop(solver, period)
    loop.start()
    try:
        yield loop
    finally:
        loop.stop()


def window(loop, solver, first, last):
    """The loop's figures from its solver's ``first`` to its ``last`` step."""
    assert wait_until(lambda: solver.steps >= first)
    loop.stats()
    assert wait_until(lambda: solver.steps >= last)
    return loop.stats()


def test_slow_solver_falls_behind_without_catching_up():
    period = 0.01
    solver = SlowSolver(cost=3 * period)
    with running(solver, period) as loop:
        slow = window(loop, solver, 10, 25)
        solver.cost = 0.0  # the load goes away: no burst of catch-up periods follows
        fast = window(loop, solver, 40, 60)
    assert slow["sim"] / slow["wall"] < 0.6          # behind: about 1/3 of real time
    assert fast["sim"] <= fast["wall"] + 2 * period  # never ahead of the wall clock
    assert set(solver.calls) == {"sph_ros-solver"}   # only the loop's thread touches the solver


def test_requests_run_on_the_solver_thread_in_order():
    solver = load_solver("dam_break_2d")
    n0 = solver.n
    with running(solver, 1 / 60) as loop:
        names = []
        loop.submit(lambda s: names.append(threading.current_thread().name))
        n = loop.submit(lambda s: s.add_droplet((0.8, 0.0, 0.5), 0.04)).wait(10)
        assert n > 0 and names == ["sph_ros-solver"]
        assert wait_until(lambda: len(loop.latest.positions) == n0 + n)
        try:
            loop.submit(lambda s: s.add_droplet((9.0, 0.0, 0.5), 0.04)).wait(10)
            raise AssertionError("a droplet outside the tank must raise in the caller")
        except ValueError as exc:
            assert "outside the tank" in str(exc)


def test_pause_freezes_the_snapshot():
    with running(load_solver("dam_break_2d"), 1 / 60) as loop:
        loop.set_paused(True)
        loop.submit(lambda s: None, changes_state=False).wait(10)  # the advance under way has ended
        frozen = loop.latest
        assert not wait_until(lambda: loop.latest.serial != frozen.serial, timeout=0.3)
        loop.set_paused(False)
        assert wait_until(lambda: loop.latest.sim_time > frozen.sim_time)


@pytest.mark.parametrize("paused", [False, True])
def test_a_state_change_is_in_the_snapshot_when_its_caller_hears_back(paused):
    """The node checks a parameter set against the latest snapshot: right after a reset it
    must see the reset state (it once saw the compressed state before the reset and refused
    a switch to PCISPH)."""
    solver = SlowSolver(cost=0.2)  # the next advance's snapshot is 0.2 s away
    with running(solver, 0.01) as loop:
        loop.set_paused(paused)
        loop.submit(lambda s: None, changes_state=False).wait(10)
        loop.submit(lambda s: setattr(s, "time", 42.0)).wait(10)
        assert loop.latest.sim_time == 42.0


def test_a_period_whose_last_step_runs_a_little_over_is_finished():
    """Three steps of 0.35 period each: the third ends at 1.05 periods. Before OVERRUN, the
    advance stopped after two (the third would pass the period's end) and the loop then idled
    to it: 2/3 of real time. Now the steps that finish a period may end up to OVERRUN periods
    past its end: most periods are whole, the lag they leave is made up by cutting about one
    in four, and a state still comes every period."""
    period = 0.02
    solver = SteppingSolver(cost=0.35 * period)
    with running(solver, period) as loop:
        st = window(loop, solver, 15, 150)
    assert st["steps"] / st["advances"] > 2.6                 # measured 2.76; 2 when cut at the period's end
    assert 0.85 < st["sim"] / st["wall"] <= 1.0, st           # measured 0.92 (1/1.05 at most)
    assert st["advances"] / st["wall"] > 0.95 / period, st    # on schedule


def test_a_solver_behind_real_time_still_leaves_a_state_every_period():
    """Each period needs six steps of 0.3 period: the advance stops at the period's end
    (three steps, the fourth would end 0.2 period past it) and the next period starts on
    schedule, so the states keep the rate and the simulation runs at half real time. Before,
    an advance could run 1.25 periods whatever was left, and the water dam break's collapse
    gave 51–53 states/s at 60 Hz."""
    period = 0.02
    solver = SteppingSolver(cost=0.3 * period, substeps=6)
    with running(solver, period) as loop:
        st = window(loop, solver, 12, 72)
    assert st["advances"] / st["wall"] > 0.95 / period, st  # 4 steps an advance gave 0.83
    assert 0.4 < st["sim"] / st["wall"] < 0.6, st            # 3 of the 6 steps each period
    assert st["cut"] >= 0.9 * st["advances"] and st["behind"] == 0, st


class StallingSolver(SlowSolver):
    """Advances in ``cost`` s, except every ``every``-th advance, which takes ``stall`` s."""

    def __init__(self, cost, stall, every):
        super().__init__(cost)
        self.stall, self.every = stall, every

    def advance(self, duration, deadline=None, finish_by=None):
        self.calls.append(threading.current_thread().name)
        time.sleep(self.stall if (self.steps + 1) % self.every == 0 else self.cost)
        self.time += duration
        self.steps += 1


def test_a_late_period_is_made_up_and_nearly_every_state_is_seen():
    """One advance in five takes 1.4 periods (another process held the CPU): the next ones
    start at once until the schedule is met again, so there is still a state every period;
    before, each late advance shifted the schedule (here 1 in 13 states lost). A consumer
    waiting with ``wait_for_state`` sees nearly all of them: it gets the latest, so one that
    wakes after two states (2 ms apart here, while catching up) sees the second only."""
    period = 0.02
    solver = StallingSolver(cost=0.1 * period, stall=1.4 * period, every=5)
    seen, stop = [], threading.Event()
    with running(solver, period) as loop:
        def consume():
            serial = loop.latest.serial
            while not stop.is_set():
                snap = loop.wait_for_state(serial, timeout=0.05)
                if snap is not None:
                    serial = snap.serial
                    seen.append(serial)
        consumer = threading.Thread(target=consume)
        consumer.start()
        st = window(loop, solver, 10, 110)
        stop.set()
        consumer.join()
    assert st["advances"] / st["wall"] > 0.97 / period, st  # lost 1 in 13 before
    assert st["behind"] == 0 and st["longest_advance"] >= 1.4 * period
    assert len(seen) > 100 and np.all(np.diff(seen) >= 1)
    assert len(seen) >= 0.97 * (seen[-1] - seen[0] + 1), "a waiting consumer missed states"


def test_a_solver_that_cannot_keep_up_does_not_pile_up_lag():
    """Every advance takes 1.5 periods: the loop falls behind, counts it, and keeps a state
    coming each advance without waiting."""
    period = 0.01
    solver = SlowSolver(cost=1.5 * period)
    with running(solver, period) as loop:
        st = window(loop, solver, 5, 25)
    assert st["behind"] >= 0.4 * st["advances"]  # the lag passes a period every other advance
    assert 0.55 < st["sim"] / st["wall"] < 0.7   # 1/1.5 of real time, not less: no idling


def test_one_stalled_step_does_not_cut_an_advance_that_has_time_left():
    """``Solver.advance`` takes the next step to last as long as the last one or the median
    of the last few, whichever is less: one step stalled by another process does not end the advance
    early (with the last step's time alone it did), while steps that are all slow still do."""
    solver = load_solver("dam_break_2d")
    solver.advance(0.05)  # compiled (a fresh clone's first steps compile: seconds each)
    t0 = time.perf_counter()
    solver.advance(0.05)
    steps = solver.last_substeps
    typical = (time.perf_counter() - t0) / steps
    stall = max(0.1, 6 * steps * typical)  # past the deadline below when taken as the next step's cost
    # time left for the rest: generous, since a step after a long sleep wakes the Numba threads
    # (a few ms here) and a sleep may overrun
    margin = max(0.03, 3 * steps * typical)
    original, calls = solver.step, []

    def stalling(every):
        def step(dt=None):
            calls.append(dt)
            if len(calls) % every == 1 or every == 1:
                time.sleep(stall)
            return original(dt)
        return step

    for every, whole in ((10 ** 6, True), (1, False)):  # the first step only; every step
        solver.step, calls[:] = stalling(every), []
        start, t0 = solver.time, time.perf_counter()
        solver.advance(0.05, deadline=t0 + stall + margin)
        assert (solver.time == pytest.approx(start + 0.05)) == whole, (every, solver.time - start)
