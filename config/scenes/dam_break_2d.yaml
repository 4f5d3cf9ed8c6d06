# Dam break in 2D (x–z plane): the same collapse drawn as points, as in the thesis.
# 2D masses and densities are per metre of depth: m = ρ₀ s² with spacing s = 0.02 m.
extends: defaults
description: 2D dam break in the x–z plane
dim: 2
tank:
  size: [1.6, 0.8]          # m, x z
fluid_blocks:
  - min: [0.0, 0.0]         # m
    max: [0.4, 0.4]         # m: a = H = 0.4
fluid:
  particle_mass: 0.399316   # kg per metre of depth: 998.29 × 0.02²
