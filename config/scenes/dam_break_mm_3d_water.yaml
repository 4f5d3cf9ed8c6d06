# Martin & Moyce's (1952) 3D dam break, H = 2a (n² = 2), in a channel as wide as the
# column, as water (DFSPH): the twin of dam_break_mm_3d.
extends: defaults_water
description: 3D dam break as water (DFSPH), H = 2a (Martin & Moyce 1952, n² = 2)
dim: 3
tank:
  size: [1.8, 0.3, 0.7]     # m
fluid_blocks:
  - min: [0.0, 0.0, 0.0]
    max: [0.3, 0.3, 0.6]    # m: a = 0.3, H = 0.6
