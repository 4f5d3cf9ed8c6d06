# Sloshing in a 2D tank: after a short push the water swings at the first standing-wave
# mode, whose period linear wave theory gives as T = 2π / √(g k tanh(k d)), k = π / L.
extends: defaults
description: 2D sloshing, first mode against linear wave theory
dim: 2
tank:
  size: [1.0, 0.6]          # m: L = 1.0
fluid_blocks:
  - min: [0.0, 0.0]
    max: [1.0, 0.3]         # m: depth d = 0.3
fluid:
  particle_mass: 0.399316   # kg per metre of depth: 998.29 × 0.02²
  viscosity: 0.5            # Pa·s: weak damping, so several periods can be timed
