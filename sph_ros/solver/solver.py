"""The WCSPH solver of model.md: state, one step, and the interaction API.

``Solver.step`` reads as the algorithm (model.md 4.3 with leap-frog 5.1–5.3):
choose Δt; kick ½Δt; drift and collide; sort by cell; density and pressure;
accelerations; kick ½Δt; check the state is finite. A non-finite state is
never kept: the step is undone and redone with Δt/4, and after
``MAX_RETRIES`` such tries ``SimulationDiverged`` is raised.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from . import forces, integration, neighbours, pcisph
from .kernels import kernel_constants
from .parameters import FluidParameters

MAX_RETRIES = 6
STATE = ("position", "velocity", "accel", "density")  # what a redone step restores
GROWTH = 1.5  # capacity grows by this factor, so droplets cost amortised O(1) per particle


class SimulationDiverged(RuntimeError):
    """The state turned non-finite even with a much smaller time step."""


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


def lattice_spacing(fluid: FluidParameters, dim: int) -> float:
    """Spacing of a square/cubic lattice whose kernel-sum density (4.17) equals ρ₀, m.

    The rest spacing (m/ρ₀)^(1/dim) gives a lattice density a few per cent off
    ρ₀ (3D defaults: 961 kg/m³); starting from this spacing instead keeps the
    initial block at rest rather than contracting."""
    h = fluid.support_radius
    c = kernel_constants(dim, h).poly6
    d2 = (lattice_offsets(dim, int(h / fluid.rest_spacing(dim)) + 3) ** 2).sum(1)

    def density(s):
        q = np.clip(h * h - d2 * s * s, 0.0, None)
        return fluid.particle_mass * c * (q ** 3).sum()

    lo, hi = 0.5 * fluid.rest_spacing(dim), 2.0 * fluid.rest_spacing(dim)
    for _ in range(60):  # density falls with spacing: bisect
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if density(mid) > fluid.rest_density else (lo, mid)
    return 0.5 * (lo + hi)


def lattice_offsets(dim, reach):
    """(m, 3) offsets, in lattice spacings, of a square (2D: x–z) or cubic lattice within
    ``reach`` spacings along each axis."""
    r = np.arange(-reach, reach + 1)
    grid = np.stack(np.meshgrid(*([r] * dim), indexing="ij"), -1).reshape(-1, dim).astype(float)
    out = np.zeros((len(grid), 3))
    out[:, [0, 2] if dim == 2 else [0, 1, 2]] = grid
    return out


def lattice_points(lo, hi, spacing, dim):
    """Points of a lattice of exactly ``spacing`` (m) inside the box [lo, hi] (3-vectors, m),
    centred in it: as many as fit, so the fluid starts at rest density, never compressed
    (stretching the lattice to fill the box would start it up to 1/count compressed)."""
    axes = []
    for k in range(3):
        if dim == 2 and k == 1:
            axes.append(np.zeros(1))
            continue
        extent = hi[k] - lo[k]
        count = max(1, int(extent / spacing + 1e-9))
        margin = 0.5 * (extent - count * spacing)
        axes.append(lo[k] + margin + (np.arange(count) + 0.5) * spacing)
    grid = np.meshgrid(*axes, indexing="ij")
    return np.stack([g.ravel() for g in grid], 1)


class Solver:
    """Weakly compressible SPH (model.md) on a scene. Not thread-safe: call from one thread.

    Arrays are read through properties returning views of the active particles
    in the solver's internal (cell-sorted) order; ``particle_ids`` says which
    particle each row is.
    """

    def __init__(self, scene, neighbour_slots=64):
        """``scene``: a ``sph_ros.scene.Scene``; ``neighbour_slots``: the neighbour-list length
        per particle to start with (lists grow whenever one is full)."""
        self.scene = scene
        self._initial_slots = int(neighbour_slots)
        self.dim = scene.dim
        self.grid = neighbours.Grid.over_tank(scene.tank_size, scene.fluid.support_radius)
        self._centre = np.array(scene.tank_size, float) / 2.0
        self._half_extent = self._centre.copy()
        self.reset()

    @classmethod
    def from_scene(cls, name_or_path="dam_break_3d", overrides=None):
        """Load a scene by name or path (see ``sph_ros.scene.load_scene``) and build a solver."""
        from ..scene import load_scene  # here, not at the top: scene.py imports the parameters
        return cls(load_scene(name_or_path, overrides))

    # ----------------------------------------------------------------- state
    def reset(self):
        """Back to the scene's initial state, its parameters and no forcing."""
        self.fluid = self.scene.fluid
        self.pressure_solver = self.scene.pressure_solver
        self.forcing = Forcing()
        self.spacing = lattice_spacing(self.fluid, self.dim)
        # δ·Δt² of PCISPH: fixed by ρ₀, m and h, which never change while running
        self._pcisph_delta = pcisph.delta_coefficient(self.fluid, self.dim, self.spacing)
        points = np.concatenate([lattice_points(b.min, b.max, self.spacing, self.dim)
                                 for b in self.scene.blocks])
        if len(points) > self.scene.max_particles:
            raise ParticleCapacityError(
                f"scene {self.scene.name} needs {len(points)} particles, above max_particles "
                f"{self.scene.max_particles}")
        self.n = 0
        self._capacity = 0
        self._stride = self._initial_slots  # neighbour-list slots per particle; grows when one is full
        self._next_id = 0
        self._ensure_capacity(len(points))
        self._append(points, np.zeros(3))
        self.time = 0.0
        self.last_dt = 0.0
        self.last_substeps = 0
        self.steps = 0
        self.retries = 0          # steps redone with a smaller Δt after a non-finite state
        self.dt_floor_hits = 0    # adaptive steps that wanted less than dt_min
        self.last_iterations = 0  # PCISPH corrections in the last step
        self.last_compression = 0.0  # PCISPH: largest predicted ρ*/ρ₀ − 1 after the last step
        self.pass_seconds = dict.fromkeys(("integrate", "sort", "density", "forces", "pressure_solve"), 0.0)
        self._evaluate(0.0)

    def _ensure_capacity(self, needed):
        if needed <= self._capacity:
            return
        if needed > self.scene.max_particles:
            raise ParticleCapacityError(
                f"{needed} particles would exceed max_particles = {self.scene.max_particles}")
        cap = min(self.scene.max_particles, max(needed, int(self._capacity * GROWTH) + 64))
        n = self.n

        def grown(old, shape, dtype=np.float64):
            new = np.zeros(shape, dtype)
            if old is not None:
                new[:n] = old[:n]
            return new

        old = self.__dict__
        for name in ("_position", "_velocity", "_accel", "_scratch3", "_velocity_est", "_backup_position",
                     "_backup_velocity", "_backup_accel", "_accel_pressure", "_accel_np", "_predicted",
                     "_drift_velocity"):
            setattr(self, name, grown(old.get(name), (cap, 3)))
        for name in ("_density", "_pressure", "_pressure_term", "_volume", "_no_pressure",
                     "_predicted_density", "_compression", "_scratch1", "_backup_density"):
            setattr(self, name, grown(old.get(name), cap))
        for name in ("_ids", "_scratch_ids", "_neighbour_count", "_cell", "_order"):
            setattr(self, name, grown(old.get(name), cap, np.int64))
        self._neighbour_list = np.zeros(cap * self._stride, np.int32)
        self._cell_start = np.zeros(self.grid.n_cells + 1, np.int64)
        self._capacity = cap

    def _append(self, points, velocity):
        k = len(points)
        s = slice(self.n, self.n + k)
        self._position[s] = points
        self._velocity[s] = velocity
        self._accel[s] = self.fluid.gravity
        self._density[s] = self.fluid.rest_density  # the continuity equation starts at rest density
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
        """True when the viscous pass runs: enabled by the scene and μ > 0."""
        return self.scene.viscosity_enabled and self.fluid.viscosity > 0.0

    @property
    def uses_surface_tension(self):
        """True when the colour-field pass runs: enabled by the scene and σ > 0."""
        return self.scene.surface_tension_enabled and self.fluid.surface_tension > 0.0

    def kinetic_energy(self):
        """Σ ½ m |v|², J (2D: J per metre of depth)."""
        return 0.5 * self.fluid.particle_mass * float(np.sum(self.velocities ** 2))

    def density_error(self):
        """(max, mean) of |ρ/ρ₀ − 1| over all particles."""
        e = np.abs(self.densities / self.fluid.rest_density - 1.0)
        return float(e.max()), float(e.mean())

    # ------------------------------------------------------------ parameters
    def checked_parameters(self, **changes) -> FluidParameters:
        """The fluid parameters ``changes`` would give, validated against
        ``FLUID_PARAMETERS`` and the scene's terms; raises ValueError with the reason."""
        new = self.fluid.updated(**changes)
        for term, enabled in (("surface_tension", self.scene.surface_tension_enabled),
                              ("viscosity", self.scene.viscosity_enabled)):
            value = changes.get(term)
            if value is not None and value > 0.0 and value != getattr(self.fluid, term) and not enabled:
                raise ValueError(f"scene {self.scene.name} disables {term.replace('_', ' ')} "
                                 f"(terms.{term}: false), so {term} cannot be set")
        return new

    def set_parameters(self, **changes):
        """Change live fluid parameters between steps (viscosity, surface_tension,
        surface_threshold, stiffness, restitution, gravity); see ``checked_parameters``.
        A refused change raises ValueError and changes nothing."""
        self.fluid = self.checked_parameters(**changes)
        self._evaluate(0.0)

    def set_pressure_solver(self, name):
        """Switch between ``wcsph`` (model.md's p = k(ρ − ρ₀)) and ``pcisph`` between steps."""
        from ..scene import PRESSURE_SOLVERS
        if name not in PRESSURE_SOLVERS:
            raise ValueError(f"pressure solver must be one of {PRESSURE_SOLVERS}, got {name!r}")
        self.pressure_solver = name
        self._evaluate(0.0)

    # ------------------------------------------------------------- forcing
    def set_body_acceleration(self, linear=(0.0, 0.0, 0.0), swirl=0.0):
        """Push the whole fluid: ``linear`` m/s² (3-vector, tank frame) and ``swirl``
        rad/s² about the vertical axis through the tank centre."""
        linear = tuple(float(c) for c in linear)
        if len(linear) != 3 or not all(math.isfinite(c) for c in linear + (float(swirl),)):
            raise ValueError(f"body acceleration must be finite, got linear={linear}, swirl={swirl}")
        self.forcing.body_acceleration = linear
        self.forcing.swirl = float(swirl)

    def set_vortex(self, x, y, radius, strength):
        """Stir from above: tangential acceleration (peak ``strength`` m/s², counter-clockwise
        seen from above for > 0) on the fluid within ``radius`` m of the vertical line at (x, y)."""
        values = (float(x), float(y), float(radius), float(strength))
        if not all(math.isfinite(v) for v in values) or radius <= 0.0:
            raise ValueError(f"vortex needs finite values and radius > 0, got {values}")
        if not self._inside((x, y, 0.0), axes=(0, 1)):
            raise ValueError(f"vortex centre ({x:g}, {y:g}) m is outside the tank")
        self.forcing.vortex_centre = (values[0], values[1])
        self.forcing.vortex_radius = values[2]
        self.forcing.vortex_strength = values[3]

    def clear_vortex(self):
        self.forcing.vortex_strength = 0.0

    def _inside(self, point, margin=0.0, axes=None):
        axes = axes or ((0, 1, 2) if self.dim == 3 else (0, 2))
        return all(margin <= point[a] <= self.scene.tank_size[a] - margin for a in axes)

    def add_droplet(self, centre, radius, velocity=(0.0, 0.0, 0.0)):
        """Add a ball (2D: disc) of fluid of ``radius`` m at ``centre`` (tank frame, m) moving
        at ``velocity`` m/s. The droplet must fit inside the tank; raises ValueError (or
        ParticleCapacityError past ``max_particles``) and changes nothing otherwise.
        Returns the number of particles added."""
        centre = np.array(centre, float)
        velocity = np.array(velocity, float)
        if centre.shape != (3,) or velocity.shape != (3,) or not (
                np.isfinite(centre).all() and np.isfinite(velocity).all() and math.isfinite(radius)):
            raise ValueError(f"droplet needs finite 3-vectors, got centre={centre}, velocity={velocity}")
        if self.dim == 2:
            centre[1] = velocity[1] = 0.0
        if radius <= 0.0 or not self._inside(centre, margin=radius):
            raise ValueError(f"droplet of radius {radius:g} m at {centre.tolist()} m does not fit inside "
                             f"the tank [0, {list(self.scene.tank_size)}] m")
        box = lattice_points(centre - radius, centre + radius, self.spacing, self.dim)
        points = box[((box - centre) ** 2).sum(1) <= radius * radius]
        if len(points) == 0:
            raise ValueError(f"droplet radius {radius:g} m is smaller than the particle spacing "
                             f"{self.spacing:g} m")
        self._ensure_capacity(self.n + len(points))
        self._append(points, velocity)
        self._evaluate(0.0)
        return len(points)

    def _forcing_vector(self):
        f = self.forcing
        return np.array([*self.fluid.gravity, *f.body_acceleration, f.swirl, self._centre[0],
                         self._centre[1], *f.vortex_centre, f.vortex_radius, f.vortex_strength])

    # -------------------------------------------------------------- stepping
    def _evaluate(self, dt_half, continuity_dt=0.0):
        """Sort by cell, then density and accelerations at the current positions; ``dt_half``
        (s) extrapolates the half-step velocities to this time for viscosity, and with the
        continuity equation density advances by ``continuity_dt`` (s). With PCISPH the
        accelerations leave out pressure (it is solved for within each step)."""
        self._sort_and_density(continuity_dt)
        pressure_term = self._pressure_term if self.pressure_solver == "wcsph" else self._no_pressure
        self._accelerations(dt_half, self._scratch3, pressure_term)
        self._accel, self._scratch3 = self._scratch3, self._accel

    def _sort_and_density(self, continuity_dt=0.0):
        t0 = time.perf_counter()
        n, grid = self.n, self.grid
        neighbours.sort_by_cell(self._position, n, grid, self._cell, self._cell_start, self._order)
        rows = [("_position", "_scratch3"), ("_velocity", "_scratch3"), ("_accel", "_scratch3"),
                ("_ids", "_scratch_ids"), ("_density", "_scratch1")]
        if self.continuity_density:
            rows.append(("_drift_velocity", "_scratch3"))
        for name, scratch in rows:
            source, target = getattr(self, name), getattr(self, scratch)
            neighbours.permute_rows(source, self._order, n, target)
            setattr(self, name, target)
            setattr(self, scratch, source)
        t1 = time.perf_counter()
        fl, kc = self.fluid, kernel_constants(self.dim, self.fluid.support_radius)
        while True:
            forces.density_pressure(self._position, n, self._cell_start, *grid.args(),
                                    fl.support_radius, fl.particle_mass, kc.poly6, kc.spiky,
                                    fl.rest_density, fl.stiffness, self.pressure_floor,
                                    continuity_dt if self.continuity_density else -1.0,
                                    self._drift_velocity,
                                    self._density, self._pressure, self._pressure_term,
                                    self._volume, self._neighbour_list, self._stride,
                                    self._neighbour_count)
            most = int(self._neighbour_count[:n].max()) if n else 0
            if most < self._stride:  # the last slot is the append's scratch: a full list overflowed
                break
            self._stride = int(most * 1.25) + 2  # grow the lists and search again
            self._neighbour_list = np.zeros(self._capacity * self._stride, np.int32)
        self.pass_seconds["sort"] += t1 - t0
        self.pass_seconds["density"] += time.perf_counter() - t1

    def _accelerations(self, dt_half, out, pressure_term, viscosity=None, surface_tension=None,
                       forcing=True):
        """One force pass (``forces.accelerations``) into ``out`` with the pressure of
        ``pressure_term`` (p/ρ², zeros for none); ``viscosity`` / ``surface_tension`` override
        whether those terms run (default: the scene's ``uses_*``), ``forcing`` whether gravity
        and the user's forces act."""
        t0 = time.perf_counter()
        n, fl = self.n, self.fluid
        kc = kernel_constants(self.dim, fl.support_radius)
        use_viscosity = self.uses_viscosity if viscosity is None else viscosity
        use_surface_tension = self.uses_surface_tension if surface_tension is None else surface_tension
        integration.kick(self._velocity, self._accel, n, dt_half, self._velocity_est)
        forces.accelerations(self._position, self._velocity_est, pressure_term, self._volume,
                             self._density, n, self._neighbour_list, self._stride,
                             self._neighbour_count, fl.support_radius, fl.particle_mass, kc.poly6,
                             kc.spiky, kc.viscosity_laplacian, float(self.dim),
                             fl.viscosity if use_viscosity else 0.0,
                             fl.surface_tension if use_surface_tension else 0.0, fl.surface_threshold,
                             use_viscosity, use_surface_tension,
                             self._forcing_vector() if forcing else np.zeros(13), out)
        self.pass_seconds["forces"] += time.perf_counter() - t0

    def stable_time_step(self):
        """Δt (s) the explicit limits allow now (model.md): CFL, viscous and force limits.

        With PCISPH there is no equation of state (no sound speed in the CFL limit) and the
        force limit uses the non-pressure accelerations: the pressure is solved for."""
        pcisph_mode = self.pressure_solver == "pcisph"
        accel = self._accel_np if pcisph_mode else self._accel
        vmax, amax, _ = integration.motion_extremes(self._velocity, accel, self.n)
        nu = self.fluid.viscosity / self.fluid.rest_density if self.uses_viscosity else 0.0
        stiffness = 0.0 if pcisph_mode else self.fluid.stiffness
        return integration.stable_time_step(self.fluid.support_radius, stiffness, nu,
                                            vmax, amax, self.scene.time_step.cfl_factor)

    def _next_dt(self):
        ts = self.scene.time_step
        if ts.mode == "fixed":
            return ts.dt
        dt = min(ts.dt, self.stable_time_step())
        if dt < ts.dt_min:
            self.dt_floor_hits += 1
            return ts.dt_min
        return dt

    def step(self, dt=None):
        """Advance one time step (``dt`` s, default from the scene's time-step control);
        returns the Δt actually taken."""
        dt = self._next_dt() if dt is None else float(dt)
        n = self.n
        for name in STATE:
            np.copyto(getattr(self, f"_backup_{name}")[:n], getattr(self, f"_{name}")[:n])
        backup_ids = self._ids[:n].copy()
        for attempt in range(MAX_RETRIES + 1):
            if self._try_step(dt):
                self.time += dt
                self.steps += 1
                self.last_dt = dt
                return dt
            for name in STATE:
                np.copyto(getattr(self, f"_{name}")[:n], getattr(self, f"_backup_{name}")[:n])
            self._ids[:n] = backup_ids
            # the failed try re-sorted the rows: lists, volumes and p/ρ² must match the restored
            # rows again (continuity density and PCISPH read them); an evolved ρ is kept as
            # restored, a summed one comes out as it was
            self._sort_and_density(0.0)
            self.retries += 1
            dt /= 4.0
        self._evaluate(0.0)
        raise SimulationDiverged(
            f"scene {self.scene.name}: the state turned non-finite at t = {self.time:.6g} s even with "
            f"Δt = {dt * 4:.3g} s after {MAX_RETRIES} retries; the explicit solver cannot integrate "
            f"k = {self.fluid.stiffness:g} m²/s², μ = {self.fluid.viscosity:g} Pa·s with these settings")

    def _try_step(self, dt):
        if self.pressure_solver == "pcisph":
            self._pcisph_step(dt)
        else:
            self._wcsph_step(dt)
        _, _, bad = integration.motion_extremes(self._velocity, self._accel, self.n)
        return bad == 0

    def _wcsph_step(self, dt):
        """Kick-drift-kick leap-frog with p = k(ρ − ρ₀) (model.md 4.3, 5.1–5.3). With the
        continuity equation ρ advances with x: half of Δt dρ/dt at the old positions, half at
        the new ones, both from the step's drift velocity, which keeps the scheme symmetric in
        time (the rate at the new positions alone gained 11 % of the energy in
        ``test_pressure_force_conserves_energy_with_continuity_density``; this keeps it within 0.1 %)."""
        t0 = time.perf_counter()
        n = self.n
        integration.kick(self._velocity, self._accel, n, 0.5 * dt, self._velocity)
        integration.drift_and_collide(self._position, self._velocity, n, dt, self._centre,
                                      self._half_extent, self.fluid.restitution)
        if self.continuity_density:
            # dρ/dt from the displacement actually made, (x_{t+Δt} − x_t)/Δt, which includes the
            # walls' push-back (the velocity alone misses it, and density would drift at walls);
            # half of Δt at the old positions and lists here, half at the new ones in _evaluate;
            # _backup_position holds x_t (``step`` saves it before every try)
            fl = self.fluid
            np.subtract(self._position[:n], self._backup_position[:n], out=self._drift_velocity[:n])
            self._drift_velocity[:n] /= dt
            forces.advance_density(self._backup_position, self._drift_velocity, n, self._neighbour_list,
                                   self._stride, self._neighbour_count, fl.support_radius,
                                   fl.particle_mass, kernel_constants(self.dim, fl.support_radius).spiky,
                                   0.5 * dt, self._density)
        self.pass_seconds["integrate"] += time.perf_counter() - t0
        self._evaluate(0.5 * dt, continuity_dt=0.5 * dt)
        t1 = time.perf_counter()
        integration.kick(self._velocity, self._accel, n, 0.5 * dt, self._velocity)
        self.pass_seconds["integrate"] += time.perf_counter() - t1

    def _pcisph_step(self, dt):
        """One PCISPH step (Solenthaler & Pajarola 2009, algorithm 1; see ``pcisph``).

        Lists and densities at x_t come from the previous step's end (or ``_evaluate``);
        on exit ``_accel`` holds the total acceleration used, for the Δt limits."""
        n, fl, pc = self.n, self.fluid, self.scene.pcisph
        kc = kernel_constants(self.dim, fl.support_radius)
        self._accelerations(0.0, self._accel_np, self._no_pressure)  # viscosity, σ, gravity, user
        t0 = time.perf_counter()
        delta = self._pcisph_delta / (dt * dt)
        self._pressure[:n] = 0.0
        self._accel_pressure[:n] = 0.0
        total = self._accel
        for iteration in range(1, pc.max_iterations + 1):
            np.add(self._accel_np[:n], self._accel_pressure[:n], out=total[:n])
            pcisph.predict_positions(self._position, self._velocity, total, n, dt, self._centre,
                                     self._half_extent, self._predicted)
            pcisph.correct_pressure(self._predicted, n, self._neighbour_list, self._stride,
                                    self._neighbour_count, fl.support_radius, fl.particle_mass,
                                    kc.poly6, fl.rest_density, delta, self._pressure,
                                    self._predicted_density, self._pressure_term, self._compression)
            self._accelerations(0.0, self._accel_pressure, self._pressure_term, viscosity=False,
                                surface_tension=False, forcing=False)
            self.last_compression = pcisph.max_compression(self._compression, n)
            if iteration >= pc.min_iterations and self.last_compression < pc.density_error_target:
                break
        self.last_iterations = iteration
        np.add(self._accel_np[:n], self._accel_pressure[:n], out=total[:n])
        t1 = time.perf_counter()
        self.pass_seconds["pressure_solve"] += t1 - t0
        integration.kick(self._velocity, total, n, dt, self._velocity)  # semi-implicit Euler
        integration.drift_and_collide(self._position, self._velocity, n, dt, self._centre,
                                      self._half_extent, fl.restitution)
        self.pass_seconds["integrate"] += time.perf_counter() - t1
        self._sort_and_density()  # lists and densities at x_{t+Δt}: read now, used next step

    def advance(self, duration, deadline=None):
        """Advance by ``duration`` simulated seconds in as many steps as Δt needs (the last
        one shortened to land exactly); returns the number of steps.

        ``deadline`` (a ``time.perf_counter()`` value) stops early once a step ends after
        it, leaving the rest of ``duration`` unsimulated: a real-time caller then falls
        behind in simulated time instead of piling up lag."""
        if not (math.isfinite(duration) and duration >= 0.0):
            raise ValueError(f"duration must be finite and ≥ 0, got {duration}")
        end = self.time + duration
        substeps = 0
        while self.time < end - 1e-12:
            dt = self._next_dt()
            self.step(min(dt, end - self.time))
            substeps += 1
            if deadline is not None and time.perf_counter() > deadline:
                break
        if substeps and self.time >= end - 1e-12:
            self.time = end  # remove the rounding of the summed steps
        self.last_substeps = substeps
        return substeps
