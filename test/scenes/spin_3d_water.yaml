# Test scene: a shallow layer of water (DFSPH) in a small square tank, for spin-up tests.
extends: defaults_water
description: shallow water in a small square tank (DFSPH)
dim: 3
tank:
  size: [0.2987, 0.2987, 0.2]   # m: 11 lattice spacings (0.027159 m)
fluid_blocks:
  - min: [0.0, 0.0, 0.0]
    max: [0.2987, 0.2987, 0.0815]  # 3 layers
