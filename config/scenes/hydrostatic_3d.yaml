# Water at rest in a tank: the check of pressure against ρ₀ g depth.
# Stiffer than the defaults (k = 200 m²/s², c ≈ 14 m/s ≫ √(g H) ≈ 1 m/s) so the
# compression at the bottom, ρ₀ g H / k ≈ 1 %, stays small; more viscous (μ = 20 Pa·s)
# so the start-up waves settle within a few seconds.
extends: defaults
description: water at rest, hydrostatic pressure
dim: 3
tank:
  size: [0.4833, 0.4833, 0.4]   # m: 18 lattice spacings (0.02685 m) wide, so the water fills it wall to wall
fluid_blocks:
  - min: [0.0, 0.0, 0.0]
    max: [0.4833, 0.4833, 0.188]  # m: 7 layers, depth H = 0.188
fluid:
  stiffness: 200.0          # m²/s²
  viscosity: 20.0           # Pa·s
terms:
  surface_tension: false    # no free-surface curvature at rest: skip the colour field
