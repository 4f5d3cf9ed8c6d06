# Defaults every scene extends: model.md table 5.1 (Kelager 2006, 3D water).
# Not runnable by itself (no fluid_blocks). Units in the comments.
description: model.md table 5.1 defaults
dim: 3
fluid:
  rest_density: 998.29      # ρ₀, kg/m³
  particle_mass: 0.02       # m, kg
  support_radius: 0.0457    # h, m (≈ 20 neighbours)
  viscosity: 3.5            # μ, Pa·s
  surface_tension: 0.0728   # σ, N/m
  surface_threshold: 7.065  # l, 1/m (on |n|)
  stiffness: 3.0            # k, m²/s² (the thesis's "J")
  restitution: 0.0          # c_R, 0 = perfectly inelastic walls
  # gravity defaults to (0, 0, −9.82) m/s²; a scene may give it with dim components
terms:
  viscosity: true
  surface_tension: true
time_step:
  mode: adaptive            # fixed | adaptive
  dt: 0.01                  # s: the fixed step, or the largest adaptive step
  cfl_factor: 0.4           # λ in Δt ≤ λ h/(c + |v|max)
  dt_min: 1.0e-6            # s: the adaptive step never goes below this
max_particles: 200000       # hard cap; adding beyond it is refused with an error
pressure_solver: wcsph      # wcsph: p = k(ρ − ρ₀) (model.md) | pcisph: Solenthaler & Pajarola 2009
pcisph:
  density_error_target: 0.01  # iterate until max(ρ*/ρ₀ − 1) is below this
  min_iterations: 3
  max_iterations: 50
density: summation          # summation: ρ = Σ m W_poly6 (model.md) | continuity: dρ/dt = Σ m v_ij·∇W_spiky (WCSPH; energy-conserving)
density_reinit_steps: 20    # continuity ρ: replaced by the kernel sum (from the positions) every N steps (0 = never)
negative_pressure: true     # model.md keeps p < 0 (cohesion); false clamps p at 0
