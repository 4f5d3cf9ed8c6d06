"""The solver: particle state, the passes every pressure solver uses, one step, and the
interaction API.

``Solver.step`` reads as the algorithm: choose Δt; back up the state; let the
scene's pressure solver step (``wcsph.step``: model.md 4.3 with leap-frog
5.1–5.3, or ``pcisph.step``); check the state. A state that is non-finite, or
finite but no longer a fluid (``MAX_TRAVEL``, ``MAX_DENSITY_RATIO``), is never
kept: the step is undone and redone with Δt/4, and after ``MAX_RETRIES`` such
tries ``SimulationDiverged`` is raised. Where the scene sets ``time_step.max_compression``
(DFSPH), a step that leaves a particle more compressed than that is redone shorter too,
and the Δt after it is scaled to aim below the limit (``_shorter_for_compression``).
"""
from __future__ import annotations

import math
import statistics
import time
from collections import deque
from dataclasses import dataclass, replace

import numpy as np

from . import dfsph, forces, integration, neighbours, pcisph, walls, wcsph
from .cubic_spline import cubic_constant
from .kernels import kernel_constants
from .lattice import lattice_count, lattice_neighbours, lattice_points, lattice_spacing
from .parameters import FluidParameters
from .settings import PRESSURE_SOLVERS, SOLVERS_OF_KERNEL

# one module per pressure solver
PRESSURE_STEPS = {"wcsph": wcsph.step, "pcisph": pcisph.step, "dfsph": dfsph.step}
INCOMPRESSIBLE = ("pcisph", "dfsph")  # pressure solved for: no equation of state, no sound speed

MAX_RETRIES = 6
# neighbour-list slots to start with, per neighbour of the rest lattice: room for compression
# (the 3D water dam break reaches 39 against 27 at rest); a full list grows and is searched again
LIST_HEADROOM = 1.5
# a full list grows to this many times its most neighbours (+2): more would be memory (a slot
# is 4 B a particle), less a search repeated more often while a collapse compresses
LIST_GROWTH = 1.15
STEP_ROUNDING = 1e-6  # relative: how far a step may exceed its Δt to land on a period exactly
SPACING_ROUNDING = 1e-6  # relative: a droplet's point one spacing from a particle of the same lattice is clear
STEP_WALL_WINDOW = 8  # steps whose median wall time ``advance`` takes as a step's typical cost
FORCING_LIMIT = 1.0e3     # m/s² (body, vortex, specific force) and rad/s² (swirl): as for gravity
ANGULAR_VELOCITY_LIMIT = 100.0  # rad/s, of the tank frame
# the Coriolis term −2ω × v turns a velocity by 2|ω|Δt per explicit step; Δt keeps that small
ROTATION_PER_STEP = 0.1   # rad
FORCING_SIZE = 19         # entries of ``Solver.forcing_vector``
# a live rise of k is applied as a ramp, k growing by e every STIFFNESS_RAMP_S simulated
# seconds: raising k at once releases the compression stored at the old k as a splash. The
# settled default layer (k = 3, 0.35 J) set to k = 30 peaked at 35 J at once, 7.3 J with a
# 0.3 s ramp and 2.2 J with this one (slower than its acoustic relaxation, 4H/c ≈ 0.35 s,
# the water expands as k grows); 3 → 10⁶ at once had made 10⁷ J
STIFFNESS_RAMP_S = 1.0
# a step is not kept if a particle moved farther than this many support radii (the explicit
# limits allow ~0.4), or a density reached this many ρ₀ (3D: m W_poly6(0) ≈ ρ₀, so a kernel
# sum of ~50 particles on one point; model.md's soft k = 3 water thrown at the lid at
# 60 m/s² reaches ~11): finite values that are no longer a fluid
MAX_TRAVEL = 1.0
MAX_DENSITY_RATIO = 50.0
REINIT_FULL = 0.97  # a kernel sum this close to ρ₀ marks a full neighbourhood (``density_reinit_steps``)
# what a redone step restores (the density only where it is evolved: a kernel sum comes back
# from the restored positions, ``sort_and_density``; DFSPH's warm starts, which a failed try
# has added to)
STATE = ("position", "velocity", "accel")
# ``time_step.max_compression``: the compression a step leaves grows about in proportion to
# Δt (3D water dam break, 2 s, before dfsph.CORRECTIONS: 3.0 % largest at λ = 0.3, 1.2–1.9 %
# at λ = 0.15), so Δt is scaled by COMPRESSION_AIM × limit / compression after each step,
# by no less than DT_SCALE_SHRINK and no more than DT_SCALE_GROWTH a step, and never above
# the CFL's Δt
COMPRESSION_AIM = 0.75
DT_SCALE_SHRINK = 0.5
DT_SCALE_GROWTH = 1.1
DT_SCALE_MIN = 0.05
GROWTH = 1.5  # capacity grows by this factor, so droplets cost amortised O(1) per particle


def wall_wrench(earlier, later):
    """Force (N) and torque (N·m, about the tank-frame origin) the fluid exerted on its tank,
    averaged between two states, each (time s, ``Solver.momenta()``, ``Solver.external_impulse``):
    the momentum balance −(ΔP − J_ext)/Δt. The fluid's own forces (pressure, viscosity) act
    in pairs along the line between particles and cancel, so what is left is what the walls
    gave (their terms in the sums, contact and collision safeguard alike), and the water
    pushes back with the opposite. Six numbers (2D: per metre of depth)."""
    (t0, momenta0, impulse0), (t1, momenta1, impulse1) = earlier, later
    return -((np.asarray(momenta1) - momenta0) - (np.asarray(impulse1) - impulse0)) / (t1 - t0)


def check_frame_motion(dim, specific_force, angular_velocity, imu_position):
    """The IMU reading (f m/s², ω rad/s) and IMU position (m) as float 3-tuples, or a ValueError
    saying why a ``dim``-D tank cannot take them (``Solver.set_frame_motion``)."""
    values = [tuple(float(c) for c in v) for v in (specific_force, angular_velocity, imu_position)]
    f, omega, where = values
    if any(len(v) != 3 or not all(math.isfinite(c) for c in v) for v in values):
        raise ValueError(f"frame motion needs finite 3-vectors, got f={f}, ω={omega}, IMU at {where}")
    for name, v, limit, unit in (("specific force |f|", f, FORCING_LIMIT, "m/s²"),
                                 ("angular velocity |ω|", omega, ANGULAR_VELOCITY_LIMIT, "rad/s")):
        if math.hypot(*v) > limit:
            raise ValueError(f"{name} = {math.hypot(*v):.4g} {unit} is above {limit:g} {unit}")
    if dim == 2 and (f[1] != 0.0 or omega[0] != 0.0 or omega[2] != 0.0):
        raise ValueError("a 2D scene (x–z plane) takes f_y = 0 and rotation about y only")
    return f, omega, where


def takes_another_step(now, expected, steps_left, deadline, finish_by=None):
    """``Solver.advance``'s rule at ``now`` (s, perf_counter), the next step expected to take
    ``expected`` s and ``steps_left`` steps to go: take it while it ends, on average, by the
    deadline (at most half a step past it), or while all of them end by ``finish_by``."""
    return now + 0.5 * expected <= deadline or (finish_by is not None and now + steps_left * expected <= finish_by)


class SimulationDiverged(RuntimeError):
    """The state turned non-finite, or finite but no longer a fluid (a particle crossing
    more than a support radius in a step, a density far above ρ₀), even with a much
    smaller time step."""


class ParticleCapacityError(ValueError):
    """Adding particles would exceed the scene's ``max_particles``."""


@dataclass
class Forcing:
    """External accelerations set by the user (tank frame, SI units)."""

    body_acceleration: tuple = (0.0, 0.0, 0.0)  # m/s² on every particle
    swirl: float = 0.0                         # rad/s², about the vertical axis through the tank centre
    vortex_centre: tuple = (0.0, 0.0)          # m, (x, y)
    vortex_radius: float = 0.0                 # m
    vortex_strength: float = 0.0               # m/s², peak tangential acceleration
    # the tank frame's motion, as an IMU fixed to it measures it; None: at rest, the scene's gravity
    specific_force: tuple | None = None         # m/s², f = a − g (REP-145: +g up at rest)
    angular_velocity: tuple = (0.0, 0.0, 0.0)  # rad/s, ω
    imu_position: tuple = (0.0, 0.0, 0.0)      # m, where the IMU sits in the tank frame


# the most compression, in multiples of the scene's PCISPH target, that PCISPH takes over from
# a running WCSPH state: it removes it within one step, and from 9.5 % (the settled default at
# k = 30) or 79 % (k = 3) that threw particles at 10⁵ m/s; from 1.2 % and 2.8 % it ran on
PCISPH_TAKEOVER = 5.0


def check_pressure_solver(scene, current, target, max_compression):
    """Raise ValueError with the reason if ``scene``'s state, run by ``current`` with largest
    compression ``max_compression`` (max ρ/ρ₀ − 1), cannot go on under ``target``. Pure:
    the node checks a parameter set with it before anything is applied."""
    if target not in PRESSURE_SOLVERS:
        raise ValueError(f"pressure solver must be one of {PRESSURE_SOLVERS}, got {target!r}")
    runs = SOLVERS_OF_KERNEL[scene.kernel]
    if target not in runs:
        raise ValueError(f"scene {scene.name} uses kernel {scene.kernel}, which runs "
                         f"{', '.join(runs)}, not {target}")
    limit = PCISPH_TAKEOVER * scene.pcisph.density_error_target
    if target == "pcisph" and current == "wcsph" and max_compression > limit:
        raise ValueError(f"pcisph cannot take over this state live: WCSPH holds it compressed by "
                         f"{100 * max_compression:.1f} % (at most {100 * limit:.0f} %), which PCISPH would "
                         f"remove in one step; start with pressure_solver pcisph, or raise the stiffness first")


def check_fluid_change(scene, fluid, changes) -> FluidParameters:
    """The fluid parameters that ``changes`` (live ones, by name) make of ``fluid`` on
    ``scene``, validated against ``FLUID_PARAMETERS`` and the scene's terms (a term it
    disables cannot be switched on); raises ValueError with the reason. Pure: the node checks
    a whole parameter set with it before anything is applied. A stiffness change is refused
    where no solver that the scene's kernel runs has an equation of state (DFSPH on the cubic
    spline): it would be taken and do nothing."""
    new = fluid.updated(**changes)
    if new.stiffness != fluid.stiffness and all(name in INCOMPRESSIBLE for name in SOLVERS_OF_KERNEL[scene.kernel]):
        raise ValueError(f"scene {scene.name} runs {', '.join(SOLVERS_OF_KERNEL[scene.kernel])} on kernel "
                         f"{scene.kernel}, which is incompressible and has no stiffness k; k is model.md's "
                         f"WCSPH (the thesis scenes, e.g. dam_break_3d)")
    for term, enabled in (("surface_tension", scene.surface_tension_enabled),
                          ("viscosity", scene.viscosity_enabled)):
        value = changes.get(term)
        if value is not None and value > 0.0 and value != getattr(fluid, term) and not enabled:
            raise ValueError(f"scene {scene.name} disables {term.replace('_', ' ')} "
                             f"(terms.{term}: false), so {term} cannot be set")
    return new


# per-particle arrays only DFSPH (the cubic spline) or only WCSPH/PCISPH (Müller's kernels) use
DFSPH_ARRAYS = frozenset({"_wall_gradient", "_predicted_wall_gradient", "_fluid_gradient", "_alpha", "_kappa_density",
                          "_kappa_divergence", "_wall_fraction", "_gradient_squares", "_kappa_ratio",
                          "_backup_kappa_density", "_backup_kappa_divergence", "_wall_reference",
                          "_reference_wall_fraction"})
THESIS_ARRAYS = frozenset({"_velocity_est", "_volume"})
PCISPH_ARRAYS = frozenset({"_accel_pressure", "_accel_np", "_no_pressure", "_predicted_density", "_compression"})
VECTOR_ARRAYS = ("_position", "_velocity", "_accel", "_scratch3", "_velocity_est", "_backup_position",
                 "_backup_velocity", "_backup_accel", "_accel_pressure", "_accel_np", "_predicted",
                 "_drift_velocity", "_wall_gradient", "_predicted_wall_gradient", "_fluid_gradient", "_wall_reference")
SCALAR_ARRAYS = ("_density", "_pressure", "_pressure_term", "_volume", "_no_pressure", "_alpha",
                 "_kappa_density", "_kappa_divergence", "_wall_fraction", "_gradient_squares", "_kappa_ratio",
                 "_predicted_density", "_compression", "_scratch1", "_backup_density", "_backup_kappa_density",
                 "_backup_kappa_divergence", "_reference_wall_fraction")
# int32: particle ids (uint32 in the cloud; their scratch also holds the sort's cells), neighbour counts, rows
INDEX_ARRAYS = ("_ids", "_scratch_ids", "_neighbour_count", "_order")


class Solver:
    """Weakly compressible SPH (model.md) on a scene. Not thread-safe: call from one thread.

    Arrays are read through properties returning views of the active particles
    in the solver's internal (cell-sorted) order; ``particle_ids`` says which
    particle each row is. The pressure-solver modules (``wcsph``, ``pcisph``) step
    the private arrays with the passes below; nothing outside the solver package
    touches them (``set_state`` writes positions and velocities).
    """

    def __init__(self, scene, neighbour_slots=None):
        """``scene``: a ``sph_ros.scene.Scene``; ``neighbour_slots``: the neighbour-list length
        per particle to start with (default ``LIST_HEADROOM`` × the rest lattice's neighbours;
        lists grow whenever one is full)."""
        self.scene = scene
        self._initial_slots = neighbour_slots
        self.dim = scene.dim
        self.grid = neighbours.Grid.over_tank(scene.tank_size, scene.fluid.support_radius)
        self._tiles = np.zeros(self.grid.n_tiles, np.int32)  # the list build's scratch
        self._centre = np.array(scene.tank_size, float) / 2.0
        self._half_extent = self._centre.copy()
        self._tank = np.array(scene.tank_size, float)
        h = scene.fluid.support_radius
        self.kernel_sigma = cubic_constant(self.dim, h)  # σ of the cubic spline (1/m^dim), when used
        self.epoch = -1  # ``reset`` starts the first
        self.reset()

    # ----------------------------------------------------------------- state
    def reset(self, **changes):
        """Back to the scene's initial state and no forcing, with the scene's fluid parameters
        and ``changes`` to them (live ones, checked as ``set_parameters`` does; a state at
        rest stores no compression, so a new stiffness applies at once)."""
        self.fluid = self.scene.fluid
        self.fluid = self.checked_parameters(**changes)
        self.stiffness_target = self.fluid.stiffness  # k the ramp is heading for (m²/s²)
        self.pressure_solver = self.scene.pressure_solver
        self.forcing = Forcing()
        # ∫ (Σ m a_ext, Σ x × m a_ext) dt over the kept steps (N·s, N·m·s): with the fluid's momenta,
        # the walls' share of the load (``wall_wrench``); ``epoch`` counts breaks in that balance
        self.external_impulse = np.zeros(6)
        self.epoch += 1
        self.spacing = lattice_spacing(self.fluid, self.dim, self.scene.kernel)
        fl = self.fluid
        in_sums = self.scene.walls == "volume"
        self._wall_table = (walls.wall_table(self.dim, fl.support_radius, self.spacing, fl.particle_mass,
                                             fl.rest_density) if in_sums else np.zeros((5, 2)))
        self._wall_overlaps = (walls.overlap_tables(self.dim, fl.support_radius, self.spacing, fl.particle_mass,
                                                    fl.rest_density) if in_sums
                               else (np.zeros((2, 2, 2)), np.zeros((2, 2, 2, 2))))
        self._wall_inv_step = (self._wall_table.shape[1] - 1) / fl.support_radius
        # δ·Δt² of PCISPH: fixed by ρ₀, m and h, which never change while running
        self._pcisph_delta = pcisph.delta_coefficient(self.fluid, self.dim, self.spacing)
        points = np.concatenate([lattice_points(b.min, b.max, self.spacing, self.dim,
                                                anchored=self.scene.walls == "volume") for b in self.scene.blocks])
        if len(points) > self.scene.max_particles:
            raise ParticleCapacityError(
                f"scene {self.scene.name} needs {len(points)} particles, above max_particles "
                f"{self.scene.max_particles}")
        self.n = 0
        self._capacity = 0
        self._kappa_dt = 1.0  # s: the Δt of the DFSPH warm-start sums (zero until a first step)
        self._pair_gradient = np.zeros((3, 0), np.float32)  # DFSPH's m ∇W_ij per list slot (dfsph.density_and_factor)
        # neighbour-list slots per particle; grows when one is full
        self._least_slots = int(self._initial_slots or LIST_HEADROOM * lattice_neighbours(
            self.dim, self.spacing, fl.support_radius) + 2)
        self._stride = self._least_slots
        self._next_id = 0
        self._ensure_capacity(len(points))
        self._append(points, np.zeros(3))
        self.time = 0.0
        self.last_dt = 0.0
        self.last_substeps = 0
        self._step_walls = deque(maxlen=STEP_WALL_WINDOW)  # s, the last steps' wall times (``advance``)
        self.steps = 0
        self.retries = 0          # steps redone with a smaller Δt after a non-finite state
        self.dt_floor_hits = 0    # adaptive steps that wanted less than dt_min
        self.shortened_steps = 0  # steps redone shorter for leaving more than time_step.max_compression
        self._dt_scale = 1.0      # of the CFL's Δt, set by the compression a step leaves
        self.last_iterations = 0  # PCISPH corrections or DFSPH density-solve iterations in the last step
        self.last_compression = 0.0  # PCISPH: largest predicted ρ*/ρ₀ − 1; DFSPH: mean predicted compression
        self.last_divergence_iterations = 0   # DFSPH: divergence-solve iterations in the last step
        self.last_divergence_error = 0.0      # DFSPH: mean max(Dρ/Dt, 0) Δt/ρ₀ after them
        self.pass_seconds = dict.fromkeys(("integrate", "sort", "density", "forces", "pressure_solve",
                                           "divergence_solve"), 0.0)
        self.evaluate(0.0)

    def _ensure_capacity(self, needed):
        if needed <= self._capacity:
            return
        if needed > self.scene.max_particles:
            raise ParticleCapacityError(
                f"{needed} particles would exceed max_particles = {self.scene.max_particles}")
        self._allocate(min(self.scene.max_particles, max(needed, int(self._capacity * GROWTH) + 64)))

    def _uses(self, name):
        """Whether this scene and pressure solver use the per-particle array ``name``: each
        kernel family's own, PCISPH's only while it runs, continuity's only in its scenes."""
        if name in DFSPH_ARRAYS:
            return self.scene.kernel == "cubic_spline"
        if name in THESIS_ARRAYS:
            return self.scene.kernel != "cubic_spline"
        if name in PCISPH_ARRAYS:
            return self.pressure_solver == "pcisph"
        if name == "_predicted":
            return self.pressure_solver in INCOMPRESSIBLE
        if name in ("_drift_velocity", "_backup_density"):
            return self.scene.density == "continuity"
        return True

    def _allocate(self, cap):
        """Every per-particle array at ``cap`` rows (0 for one not used now, ``_uses``), the
        first n rows kept; called when the capacity grows and when the pressure solver changes."""
        n, old = self.n, self.__dict__

        def grown(name, shape, dtype):
            new = np.zeros(shape if self._uses(name) else (0, *shape[1:]), dtype)
            if old.get(name) is not None and len(new) and len(old[name]):
                new[:n] = old[name][:n]
            return new

        for names, shape, dtype in ((VECTOR_ARRAYS, (cap, 3), np.float64), (SCALAR_ARRAYS, (cap,), np.float64),
                                    (INDEX_ARRAYS, (cap,), np.int32)):
            for name in names:
                setattr(self, name, grown(name, shape, dtype))
        if cap != self._capacity:
            self._neighbour_list = np.zeros(cap * self._stride, np.int32)
            self._cell_start = np.zeros(self.grid.n_cells + 1, np.int32)
        self._capacity = cap

    def _append(self, points, velocity):
        k = len(points)
        s = slice(self.n, self.n + k)
        self._position[s] = points
        self._velocity[s] = velocity
        self._accel[s] = self.fluid.gravity
        self._density[s] = self.fluid.rest_density  # the continuity equation starts at rest density
        self._kappa_density[s] = self._kappa_divergence[s] = 0.0  # DFSPH's warm start: nothing yet
        self._ids[s] = np.arange(self._next_id, self._next_id + k)
        self._next_id += k
        self.n += k

    @property
    def capacity(self):
        """Allocated particle slots (grows in chunks up to ``scene.max_particles``)."""
        return self._capacity

    @property
    def positions(self):
        """(n, 3) positions, m, tank frame (2D: y = 0)."""
        return self._position[:self.n]

    @property
    def velocities(self):
        """(n, 3) velocities, m/s, at the current time."""
        return self._velocity[:self.n]

    @property
    def accelerations(self):
        """(n, 3) accelerations, m/s², at the current time."""
        return self._accel[:self.n]

    @property
    def densities(self):
        """(n,) densities ρ, kg/m³ (2D: kg/m² per metre of depth)."""
        return self._density[:self.n]

    @property
    def pressures(self):
        """(n,) pressures, Pa: WCSPH's p = k(ρ − ρ₀) (clamped at 0 without negative pressure),
        PCISPH's solved pressure."""
        return self._pressure[:self.n]

    @property
    def pressure_terms(self):
        """(capacity,) p/ρ², Pa·m⁶/kg², as the pressure force reads them (the argument of
        ``force_pass``; rows past ``n`` are unused)."""
        return self._pressure_term

    @property
    def pressure_accelerations(self):
        """(n, 3) PCISPH's corrected pressure accelerations of the last step, m/s²."""
        return self._accel_pressure[:self.n]

    @property
    def particle_ids(self):
        """(n,) stable identity of each row (rows are reordered by cell every step)."""
        return self._ids[:self.n]

    @property
    def neighbour_slots(self):
        """Neighbour-list slots per particle now (one of them is scratch for the branch-free append)."""
        return self._stride

    @property
    def neighbour_counts(self):
        """(n,) neighbours within h of each particle (itself excluded)."""
        return self._neighbour_count[:self.n] - 1

    @property
    def continuity_density(self):
        """True when WCSPH evolves density by the continuity equation (scene ``density``);
        PCISPH always sums it, as its prediction does."""
        return self.scene.density == "continuity" and self.pressure_solver == "wcsph"

    @property
    def pressure_floor(self):
        """Lowest WCSPH pressure, Pa: −inf (model.md keeps p < 0) or 0 (scene ``negative_pressure``)."""
        return -math.inf if self.scene.negative_pressure else 0.0

    @property
    def uses_viscosity(self):
        """True when viscosity is applied: enabled by the scene and μ > 0."""
        return self.scene.viscosity_enabled and self.fluid.viscosity > 0.0

    @property
    def uses_surface_tension(self):
        """True when surface tension is applied: enabled by the scene and σ > 0."""
        return self.scene.surface_tension_enabled and self.fluid.surface_tension > 0.0

    def applied_terms(self, viscosity=None, surface_tension=None):
        """(μ Pa·s, σ N/m) as the force pass applies them: the fluid's, or 0 for a term that is
        off (``viscosity`` / ``surface_tension`` override the scene's ``uses_*``)."""
        use_viscosity = self.uses_viscosity if viscosity is None else viscosity
        use_surface_tension = self.uses_surface_tension if surface_tension is None else surface_tension
        return (self.fluid.viscosity if use_viscosity else 0.0,
                self.fluid.surface_tension if use_surface_tension else 0.0)

    def kinetic_energy(self):
        """Σ ½ m |v|², J (2D: J per metre of depth)."""
        return 0.5 * self.fluid.particle_mass * float(np.sum(self.velocities ** 2))

    def density_error(self):
        """(max, mean) of |ρ/ρ₀ − 1| over all particles."""
        e = np.abs(self.densities / self.fluid.rest_density - 1.0)
        return float(e.max()), float(e.mean())

    # ------------------------------------------------------------ parameters
    def checked_parameters(self, **changes) -> FluidParameters:
        """The fluid parameters ``changes`` would give now; see ``check_fluid_change``."""
        return check_fluid_change(self.scene, self.fluid, changes)

    def set_parameters(self, **changes):
        """Change live fluid parameters between steps (viscosity, surface_tension,
        surface_threshold, stiffness, restitution, gravity); see ``checked_parameters``.
        A refused change raises ValueError and changes nothing. A higher stiffness is
        ramped up (``STIFFNESS_RAMP_S``; ``fluid.stiffness`` is the k in force,
        ``stiffness_target`` where it is going); a lower one applies at once."""
        new = self.checked_parameters(**changes)
        if "stiffness" in changes:
            self.stiffness_target = new.stiffness
            if new.stiffness > self.fluid.stiffness:
                new = replace(new, stiffness=self.fluid.stiffness)
        self.fluid = new
        self.evaluate(0.0)

    def _ramp_stiffness(self, dt):
        if self.stiffness_target > self.fluid.stiffness:
            k = min(self.stiffness_target, self.fluid.stiffness * math.exp(dt / STIFFNESS_RAMP_S))
            self.fluid = replace(self.fluid, stiffness=k)

    def max_compression(self):
        """max ρ/ρ₀ − 1 over the particles (0 with none)."""
        return float(self._density[:self.n].max()) / self.fluid.rest_density - 1.0 if self.n else 0.0

    def set_pressure_solver(self, name):
        """Switch between the pressure solvers of the scene's kernel between steps (Müller's:
        ``wcsph``, model.md's p = k(ρ − ρ₀), and ``pcisph``; the spline's: ``dfsph`` and
        ``pcisph``; ``check_pressure_solver`` says what is refused)."""
        check_pressure_solver(self.scene, self.pressure_solver, name, self.max_compression())
        if name == "dfsph" and self.pressure_solver != "dfsph":
            self._kappa_density[:self.n] = self._kappa_divergence[:self.n] = 0.0  # no warm start from before
        elif name != "dfsph":  # no divergence solve to report (/diagnostics, Rerun) until DFSPH runs again
            self.last_divergence_iterations, self.last_divergence_error = 0, 0.0
        self.pressure_solver = name
        self._allocate(self._capacity)  # PCISPH's arrays, or none of them
        self.evaluate(0.0)

    def set_state(self, positions=None, velocities=None):
        """Overwrite the positions (m, inside the tank) and/or velocities (m/s) of all
        particles, (n, 3) rows in the current order (``particle_ids``), then re-evaluate
        density and accelerations. Raises ValueError and changes nothing if a value is
        non-finite, outside the tank, or off the x–z plane in 2D."""
        new = {}
        for name, value in (("positions", positions), ("velocities", velocities)):
            if value is None:
                continue
            value = np.asarray(value, float)
            if value.shape != (self.n, 3) or not np.isfinite(value).all():
                raise ValueError(f"{name} must be a finite ({self.n}, 3) array, got shape {value.shape}")
            if self.dim == 2 and (value[:, 1] != 0.0).any():
                raise ValueError(f"a 2D scene lives at y = 0: {name}[:, 1] must be 0")
            new[name] = value
        if "positions" in new and ((new["positions"] < 0.0) | (new["positions"] > self.scene.tank_size)).any():
            raise ValueError(f"positions must lie inside the tank {self._tank_text()}")
        for name, value in new.items():
            getattr(self, name)[:] = value
        self.epoch += 1
        self.evaluate(0.0)

    # ------------------------------------------------------------- forcing
    def set_body_acceleration(self, linear=(0.0, 0.0, 0.0), swirl=0.0):
        """Push the whole fluid: ``linear`` m/s² (3-vector, tank frame) and ``swirl``
        rad/s² about the vertical axis through the tank centre, each within
        ±``FORCING_LIMIT``. The accelerations (and so the next Δt) follow at once."""
        linear = tuple(float(c) for c in linear)
        swirl = float(swirl)
        if len(linear) != 3 or not all(math.isfinite(c) and abs(c) <= FORCING_LIMIT for c in linear + (swirl,)):
            raise ValueError(f"body acceleration must be finite and within ±{FORCING_LIMIT:g} m/s² "
                             f"(swirl ±{FORCING_LIMIT:g} rad/s²), got linear={linear}, swirl={swirl}")
        if self.dim == 2 and (linear[1] != 0.0 or swirl != 0.0):
            raise ValueError("a 2D scene (x–z plane) takes no y acceleration and no swirl")
        if (linear, swirl) != (self.forcing.body_acceleration, self.forcing.swirl):
            self.forcing.body_acceleration, self.forcing.swirl = linear, swirl
            self.evaluate(0.0)

    def set_vortex(self, x, y, radius, strength):
        """Stir from above: tangential acceleration (peak ``strength`` m/s², within
        ±``FORCING_LIMIT``, counter-clockwise seen from above for > 0) on the fluid within
        ``radius`` m of the vertical line at (x, y). 3D scenes only."""
        values = (float(x), float(y), float(radius), float(strength))
        if not all(math.isfinite(v) for v in values) or radius <= 0.0 or abs(strength) > FORCING_LIMIT:
            raise ValueError(f"vortex needs finite values, radius > 0 and strength within "
                             f"±{FORCING_LIMIT:g} m/s², got {values}")
        if self.dim == 2:
            raise ValueError("a 2D scene has no vertical axis to stir about")
        if not self._inside((x, y, 0.0), axes=(0, 1)):
            raise ValueError(f"vortex centre ({x:g}, {y:g}) m is outside the tank {self._tank_text()}")
        f = self.forcing
        if (f.vortex_centre, f.vortex_radius, f.vortex_strength) != (values[:2], values[2], values[3]):
            f.vortex_centre, f.vortex_radius, f.vortex_strength = values[:2], values[2], values[3]
            self.evaluate(0.0)

    def clear_vortex(self):
        if self.forcing.vortex_strength != 0.0:
            self.forcing.vortex_strength = 0.0
            self.evaluate(0.0)

    def _tank_text(self):
        axes = "xyz" if self.dim == 3 else "xz"
        return " × ".join(f"[0, {self.scene.tank_size['xyz'.index(a)]:g}]" for a in axes) + f" m ({axes})"

    def rest_capacity(self):
        """Particles the tank holds at the lattice spacing: at most this many fit at rest density."""
        axes = (0, 1, 2) if self.dim == 3 else (0, 2)
        return int(np.prod([lattice_count(self.scene.tank_size[a], self.spacing) for a in axes]))

    def _inside(self, point, axes):
        return all(0.0 <= point[a] <= self.scene.tank_size[a] for a in axes)

    def fit_droplet(self, centre, radius):
        """The centre (m) nearest to ``centre`` at which a ball of ``radius`` m lies inside the
        tank: ``centre`` itself where the ball fits, else moved in along each axis it pokes out
        of. ValueError if the ball lies wholly outside the tank (its centre more than a radius
        beyond a wall) or is wider than the tank."""
        fitted = np.array(centre, float)
        for a in ((0, 1, 2) if self.dim == 3 else (0, 2)):
            size = self.scene.tank_size[a]
            if not -radius <= fitted[a] <= size + radius:
                raise ValueError(f"droplet of radius {radius:g} m at {np.asarray(centre).tolist()} m lies "
                                 f"outside the tank {self._tank_text()}")
            if 2.0 * radius > size:
                raise ValueError(f"droplet of radius {radius:g} m is wider than the tank {self._tank_text()}")
            fitted[a] = min(max(fitted[a], radius), size - radius)
        return fitted

    def add_droplet(self, centre, radius, velocity=(0.0, 0.0, 0.0)):
        """Add a ball (2D: disc) of fluid of ``radius`` m at ``centre`` (tank frame, m) moving
        at ``velocity`` m/s, on the lattice of the initial blocks; only its points at least one
        spacing from every particle are added (a drop poured onto the surface or into a splash
        fills the room there is), so no new particle sits closer than the rest spacing. A ball
        that reaches past a wall or the lid is first moved in until it fits (``fit_droplet``: a
        drop poured in at the lid lands under it). Refused with a ValueError saying why
        (ParticleCapacityError past ``max_particles``), changing nothing, if the radius is below
        the particle spacing, the ball lies wholly outside the tank or is wider than it, it has
        no point a spacing from the water (it is in the water), the tank would then hold more
        than ``rest_capacity``, or a 2D scene gets y ≠ 0. Returns the particles added."""
        centre = np.array(centre, float)
        velocity = np.array(velocity, float)
        radius = float(radius)
        if centre.shape != (3,) or velocity.shape != (3,) or not (
                np.isfinite(centre).all() and np.isfinite(velocity).all() and math.isfinite(radius)):
            raise ValueError(f"droplet needs finite 3-vectors, got centre={centre}, velocity={velocity}")
        if radius <= 0.0:
            raise ValueError(f"droplet radius must be positive, got {radius:g} m")
        if radius < self.spacing:
            raise ValueError(f"droplet radius {radius:g} m is smaller than the particle spacing "
                             f"{self.spacing:g} m")
        if self.dim == 2 and (centre[1] != 0.0 or velocity[1] != 0.0):
            raise ValueError(f"a 2D scene lives at y = 0 (x–z plane); got y = {centre[1]:g} m, "
                             f"vy = {velocity[1]:g} m/s")
        centre = self.fit_droplet(centre, radius)
        box = lattice_points(centre - radius, centre + radius, self.spacing, self.dim)
        points = box[((box - centre) ** 2).sum(1) <= radius * radius]
        if self.n + len(points) > self.rest_capacity():  # the whole ball, before any of it is left out
            raise ValueError(f"the tank holds at most {self.rest_capacity()} particles at rest density; "
                             f"it has {self.n}, the droplet would add {len(points)}")
        # the water within a spacing of the ball (a box test first: the distances are then few)
        close = self.positions[(np.abs(self.positions - centre) <= radius + self.spacing).all(1)]
        if len(close):  # in blocks of points, so that a large ball by a full tank stays small in memory
            gap = np.concatenate([((block[:, None, :] - close[None, :, :]) ** 2).sum(2).min(1)
                                  for block in np.array_split(points, max(1, len(points) // 64))])
            points = points[gap >= (self.spacing * (1.0 - SPACING_ROUNDING)) ** 2]
            if not len(points):
                raise ValueError(f"droplet of radius {radius:g} m at {centre.tolist()} m is in the water: "
                                 f"none of it lies a spacing from every particle; drop it into empty space")
        self._ensure_capacity(self.n + len(points))
        self._append(points, velocity)
        self.epoch += 1
        self.evaluate(0.0)
        return len(points)

    def set_frame_motion(self, specific_force, angular_velocity=(0.0, 0.0, 0.0), imu_position=(0.0, 0.0, 0.0)):
        """Move the tank frame as an IMU fixed to it (axes aligned with the tank's) measures it:
        ``specific_force`` f = a − g m/s² (REP-145: (0, 0, +9.81) at rest) and angular velocity
        ω rad/s, the IMU at ``imu_position`` m. The fluid then feels
        −f − α × r − ω × (ω × r) − 2 ω × v (r = x − imu_position) in place of the scene's
        gravity; body acceleration, swirl and vortex still add. The Euler term −α × r acts as
        its integral over the time since the last reading, Δv = −Δω × r, given when the new ω
        arrives: exact in momentum whatever the readings' spacing, and no α to differentiate
        from noisy readings. |f| within ``FORCING_LIMIT``, |ω| within
        ``ANGULAR_VELOCITY_LIMIT``; a 2D scene (x–z plane) takes f_y = 0 and ω about y only."""
        f, omega, where = check_frame_motion(self.dim, specific_force, angular_velocity, imu_position)
        fo = self.forcing
        if (f, omega, where) != (fo.specific_force, fo.angular_velocity, fo.imu_position):
            self._turn_frame(omega, where)
            fo.specific_force, fo.imu_position = f, where
            self.evaluate(0.0)

    def clear_frame_motion(self):
        """The tank at rest again: the scene's gravity, no rotation (the water keeps its motion
        in the room: ω's stop is a −Δω × r like any other change)."""
        if self.forcing.specific_force is not None:
            self._turn_frame((0.0, 0.0, 0.0), self.forcing.imu_position)
            self.forcing.specific_force = None
            self.evaluate(0.0)

    def _turn_frame(self, omega, where):
        """ω becomes ``omega``: the velocities relative to the frame change by −Δω × (x − p),
        an external impulse (counted in ``external_impulse``, so not in the walls' load)."""
        change = np.subtract(omega, self.forcing.angular_velocity)
        self.forcing.angular_velocity = tuple(omega)
        if not change.any() or not self.n:
            return
        kick = -np.cross(change, self._position[:self.n] - np.asarray(where))
        self._velocity[:self.n] += kick
        self.external_impulse += self._moments(kick)

    def forcing_vector(self):
        """float64[FORCING_SIZE], laid out as ``forces.external_acceleration`` reads it."""
        f = self.forcing
        gravity = self.fluid.gravity if f.specific_force is None else tuple(-c for c in f.specific_force)
        return np.array([*gravity, *f.body_acceleration, f.swirl, self._centre[0],
                         self._centre[1], *f.vortex_centre, f.vortex_radius, f.vortex_strength,
                         *f.angular_velocity, *f.imu_position])

    def momenta(self):
        """The fluid's momentum Σ m v (kg·m/s) and angular momentum Σ x × m v about the tank-frame
        origin (kg·m²/s), six numbers (2D: per metre of depth)."""
        return self._moments(self._velocity[:self.n])

    def _moments(self, per_particle):
        """(Σ m u, Σ x × m u) of one 3-vector u a particle (velocity, velocity change)."""
        m = self.fluid.particle_mass
        return np.concatenate([m * per_particle.sum(0), m * np.cross(self._position[:self.n], per_particle).sum(0)])

    # -------------------------------------------------------------- stepping
    def evaluate(self, dt_half, continuity_dt=0.0):
        """Sort by cell, then density and accelerations at the current positions; ``dt_half``
        (s) extrapolates the half-step velocities to this time for viscosity, and with the
        continuity equation density advances by ``continuity_dt`` (s). With PCISPH the
        accelerations leave out pressure (it is solved for within each step)."""
        self.sort_and_density(continuity_dt)
        pressure_term = self._pressure_term if self.pressure_solver == "wcsph" else self._no_pressure
        self.force_pass(dt_half, self._scratch3, pressure_term)
        self._accel, self._scratch3 = self._scratch3, self._accel

    def sort_and_density(self, continuity_dt=0.0):
        """Counting-sort the particles by cell (every per-particle array follows), then build
        the neighbour lists and density (summed, or with the continuity equation advanced by
        ``continuity_dt`` s, 0 keeping it) and pressure at the current positions."""
        t0 = time.perf_counter()
        n, grid = self.n, self.grid
        cubic_spline = self.scene.kernel == "cubic_spline"
        # the ids' scratch holds the cells until the ids are permuted into it below
        neighbours.sort_by_cell(self._position, n, grid, self._scratch_ids, self._cell_start, self._order)
        rows = [("_position", "_scratch3"), ("_velocity", "_scratch3"), ("_accel", "_scratch3"),
                ("_ids", "_scratch_ids"), ("_density", "_scratch1")]
        if self.continuity_density:
            rows.append(("_drift_velocity", "_scratch3"))
        if self.pressure_solver == "dfsph":  # the warm starts follow their particles
            rows += [("_kappa_density", "_scratch1"), ("_kappa_divergence", "_scratch1")]
        elif cubic_spline and self.pressure_solver == "pcisph":  # its solved p, the state's output pressure
            rows.append(("_pressure", "_scratch1"))
        for name, scratch in rows:
            source, target = getattr(self, name), getattr(self, scratch)
            neighbours.permute_rows(source, self._order, n, target)
            setattr(self, name, target)
            setattr(self, scratch, source)
        t1 = time.perf_counter()
        fl, kc = self.fluid, kernel_constants(self.dim, self.fluid.support_radius)
        if not self.continuity_density:
            continuity_dt, reinit = 0.0, -np.inf  # summation: the kernel sum everywhere
        else:
            # continuity density re-initialised where the neighbourhood is full (the kernel sum
            # there reaches REINIT_FULL ρ₀): the free surface keeps its evolved ρ, which a short
            # kernel sum would take pressure from (the dam-break front fell behind, RMS 0.10 → 0.32)
            reinit = REINIT_FULL * fl.rest_density if continuity_dt > 0.0 and self._density_reinit_due() else np.inf
        while True:
            neighbours.build_lists(self._position, n, self._cell_start, *grid.args(), fl.support_radius,
                                   self._neighbour_list, self._stride, self._neighbour_count, self._tiles)
            most = int(self._neighbour_count[:n].max()) if n else 0
            # the last slot is the append's scratch: a full list overflowed and grows; lists
            # under half full (a compressed moment has passed) shrink, to no less than at the start
            full = most >= self._stride
            if not full and (most >= self._stride // 2 or self._stride <= self._least_slots):
                break
            self._stride = max(int(most * LIST_GROWTH) + 2, self._least_slots)  # and search again
            self._neighbour_list = np.zeros(self._capacity * self._stride, np.int32)
        if cubic_spline:  # DFSPH, ρ and α
            if self._pair_gradient.shape[1] != self._neighbour_list.size:  # 4 B a component suffice
                self._pair_gradient = np.zeros((3, self._neighbour_list.size), np.float32)
            dfsph.density_and_factor(self._position, n, self._neighbour_list, self._stride, self._neighbour_count,
                                     fl.support_radius, fl.particle_mass, self.kernel_sigma, fl.rest_density,
                                     *self.wall_args(), self._density, self._alpha, self._pair_gradient,
                                     self._wall_gradient, self._wall_fraction, self._fluid_gradient,
                                     self._gradient_squares)
        else:
            forces.density_pressure(self._position, n, self._neighbour_list, self._stride, self._neighbour_count,
                                    fl.support_radius, fl.particle_mass, kc.poly6, kc.spiky, fl.rest_density,
                                    fl.stiffness, self.pressure_floor, continuity_dt, reinit, self._drift_velocity,
                                    self._density, self._pressure, self._pressure_term, self._volume)
        self.pass_seconds["sort"] += t1 - t0
        self.pass_seconds["density"] += time.perf_counter() - t1

    def _restored_state(self):
        """``STATE`` and what this scene and pressure solver add to it for a redone step."""
        extra = ("density",) if self.scene.density == "continuity" else ()
        if self.pressure_solver == "dfsph":
            extra += ("kappa_density", "kappa_divergence")
        return STATE + extra

    def _density_reinit_due(self):
        """Whether this step's evolved density is replaced by the kernel sum (every
        ``density_reinit_steps`` steps), so that it cannot drift from the positions."""
        every = self.scene.density_reinit_steps
        return every > 0 and (self.steps + 1) % every == 0

    def wall_args(self):
        """(walls in the sums, tank size, dim, plane table, 1/table step, edge and corner tables):
        what the pair loops need of the walls (``walls`` module)."""
        return (self.scene.walls == "volume", self._tank, self.dim, self._wall_table, self._wall_inv_step,
                *self._wall_overlaps)

    def force_pass(self, dt_half, out, pressure_term, viscosity=None, surface_tension=None,
                   forcing=True):
        """One force pass (``forces.accelerations``) into ``out`` with the pressure of
        ``pressure_term`` (p/ρ², zeros for none); ``viscosity`` / ``surface_tension`` override
        whether those terms are applied (default: the scene's ``uses_*``), ``forcing`` whether gravity
        and the user's forces act."""
        t0 = time.perf_counter()
        if self.scene.kernel == "cubic_spline":  # the spline's non-pressure accelerations (no pressure term)
            dfsph.nonpressure_pass(self, out)
            self.pass_seconds["forces"] += time.perf_counter() - t0
            return
        n, fl = self.n, self.fluid
        kc = kernel_constants(self.dim, fl.support_radius)
        integration.kick(self._velocity, self._accel, n, dt_half, self._velocity_est)
        forces.accelerations(self._position, self._velocity_est, pressure_term, self._volume,
                             self._density, n, self._neighbour_list, self._stride,
                             self._neighbour_count, fl.support_radius, fl.particle_mass, kc.poly6,
                             kc.spiky, kc.viscosity_laplacian, float(self.dim),
                             *self.applied_terms(viscosity, surface_tension), fl.surface_threshold,
                             self.forcing_vector() if forcing else np.zeros(FORCING_SIZE), out)
        self.pass_seconds["forces"] += time.perf_counter() - t0

    def stable_time_step(self):
        """Δt (s) the explicit limits allow now (model.md): CFL, viscous and force limits.

        With PCISPH there is no equation of state (no sound speed in the CFL limit) and the
        force limit uses the non-pressure accelerations: the pressure is solved for."""
        incompressible = self.pressure_solver in INCOMPRESSIBLE
        spline = self.scene.kernel == "cubic_spline"
        # the non-pressure accelerations: in _accel on the spline (kept at the state), PCISPH's own on Müller's
        accel = self._accel_np if self.pressure_solver == "pcisph" and not spline else self._accel
        vmax, amax, _ = integration.motion_extremes(self._velocity, accel, self.n)
        nu = self.applied_terms()[0] / self.fluid.rest_density
        stiffness = 0.0 if incompressible else self.fluid.stiffness
        # on the spline the CFL is on the particle spacing (Bender & Koschier: λ d/|v|max, d the diameter)
        length = self.spacing if spline else self.fluid.support_radius
        dt = integration.stable_time_step(self.fluid.support_radius, stiffness, nu, vmax, amax,
                                          self.scene.time_step.cfl_factor, cfl_length=length)
        omega = math.hypot(*self.forcing.angular_velocity)
        return min(dt, ROTATION_PER_STEP / (2.0 * omega)) if omega > 0.0 else dt

    def _next_dt(self):
        ts = self.scene.time_step
        if ts.mode == "fixed":
            return ts.dt
        dt = min(ts.dt, self.stable_time_step() * self._dt_scale)
        if self.pressure_solver == "pcisph" and self.scene.pcisph.max_dt:
            dt = min(dt, self.scene.pcisph.max_dt)
        if dt < ts.dt_min:
            self.dt_floor_hits += 1
            return ts.dt_min
        return dt

    def _checked_dt(self, dt):
        dt = float(dt)
        largest = self.scene.time_step.dt
        if not math.isfinite(dt):
            raise ValueError(f"time step must be finite, got {dt}")
        if dt <= 0.0:
            raise ValueError(f"time step must be positive, got {dt:g} s")
        if dt > largest * (1.0 + STEP_ROUNDING):
            raise ValueError(f"time step {dt:g} s is above the scene's largest, time_step.dt = {largest:g} s")
        return dt

    def step(self, dt=None):
        """Advance one time step (``dt`` s, default from the scene's time-step control);
        returns the Δt actually taken."""
        dt = self._next_dt() if dt is None else self._checked_dt(dt)
        n = self.n
        state = self._restored_state()
        for name in state:
            np.copyto(getattr(self, f"_backup_{name}")[:n], getattr(self, f"_{name}")[:n])
        backup_ids, kappa_dt = self._ids[:n].copy(), self._kappa_dt
        # what gravity, the frame and the user's forcing exert in this step, taken at its start
        # (as the symplectic Euler of DFSPH and PCISPH applies it; WCSPH's leap-frog averages
        # the step's two ends, which differ only while the load changes); a retry starts there too
        external = np.array(forces.external_wrench(self._position, self._velocity, self.fluid.particle_mass,
                                                   n, self.forcing_vector()))
        retries = shortened = 0
        while True:
            failure, compression = self._try_step(dt)
            shorter = self._shorter_for_compression(dt, compression, shortened) if failure is None else None
            if failure is None and shorter is None:
                if retries and self.scene.time_step.max_compression and self.pressure_solver in INCOMPRESSIBLE:
                    # the next steps start from the Δt that held and grow back (``_shorter_for_compression``)
                    self._dt_scale = max(DT_SCALE_MIN, min(self._dt_scale, dt / self.stable_time_step()))
                self.external_impulse += dt * external
                self.time += dt
                self.steps += 1
                self.last_dt = dt
                self._ramp_stiffness(dt)
                return dt
            for name in state:
                np.copyto(getattr(self, f"_{name}")[:n], getattr(self, f"_backup_{name}")[:n])
            self._ids[:n], self._kappa_dt = backup_ids, kappa_dt
            # the failed try re-sorted the rows: lists, volumes and p/ρ² must match the restored
            # rows again (continuity density and PCISPH read them); an evolved ρ is kept as
            # restored, a summed one comes out as it was
            self.sort_and_density(0.0)
            if failure is None:
                shortened += 1
                self.shortened_steps += 1
                dt = shorter
                continue
            retries += 1
            self.retries += 1  # counted as before: each failed try, the last one included
            if retries > MAX_RETRIES:
                break
            dt /= 4.0
        self.evaluate(0.0)
        raise SimulationDiverged(
            f"scene {self.scene.name}: {failure} at t = {self.time:.6g} s even with "
            f"Δt = {dt:.3g} s after {MAX_RETRIES} retries; the explicit solver cannot integrate "
            f"k = {self.fluid.stiffness:g} m²/s², μ = {self.fluid.viscosity:g} Pa·s with these settings")

    def _shorter_for_compression(self, dt, compression, shortened):
        """After a kept try of Δt = ``dt`` that left ``compression`` (max ρ/ρ₀ − 1): the
        shorter Δt to redo it with, where the scene's ``time_step.max_compression`` is set and
        the try left a particle more compressed than that (at most MAX_RETRIES times a step,
        and never below dt_min), else None. Either way the next steps' Δt scale is moved
        towards COMPRESSION_AIM × the limit."""
        ts = self.scene.time_step
        limit = ts.max_compression
        if not limit or self.pressure_solver not in INCOMPRESSIBLE:
            return None
        factor = min(DT_SCALE_GROWTH, max(DT_SCALE_SHRINK, COMPRESSION_AIM * limit / max(compression, 1e-12)))
        self._dt_scale = min(1.0, max(DT_SCALE_MIN, self._dt_scale * factor))
        if compression <= limit or shortened == MAX_RETRIES or dt * factor < ts.dt_min:
            return None
        return dt * factor

    def _try_step(self, dt):
        """One try of a step: (the reason it is not kept or None, the max ρ/ρ₀ − 1 it left)."""
        drift_speed = PRESSURE_STEPS[self.pressure_solver](self, dt)
        vmax, _, bad = integration.motion_extremes(self._velocity, self._accel, self.n)
        if bad:
            return "the state turned non-finite", math.nan
        h = self.fluid.support_radius
        vmax = max(vmax, drift_speed)  # a wall may have stopped a particle that crossed the tank
        if vmax * dt > MAX_TRAVEL * h:
            return f"a particle moved {vmax * dt / h:.3g} support radii in one step (|v| = {vmax:.3g} m/s)", math.nan
        compression = self.max_compression()
        if 1.0 + compression > MAX_DENSITY_RATIO:
            return f"a density reached {1.0 + compression:.3g} ρ₀", compression
        return None, compression

    def advance(self, duration, deadline=None, finish_by=None):
        """Advance by ``duration`` simulated seconds in as many steps as Δt needs, the last two
        sharing the time left evenly, so that it lands exactly without a sliver of a step
        (DFSPH corrects a compression δ within one step, at a speed ~ δ h / Δt: a 10⁻⁵ s
        landing step threw particles at 20–57 m/s); returns the number of steps.

        ``deadline`` (a ``time.perf_counter()`` value) stops early, after at least one step,
        leaving the rest of ``duration`` unsimulated: a real-time caller then falls behind in
        simulated time instead of piling up lag, and gets a state each period. The next step
        is taken while it would end, on average, by the deadline (no more than half its
        expected length past it, so that cut advances end at the deadline on average, not a
        step short of it), or while all the steps left would end by ``finish_by`` (a later
        time: a duration that nearly fits is finished rather than cut). A step is expected to
        last as long as the last one or the median of the last ``STEP_WALL_WINDOW``,
        whichever is less: one step stalled by another process (10–20 ms against 1 ms) then
        does not cut a period the solver has time to finish, and a first step that compiled
        is soon forgotten."""
        if not (math.isfinite(duration) and duration >= 0.0):
            raise ValueError(f"duration must be finite and ≥ 0, got {duration}")
        end = self.time + duration
        substeps = 0
        while self.time < end - 1e-12:
            t0 = time.perf_counter()
            left, stable = end - self.time, self._next_dt()
            # the last two steps share what is left (up to 10⁻⁶ over the stable Δt rather than a sliver)
            self.step(stable if left > 2.0 * stable else left / max(1, math.ceil(left / stable - STEP_ROUNDING)))
            substeps += 1
            now = time.perf_counter()
            last = now - t0
            self._step_walls.append(last)
            if deadline is not None and self.time < end - 1e-12 and not takes_another_step(
                    now, min(last, statistics.median(self._step_walls)),
                    math.ceil((end - self.time) / self.last_dt - STEP_ROUNDING), deadline, finish_by):
                break
        if substeps and self.time >= end - 1e-12:
            self.time = end  # remove the rounding of the summed steps
        self.last_substeps = substeps
        return substeps
