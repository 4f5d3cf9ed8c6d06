# Test scene: the report's 2D sloshing tank (L = 1.0 m, depth 0.3 m) as water (DFSPH), for
# the tank-on-a-robot tests: small enough to run seconds of sloshing in a test.
extends: defaults_water
description: 2D sloshing tank as water (DFSPH)
dim: 2
tank:
  size: [1.0, 0.6]
fluid_blocks:
  - min: [0.0, 0.0]
    max: [1.0, 0.3]
fluid:
  particle_mass: 0.399316   # kg per metre of depth: 998.29 × 0.02²
  support_radius: 0.04      # m: 2 × 0.02
