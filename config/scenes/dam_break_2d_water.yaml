# The 2D dam break as water (DFSPH): the twin of dam_break_2d (x–z plane; masses per metre
# of depth, m = ρ₀ s² with s = 0.02 m, so h = 2 s).
extends: defaults_water
description: 2D dam break as water (DFSPH) in the x–z plane
dim: 2
tank:
  size: [1.6, 0.8]          # m, x z
fluid_blocks:
  - min: [0.0, 0.0]
    max: [0.4, 0.4]
fluid:
  particle_mass: 0.399316   # kg per metre of depth: 998.29 × 0.02²
  support_radius: 0.04      # m: 2 × 0.02
