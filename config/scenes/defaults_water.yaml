# Defaults of the water scenes (not runnable by itself): DFSPH (Bender & Koschier 2015) on
# the cubic spline, with the tank's walls in the SPH sums. The particle mass is model.md's
# (0.02 kg, spacing (m/ρ₀)^⅓ = 0.0272 m), so a water scene has as many particles as its
# thesis twin; the support is two spacings, the usual choice for the cubic spline.
extends: defaults
description: water defaults (DFSPH, cubic spline, walls in the sums)
kernel: cubic_spline
pressure_solver: dfsph
walls: volume
fluid:
  support_radius: 0.0543    # h, m: 2 × 0.02716 (≈ 33 neighbours in 3D)
  viscosity: 0.01           # μ, Pa·s: 10 × water's, the damping this resolution needs to settle
time_step:
  dt: 0.016668              # s: the largest step, just over 1/60 s so that a 60 Hz period at rest is one step
  cfl_factor: 0.4           # λ: DFSPH's Δt is λ d/|v|max below dt (0.5 gained energy where max_compression is off)
  max_compression: 0.01     # a step leaving any particle more than 1 % compressed is redone shorter
dfsph:
  density_error_target: 0.0005   # mean predicted compression, 0.05 %
  rest_density_error_target: 0.0002  # 0.02 % where Δt stays at its cap (at rest the noise a solve leaves, ≈ η h/Δt, is what shows)
  divergence_error_target: 0.001 # mean Dρ/Dt Δt/ρ₀, 0.1 % (Bender & Koschier 2017)
  max_density_error: 0.01        # and no particle's predicted compression above 1 %
  min_iterations: 2              # density solve (as SPlisHSPlasH)
  divergence_min_iterations: 1   # divergence solve (as SPlisHSPlasH)
  max_iterations: 100
  relaxation: 1.0                # ω of the density solve's Jacobi steps (1.3: a third fewer at rest, 3× the floor's noise)
  xsph: 0.03                     # XSPH velocity smoothing ε (Monaghan 1989): damps particle-scale motion
pcisph:                          # PCISPH on the spline, the water's other solver (a live switch away)
  density_error_target: 0.002    # largest predicted compression, 0.2 % (1 % left the tank at rest at 15–37 mm/s)
  max_iterations: 100
  max_dt: 0.004                  # s: from rest its iterations diverged at 8–17 ms steps and retried at 8 ms
  xsph: 0.03                     # as dfsph.xsph
