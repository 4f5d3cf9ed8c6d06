"""Physical and numerical parameters of the fluid, with their symbols, units and limits.

One table (``FLUID_PARAMETERS``) describes every parameter once; the scene loader,
the solver's live ``set_parameters`` and the ROS node's ``ParameterDescriptor``\\ s
all read it, so a range is written in one place only.
Defaults are model.md table 5.1 (Kelager 2006, 3D water).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace


@dataclass(frozen=True)
class ParameterSpec:
    """Description of one scalar parameter: symbol, unit, closed range, live-settable."""

    name: str
    symbol: str
    unit: str
    low: float
    high: float
    live: bool
    description: str

    def check(self, value) -> float:
        """Return ``value`` as float, or raise ValueError saying why it is refused."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{self.name} ({self.symbol}) must be a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ValueError(f"{self.name} ({self.symbol}) must be finite, got {value}")
        if not (self.low <= value <= self.high):
            raise ValueError(
                f"{self.name} ({self.symbol}) = {value:g} {self.unit} is outside "
                f"[{self.low:g}, {self.high:g}] {self.unit}")
        return value


# Ranges: the lower bounds are physical (no negative viscosity, a positive mass);
# the upper ones keep the explicit time step above ~1e-6 s for the default
# resolution (viscous limit 0.125 h² ρ₀/μ, CFL limit 0.4 h/√k), beyond which a
# run would stall rather than simulate.
FLUID_PARAMETERS = {
    p.name: p for p in (
        ParameterSpec("rest_density", "ρ₀", "kg/m³", 1.0, 1.0e5, False,
                      "rest density of the fluid (2D scenes: mass per area per metre of depth)"),
        ParameterSpec("particle_mass", "m", "kg", 1.0e-9, 1.0e3, False,
                      "mass of one particle (2D scenes: per metre of depth)"),
        ParameterSpec("support_radius", "h", "m", 1.0e-4, 10.0, False,
                      "smoothing kernel support radius"),
        ParameterSpec("viscosity", "μ", "Pa·s", 0.0, 1.0e3, True,
                      "dynamic viscosity in the viscosity force of Müller et al. 2003"),
        ParameterSpec("surface_tension", "σ", "N/m", 0.0, 100.0, True,
                      "surface tension coefficient of the colour-field model of Müller et al. 2003"),
        ParameterSpec("surface_threshold", "l", "1/m", 0.0, 1.0e4, True,
                      "colour-field gradient |n| above which surface tension acts (Müller et al. 2003)"),
        ParameterSpec("stiffness", "k", "m²/s² (J/kg)", 1.0e-3, 1.0e6, True,
                      "gas stiffness of the equation of state p = k(ρ − ρ₀) of Müller et al. 2003 (WCSPH; "
                      "DFSPH has none)"),
        ParameterSpec("restitution", "c_R", "1", 0.0, 1.0, True,
                      "restitution of wall collisions, 0 = perfectly inelastic (Kelager 2006, collision handling)"),
    )
}


@dataclass(frozen=True)
class FluidParameters:
    """Fluid and interaction constants (SI units, see ``FLUID_PARAMETERS``)."""

    rest_density: float = 998.29
    particle_mass: float = 0.02
    support_radius: float = 0.0457
    viscosity: float = 3.5
    surface_tension: float = 0.0728
    surface_threshold: float = 7.065
    stiffness: float = 3.0
    restitution: float = 0.0
    gravity: tuple = (0.0, 0.0, -9.82)

    def __post_init__(self):
        for name, spec in FLUID_PARAMETERS.items():
            object.__setattr__(self, name, spec.check(getattr(self, name)))
        g = tuple(float(c) for c in self.gravity)
        if len(g) != 3 or not all(math.isfinite(c) and abs(c) <= 1.0e3 for c in g):
            raise ValueError(f"gravity must be 3 finite components within ±1000 m/s², got {self.gravity!r}")
        object.__setattr__(self, "gravity", g)

    def updated(self, **changes) -> "FluidParameters":
        """A copy with ``changes`` applied; only live parameters may change."""
        known = {f.name for f in fields(self)}
        for name in changes:
            if name not in known:
                raise ValueError(f"unknown fluid parameter {name!r}; known: {sorted(known)}")
            spec = FLUID_PARAMETERS.get(name)
            if spec is not None and not spec.live:
                raise ValueError(f"{name} ({spec.symbol}) fixes the discretisation and cannot change while running")
        return replace(self, **changes)

    def rest_spacing(self, dim: int) -> float:
        """Particle spacing (m/ρ₀)^(1/dim) of the fluid at rest, m."""
        return (self.particle_mass / self.rest_density) ** (1.0 / dim)

    def particle_radius(self, dim: int) -> float:
        """Drawing radius of one particle (model.md 5.13): radius of a ball (disc) of volume m/ρ₀, m."""
        volume = self.particle_mass / self.rest_density
        if dim == 3:
            return (3.0 * volume / (4.0 * math.pi)) ** (1.0 / 3.0)
        return math.sqrt(volume / math.pi)
