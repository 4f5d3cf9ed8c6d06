# Sloshing in a 2D tank as water (DFSPH): the twin of slosh_2d, first mode against linear
# wave theory, T = 2π / √(g k tanh(k d)), k = π / L. The water's own viscosity (defaults_water),
# not the thesis twin's 0.5 Pa·s: DFSPH needs no damping to stay stable.
extends: defaults_water
description: 2D sloshing as water (DFSPH), first mode against linear wave theory
dim: 2
tank:
  size: [1.0, 0.6]          # m: L = 1.0
fluid_blocks:
  - min: [0.0, 0.0]
    max: [1.0, 0.3]         # m: depth d = 0.3
fluid:
  particle_mass: 0.399316   # kg per metre of depth: 998.29 × 0.02²
  support_radius: 0.04      # m: 2 × 0.02
