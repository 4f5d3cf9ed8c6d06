"""What a scene gives the solver: typed settings, validated by ``sph_ros.scene`` (SI units).

Kept in the solver package so that the solver depends on no loader: the YAML
side (``sph_ros.scene``) builds these, the solver reads them.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

from .parameters import FluidParameters


@dataclass(frozen=True)
class TimeStepSettings:
    """``mode`` "fixed" steps by ``dt`` (s) exactly; "adaptive" takes the largest step the
    explicit limits allow, scaled by ``cfl_factor`` λ, clipped to [``dt_min``, ``dt``].
    ``max_compression`` (DFSPH, adaptive; 0 = off) is the largest max ρ/ρ₀ − 1 a step may
    leave at its new positions: a step that leaves more is redone with a shorter Δt, and
    the steps after it are shortened while they come close (``Solver.step``)."""

    mode: str = "adaptive"
    dt: float = 0.01
    cfl_factor: float = 0.4
    dt_min: float = 1.0e-6
    max_compression: float = 0.0


@dataclass(frozen=True)
class PcisphSettings:
    """Predictor-corrector iterations (Solenthaler & Pajarola 2009): iterate until the largest
    predicted compression max(ρ*/ρ₀ − 1) is below ``density_error_target``, at least
    ``min_iterations`` and at most ``max_iterations`` times, with Δt at most ``max_dt`` (s, 0 =
    only ``time_step.dt``) and, on the cubic spline, DFSPH's XSPH smoothing ``xsph`` ε."""

    density_error_target: float = 0.01
    min_iterations: int = 3
    max_iterations: int = 50
    max_dt: float = 0.0  # s: its Δt cap below time_step.dt (0 = none)
    xsph: float = 0.0    # XSPH smoothing ε at each step's end (kernel: cubic_spline only)


@dataclass(frozen=True)
class DfsphSettings:
    """Divergence-free SPH (Bender & Koschier 2015, 2017): the constant-density solve stops
    once the mean predicted compression mean(max(ρ* − ρ₀, 0))/ρ₀ is below
    ``density_error_target``, the divergence-free solve once mean(max(Dρ/Dt, 0)) Δt/ρ₀ is
    below ``divergence_error_target`` (the 2017 paper's 0.1 %), each after at most
    ``max_iterations``; the density solve after at least ``min_iterations``, the divergence
    solve after ``divergence_min_iterations`` (SPlisHSPlasH's DFSPH: 2 and 1). The density
    solve also goes on while any particle's predicted compression exceeds
    ``max_density_error``: a mean alone left single particles driven into a wall or a
    corner compressed by several per cent.

    ``relaxation`` ω scales each density-solve iteration's κ (over-relaxed Jacobi; Saad 2003,
    "Iterative Methods for Sparse Linear Systems", ch. 4; 1 = the papers' step). α is the
    system's diagonal, so ω = 1 is plain Jacobi, which removes smooth errors slowly: at rest
    the solve spends its iterations rebuilding the half of the hydrostatic pressure that the
    warm start leaves out. ω > 1 takes longer steps along them; too large a one overshoots
    the particle-scale modes (measured in the README: 1.3 cut the iterations at rest by a
    third, 1.6 left 0.15 % mean compression and the settling stalled).

    ``rest_density_error_target`` (0 = ``density_error_target`` everywhere) replaces
    ``density_error_target`` in steps where the water is slow enough that Δt stays at its cap
    ``time_step.dt``, the fastest particle under λ spacings a capped step (the velocity CFL
    does not bind: water at rest). Each step's solve leaves a velocity noise of about η h/Δt
    for the next to undo, and at rest that noise is all the water shows; there the node has
    the time for the iterations a tighter η takes, while in a fast flow the noise is small
    against the flow and the step's cost is what holds the node back.

    ``xsph`` ε smooths each step's final velocities towards their neighbours',
    v_i += ε Σ_j m (v_j − v_i) W_ij / ρ̄_ij, ρ̄_ij = (ρ_i + ρ_j)/2 (Monaghan 1989, "On the
    problem of penetration in particle methods"; 0 = off): numerical damping of
    particle-scale motion, which the physical viscosity cannot reach at this resolution."""

    density_error_target: float = 0.0005
    rest_density_error_target: float = 0.0
    max_density_error: float = 0.01
    divergence_error_target: float = 0.001
    min_iterations: int = 2
    divergence_min_iterations: int = 1
    max_iterations: int = 100
    relaxation: float = 1.0
    xsph: float = 0.0


PRESSURE_SOLVERS = ("wcsph", "pcisph", "dfsph")
DENSITY_METHODS = ("summation", "continuity")
KERNELS = ("mueller2003", "cubic_spline")   # model.md's Poly6/Spiky/Viscosity, or the M4 spline
WALLS = ("clamp", "volume")  # clamp: positions only (model.md); volume: the planes also enter the sums
# what each kernel runs (the others are refused with this reason)
SOLVERS_OF_KERNEL = {"mueller2003": ("wcsph", "pcisph"), "cubic_spline": ("dfsph", "pcisph")}


@dataclass(frozen=True)
class FluidBlock:
    """An axis-aligned box of fluid between corners ``min`` and ``max`` (m, 3 components)."""

    min: tuple
    max: tuple


@dataclass(frozen=True)
class Scene:
    """Everything the solver needs to build the initial state (SI units)."""

    name: str
    source: str
    description: str
    dim: int
    tank_size: tuple                     # (Lx, Ly, Lz) m; Ly = 0 in 2D
    blocks: tuple                        # FluidBlock, ...
    fluid: FluidParameters
    viscosity_enabled: bool = True
    surface_tension_enabled: bool = True
    time_step: TimeStepSettings = field(default_factory=TimeStepSettings)
    max_particles: int = 200_000
    pressure_solver: str = "wcsph"       # wcsph (model.md) or pcisph
    pcisph: PcisphSettings = field(default_factory=PcisphSettings)
    # "summation": ρ = Σ m W_poly6 (model.md 4.17); "continuity": WCSPH evolves
    # dρ/dt = Σ m (u_i − u_j)·∇W_spiky (u: a step's displacement over Δt), the force's own
    # gradient, so that the pressure force
    # conserves energy (with summation it does not: the Poly6 sum and the Spiky gradient
    # do not match, and stiff fluids gain energy)
    density: str = "summation"
    # continuity density is re-initialised from the positions (the kernel sum) every this many
    # steps, so that it cannot drift from the particles' arrangement; 0 = never
    density_reinit_steps: int = 20
    # model.md keeps p = k(ρ − ρ₀) < 0 (cohesion); false clamps p ≥ 0, so a free surface,
    # whose kernel sum falls short of ρ₀, does not start under tension
    negative_pressure: bool = True
    kernel: str = "mueller2003"
    walls: str = "clamp"
    dfsph: DfsphSettings = field(default_factory=DfsphSettings)

    def scaled(self, factor: float) -> "Scene":
        """The same scene with tank and blocks scaled by ``factor`` (more particles, same fluid)."""
        def s(v):
            return tuple(c * factor for c in v)
        return replace(self, tank_size=s(self.tank_size),
                       blocks=tuple(FluidBlock(s(b.min), s(b.max)) for b in self.blocks),
                       max_particles=max(self.max_particles, int(self.max_particles * factor ** self.dim)))
