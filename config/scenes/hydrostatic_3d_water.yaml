# Water at rest as water (DFSPH): the twin of hydrostatic_3d. The tank is 18 lattice
# spacings (0.027159 m) wide so that the water fills it wall to wall.
extends: defaults_water
description: water at rest (DFSPH), hydrostatic pressure
dim: 3
tank:
  size: [0.48887, 0.48887, 0.4]   # m
fluid_blocks:
  - min: [0.0, 0.0, 0.0]
    max: [0.48887, 0.48887, 0.188]  # m: 6 layers
terms:
  surface_tension: false    # no free-surface curvature at rest: skip the colour field
