# Test scene: a shallow layer of water at rest in a small tank (fast, so the
# node keeps real time while the test process runs beside it).
extends: defaults
description: shallow water at rest, for node tests
dim: 3
tank:
  size: [0.6, 0.3, 0.4]
fluid_blocks:
  - min: [0.0, 0.0, 0.0]
    max: [0.6, 0.3, 0.12]
max_particles: 3000
