# A block of water dropped from a height onto a shallow layer: the thesis's
# instability case (the bottom layer jittered and shot particles out).
extends: defaults
description: block dropped from a height onto a shallow layer
dim: 3
tank:
  size: [0.6, 0.6, 1.0]     # m
fluid_blocks:
  - min: [0.0, 0.0, 0.0]    # shallow layer on the floor
    max: [0.6, 0.6, 0.082]   # m: three layers (0.0806 m on the thesis lattice, 0.0815 m as water)
  - min: [0.18, 0.18, 0.6]  # block released 0.52 m above the layer
    max: [0.42, 0.42, 0.84]
