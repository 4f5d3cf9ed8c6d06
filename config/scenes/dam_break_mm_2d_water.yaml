# Martin & Moyce's (1952) 2D dam break, H = 2a (n² = 2), as water (DFSPH): the twin of
# dam_break_mm_2d.
extends: defaults_water
description: 2D dam break as water (DFSPH), H = 2a (Martin & Moyce 1952, n² = 2)
dim: 2
tank:
  size: [1.6, 0.6]          # m, x z: long enough for Z = x/a up to 8
fluid_blocks:
  - min: [0.0, 0.0]
    max: [0.2, 0.4]         # m: a = 0.2, H = 0.4
fluid:
  particle_mass: 0.399316   # kg per metre of depth: 998.29 × 0.02²
  support_radius: 0.04      # m: 2 × 0.02
