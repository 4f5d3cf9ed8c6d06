# Dam break in 3D (the thesis's figure 6.1): a water column at the back wall
# (x = 0) of a closed tank collapses and surges along the floor. Default scene.
extends: defaults
description: 3D dam break, water column at the back wall
dim: 3
tank:
  size: [1.2, 0.5, 0.7]     # m, x y z
fluid_blocks:
  - min: [0.0, 0.0, 0.0]    # m
    max: [0.4, 0.5, 0.5]    # m: column width a = 0.4, height H = 0.5
