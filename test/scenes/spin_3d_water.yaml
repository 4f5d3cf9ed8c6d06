# Test scene: a shallow layer of water (DFSPH) in a small square tank, for spin-up tests.
extends: defaults_water
description: shallow water in a small square tank (DFSPH)
dim: 3
tank:
  size: [0.29876, 0.29876, 0.2]  # m: 11 lattice spacings (0.0271597 m), wall to wall
fluid_blocks:
  - min: [0.0, 0.0, 0.0]
    max: [0.29876, 0.29876, 0.0815]  # 3 layers: 363 particles
