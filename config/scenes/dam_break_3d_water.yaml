# The default dam break as water: the same tank and column as dam_break_3d (its thesis
# twin), DFSPH on the cubic spline with the walls in the sums.
extends: defaults_water
description: 3D dam break as water (DFSPH), water column at the back wall
dim: 3
tank:
  size: [1.2, 0.5, 0.7]     # m, x y z
fluid_blocks:
  - min: [0.0, 0.0, 0.0]    # m
    max: [0.4, 0.5, 0.5]    # m: column width a = 0.4, height H = 0.5
