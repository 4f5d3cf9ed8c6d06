"""The solver against analytic results and its own guarantees (no ROS needed)."""
import numpy as np
import pytest

from sph_ros import metrics
from sph_ros.scene import load_scene, load_solver
from sph_ros.solver import ParticleCapacityError, SimulationDiverged, Solver
from sph_ros.solver import solver as solver_module
from sph_ros.solver.kernels import kernel_constants, poly6
from sph_ros.solver.lattice import lattice_points

from conftest import assert_thread_count_changes_nothing, inside_tank, state_by_id


def test_parallel_equals_serial():
    """Gather loops write only their own rows: the thread count cannot change a bit."""
    assert_thread_count_changes_nothing("dam_break_3d")


@pytest.mark.parametrize("dim", [2, 3])
def test_internal_forces_conserve_momentum(dim):
    """Pressure (4.19) and viscosity (4.26) are pairwise antisymmetric: Σ m a = 0
    without gravity, walls and surface tension (which, in the colour-field form, is not)."""
    name = "dam_break_3d" if dim == 3 else "dam_break_2d"
    s = load_solver(name, {"fluid": {"gravity": [0.0] * dim, "surface_tension": 0.0}})
    rng = np.random.default_rng(0)
    plane = [1, dim == 3, 1]
    s.set_state(positions=np.clip(s.positions + rng.normal(0, 0.2 * s.spacing, (s.n, 3)) * plane,
                                  0, s.scene.tank_size),
                velocities=rng.normal(0, 0.5, (s.n, 3)) * plane)
    total = s.accelerations.sum(0) * s.fluid.particle_mass
    scale = np.abs(s.accelerations).sum() * s.fluid.particle_mass
    assert np.abs(total).max() < 1e-12 * scale


def colliding_blocks_energy(density, stiffness=300.0, duration=0.3, reinit_steps=0):
    """Relative change of kinetic + elastic energy, (min, max) of E/E₀ − 1, while two 2D
    blocks of 19 × 14 particles thrown at each other at 2 m/s collide and splash in zero gravity, in a tank so
    large that no particle reaches a wall: no viscosity, σ, walls or forcing act, so an
    exact pressure force conserves this energy. p ≥ 0, so the blocks start unstressed."""
    s = load_solver("dam_break_2d", {
        "tank": {"size": [3.6, 4.0]},
        "fluid_blocks": [{"min": [1.31, 1.86], "max": [1.69, 2.14]}, {"min": [1.91, 1.86], "max": [2.29, 2.14]}],
        "fluid": {"stiffness": stiffness, "viscosity": 0.0, "surface_tension": 0.0, "gravity": [0.0, 0.0]},
        "density": density, "negative_pressure": False, "density_reinit_steps": reinit_steps})
    s.velocities[:, 0] = np.where(s.positions[:, 0] < 1.8, 2.0, -2.0)
    fl = s.fluid

    def energy():
        return s.kinetic_energy() + metrics.internal_energy(
            s.densities, fl.rest_density, fl.stiffness, fl.particle_mass, negative_pressure=False)
    e0, changes = energy(), []
    while s.time < duration - 1e-9:
        s.advance(0.01)
        changes.append(energy() / e0 - 1.0)
        assert inside_tank(s) and (s.positions[:, 0] > 0.1).all() and (s.positions[:, 0] < 3.5).all()
    return min(changes), max(changes)


def test_pressure_force_conserves_energy_with_continuity_density():
    """With dρ/dt from the pressure force's own gradient, the force's work is exactly the
    change of elastic energy, so the collision keeps its energy to the time-stepping error
    (re-initialisation off: it replaces ρ, and with it the elastic energy, by the kernel sum)."""
    low, high = colliding_blocks_energy("continuity", reinit_steps=0)
    assert -0.005 < low and high < 0.005  # measured: within 0.07 %


def test_density_reinitialisation_never_adds_energy():
    """The kernel sum replacing an evolved ρ (full neighbourhoods, every 20 steps) takes
    elastic energy out in this k = 300 collision and adds none (measured: −1.2 % to 0.0 %;
    replacing it at the surface too gained +3.3 %)."""
    low, high = colliding_blocks_energy("continuity", reinit_steps=20)
    assert high < 0.005 and low > -0.05


CONTINUITY_30 = {"density": "continuity", "negative_pressure": False, "fluid": {"stiffness": 30.0}}


def full_neighbourhood_fraction(reinit_steps, duration=20.0):
    """Fraction of particles whose kernel sum is within 3 % of ρ₀ or above after ``duration`` s
    of ±3 m/s² pushes alternating every 2 s on dam_break_2d with continuity density: water
    keeps its volume, so most particles sit in a full neighbourhood."""
    s = load_solver("dam_break_2d", {**CONTINUITY_30, "density_reinit_steps": reinit_steps})
    while s.time < duration - 1e-9:
        s.set_body_acceleration((3.0 if int(s.time / 2.0) % 2 else -3.0, 0.0, 0.0))
        s.advance(0.5)
        assert inside_tank(s) and (s.densities > 0).all()
    summed = load_solver("dam_break_2d", {"fluid": {"stiffness": 30.0}})
    summed.set_state(positions=s.positions, velocities=s.velocities)
    return (summed.densities > 0.97 * s.fluid.rest_density).mean()


def test_continuity_density_reinitialised_keeps_the_water_together():
    """Without re-initialisation the evolved ρ stays near ρ₀ while the particles drift apart
    (measured after 20 s: 32 % of particles in a full neighbourhood); with the kernel sum
    every 20 steps 67 % are."""
    assert full_neighbourhood_fraction(0) < 0.45
    assert full_neighbourhood_fraction(20) > 0.55


def test_reinitialised_density_is_the_kernel_sum_inside_and_never_below_a_lone_particles():
    s = load_solver("dam_break_2d", {**CONTINUITY_30, "density_reinit_steps": 7})
    summed = load_solver("dam_break_2d", {"fluid": {"stiffness": 30.0}})
    fl = s.fluid
    lone = fl.particle_mass * poly6(0.0, fl.support_radius ** 2, kernel_constants(2, fl.support_radius).poly6)
    s.set_body_acceleration((8.0, 0.0, 0.0))  # splashes: the evolved ρ would fall fast
    while s.steps % 7 or s.steps < 140:
        s.step(min(s.stable_time_step(), s.scene.time_step.dt))
        assert s.densities.min() >= lone * (1 - 1e-12)
    by_id = np.argsort(s.particle_ids)
    summed.set_state(positions=s.positions[by_id][summed.particle_ids])
    evolved, kernel_sum = s.densities[by_id], summed.densities[np.argsort(summed.particle_ids)]
    full = kernel_sum >= solver_module.REINIT_FULL * fl.rest_density
    assert 0.3 < full.mean() < 1.0  # both kinds are there
    np.testing.assert_allclose(evolved[full], kernel_sum[full], rtol=1e-12)
    assert not np.allclose(evolved[~full], kernel_sum[~full])  # the surface keeps its evolved ρ


def test_spiky_gradient_on_poly6_density_makes_energy():
    """model.md's pairing (Poly6 density, Spiky gradient) is not a conservative force: the
    same collision ends with far more energy than it had (measured: +60 % at k = 300).
    This is the energy gain the report finds for stiff WCSPH; the test shows the measure
    above can see it."""
    _, high = colliding_blocks_energy("summation")
    assert high > 0.2


@pytest.mark.parametrize("negative_pressure", [True, False])
def test_clamped_pressure_leaves_a_free_block_at_rest(negative_pressure):
    """A block at rest in zero gravity, without σ: its inside sums to ρ₀ but its surface falls short, so
    model.md's p = k(ρ − ρ₀) < 0 pulls the surface in and sets the block moving; with
    p ≥ 0 nothing acts and it stays at rest."""
    s = load_solver("dam_break_2d", {
        "fluid_blocks": [{"min": [0.6, 0.2], "max": [1.0, 0.6]}],
        "fluid": {"stiffness": 300.0, "surface_tension": 0.0, "gravity": [0.0, 0.0]},
        "negative_pressure": negative_pressure})
    s.advance(0.05)
    assert (s.pressures < 0).any() == negative_pressure
    speed = float(np.abs(s.velocities).max())
    assert (speed > 0.5) if negative_pressure else (speed < 1e-9)  # 0 up to rounding


@pytest.fixture(scope="module")
def settled_tank():
    s = load_solver("hydrostatic_3d")
    s.advance(2.5)
    samples = []
    for _ in range(10):
        s.advance(0.05)
        samples.append((s.positions.copy(), s.pressures.copy()))
    return s, samples


def test_hydrostatic_pressure_profile(settled_tank):
    """Away from the walls, p at each depth equals the weight of the water above it per
    unit area, g Σ m / A = ρ₀ g d with d the rest depth of the water above (the exact
    hydrostatic law, independent of how much the fluid is compressed).

    Tolerance: in each of ten states 0.05 s apart, every bin (one spacing high) between two
    spacings above the floor and two below the surface within 10 % of the bottom pressure,
    and the region's mean error, averaged over the ten, within 6 % (measured: up to 5 % per
    bin; the mean 3.3–5.6 % per state, 4.7 % averaged, on an AMD EPYC host on 2026-12-17,
    where one full suite's run, with the same code, read 6.6 % in one state: the settling
    layer's pressures fluctuate, so one state's mean is no tolerance to hold).
    Why not tighter: model.md's walls are position clamps without boundary
    particles, so the floor and surface layers miss part of their kernel support
    and pack in layers; with h = 1.7 spacings the density sum is coarse."""
    s, samples = settled_tank
    means = []
    for x, p in samples:
        worst, mean, bottom = metrics.hydrostatic_profile(x, p, s.scene.tank_size, s.fluid.particle_mass,
                                                          -s.fluid.gravity[2], s.spacing)
        means.append(mean)
        assert worst < 0.10
        assert bottom == pytest.approx(-s.fluid.rest_density * s.fluid.gravity[2] * 0.188, rel=0.15)  # ≈ ρ₀ g H
    assert np.mean(means) < 0.06


def test_hydrostatic_settles(settled_tank):
    """After settling: max |ρ/ρ₀ − 1| < 3 % (ρ₀ g H / k = 1 % at the bottom, plus the
    wall and surface layers), mean < 0.6 %, and the water is nearly at rest."""
    s, _ = settled_tank
    worst, mean = s.density_error()
    assert worst < 0.03 and mean < 0.006
    rms_speed = np.sqrt(2 * s.kinetic_energy() / (s.n * s.fluid.particle_mass))
    # m/s, against √(g H) = 1.4 m/s of the start-up waves; measured 0.007–0.021 m/s as the
    # same 3 s are cut into steps differently: the wall layers' jitter of model.md's walls
    assert rms_speed < 0.03


def test_drop_stays_finite_and_inside():
    """The thesis's instability case: no NaN, no particle out, nothing left at the lid."""
    s = load_solver("drop_3d")
    for _ in range(15):
        s.advance(0.1)
        assert np.isfinite(s.positions).all() and np.isfinite(s.velocities).all()
        assert inside_tank(s)
    lid = s.scene.tank_size[2]
    assert (s.positions[:, 2] > lid - 2 * s.spacing).sum() == 0


def test_particles_thrown_at_the_lid_fall_back():
    """The seed's defect "particles stay at the top": throw the water at the lid, then
    let gravity act; within a second nothing may remain near the lid."""
    s = load_solver("dam_break_3d")
    s.set_body_acceleration((0.0, 0.0, 60.0))
    s.advance(0.3)
    lid = s.scene.tank_size[2]
    assert (s.positions[:, 2] > lid - s.spacing).sum() > 0  # they did reach it
    s.set_body_acceleration((0.0, 0.0, 0.0))
    s.advance(1.0)
    assert (s.positions[:, 2] > lid - 2 * s.spacing).sum() == 0
    assert inside_tank(s)


def test_push_moves_centre_of_mass():
    s = load_solver("dam_break_2d")
    x0 = s.positions[:, 0].mean()
    s.set_body_acceleration((-5.0, 0.0, 0.0))  # against the wall: the column must lean back
    s.advance(0.2)
    assert s.positions[:, 0].mean() < load_solver("dam_break_2d").positions[:, 0].mean() + 0.0
    s2 = load_solver("dam_break_2d")
    s2.set_body_acceleration((5.0, 0.0, 0.0))
    s2.advance(0.2)
    assert s2.positions[:, 0].mean() - x0 > s.positions[:, 0].mean() - x0 + 0.01


def test_vortex_spins_the_fluid():
    s = load_solver("hydrostatic_3d", {"fluid": {"viscosity": 3.5}})
    c = np.array(s.scene.tank_size[:2]) / 2
    s.set_vortex(c[0], c[1], 0.15, 5.0)
    s.advance(0.3)
    r = s.positions[:, :2] - c
    lz = (r[:, 0] * s.velocities[:, 1] - r[:, 1] * s.velocities[:, 0]).sum()
    assert lz > 0  # counter-clockwise seen from above, as documented
    with pytest.raises(ValueError, match="outside"):
        s.set_vortex(-1.0, 0.2, 0.1, 1.0)


def test_droplet_growth_and_cap():
    s = load_solver("dam_break_3d", {"max_particles": 5200})
    n0, capacity0 = s.n, s.capacity
    # droplets side by side in the empty part of the tank, 0.12 m apart: none overlaps another
    centres = [(x, y, z) for x in np.arange(0.52, 1.15, 0.12) for y in np.arange(0.06, 0.45, 0.12)
               for z in np.arange(0.06, 0.65, 0.12)]
    reallocations, added = 0, 0
    for centre in centres:
        capacity = s.capacity
        try:
            added += s.add_droplet(centre, 0.04)
        except ParticleCapacityError as err:
            assert "max_particles" in str(err)
            break
        reallocations += s.capacity != capacity
    else:
        raise AssertionError("the cap was never reached")
    assert s.n == n0 + added and s.n <= 5200
    assert s.capacity > capacity0 and reallocations <= 4  # amortised: few, growing chunks
    before = s.positions.copy()
    with pytest.raises(ParticleCapacityError):
        s.add_droplet(centre, 0.04)
    np.testing.assert_array_equal(before, s.positions)  # the refusal changed nothing
    s.advance(0.05)
    assert np.isfinite(s.positions).all() and inside_tank(s)


@pytest.mark.parametrize("centre, radius", [((1.25, 0.25, 0.4), 0.04), ((0.5, 0.25, -0.1), 0.02),
                                            ((np.nan, 0.2, 0.3), 0.03), ((0.5, 0.25, 0.4), -1.0)])
def test_bad_droplet_refused(centre, radius):
    s = load_solver("dam_break_3d")
    n = s.n
    with pytest.raises(ValueError):
        s.add_droplet(centre, radius)
    assert s.n == n


def test_stiffness_refused_where_nothing_uses_it():
    """DFSPH has no equation of state: a new k would be taken and do nothing, so it is refused
    with the reason (the same k, as a parameter set that leaves it alone sends, is no change)."""
    s = load_solver("dam_break_3d_water")
    before = s.fluid
    with pytest.raises(ValueError, match="no stiffness"):
        s.set_parameters(stiffness=30.0)
    assert s.fluid == before
    s.set_parameters(stiffness=before.stiffness, viscosity=0.02)
    assert s.fluid.viscosity == 0.02


@pytest.mark.parametrize("name, value, words", [
    ("viscosity", -1.0, "outside"), ("stiffness", float("nan"), "finite"),
    ("surface_tension", 1e9, "outside"), ("particle_mass", 1.0, "cannot change"),
    ("viscositty", 1.0, "unknown")])
def test_bad_live_parameter_refused(name, value, words):
    s = load_solver("dam_break_3d")
    before = s.fluid
    with pytest.raises(ValueError, match=words):
        s.set_parameters(**{name: value})
    assert s.fluid == before


def test_stiffer_fluid_adapts_time_step():
    s = load_solver("dam_break_3d")
    s.advance(0.05)
    dt_soft = s.last_dt
    s.reset(stiffness=3000.0, viscosity=350.0)  # at once (a live rise would be ramped)
    s.advance(0.05)
    s.advance(0.02)
    cfl = 0.4 * s.fluid.support_radius / np.sqrt(3000.0)  # λ h / c with c = √k
    assert s.last_dt <= cfl and s.last_dt < dt_soft
    assert np.isfinite(s.positions).all() and inside_tank(s)


def test_non_finite_step_is_redone_smaller(monkeypatch):
    """A step whose state turns non-finite is undone and redone with Δt/4."""
    s = load_solver("dam_break_3d", {"time_step": {"mode": "fixed", "dt": 0.008}})
    real = solver_module.integration.motion_extremes
    calls = []

    def non_finite_once(velocity, accel, n):
        calls.append(n)
        if len(calls) == 1:
            velocity[0, 0] = np.nan  # as a blow-up would leave it
            return 0.0, 0.0, 1
        return real(velocity, accel, n)
    monkeypatch.setattr(solver_module.integration, "motion_extremes", non_finite_once)
    s.step()
    assert s.retries == 1 and s.last_dt == pytest.approx(0.002)
    assert np.isfinite(s.positions).all() and np.isfinite(s.velocities).all()


@pytest.mark.parametrize("scene, over", [
    ("dam_break_2d", {"density": "continuity", "negative_pressure": False, "fluid": {"stiffness": 300.0}}),
    ("dam_break_2d", {"fluid": {"stiffness": 300.0}}),
    ("dam_break_2d_water", {})])
def test_redone_step_ends_where_a_clean_smaller_step_ends(monkeypatch, scene, over):
    """A redone step starts again from the step's own state, so it ends exactly where a
    clean step of Δt/4 ends. With the continuity equation density is state and is restored;
    a kernel-sum density is not kept for a retry but summed again from the restored
    positions."""
    clean, redone = load_solver(scene, over), load_solver(scene, over)
    for s in (clean, redone):
        s.advance(0.05)
    clean.step(0.0002)
    fail_first_try(monkeypatch)
    redone.step(0.0008)
    assert redone.retries == 1
    ia, ib = np.argsort(clean.particle_ids), np.argsort(redone.particle_ids)
    np.testing.assert_array_equal(clean.densities[ia], redone.densities[ib])
    np.testing.assert_array_equal(clean.positions[ia], redone.positions[ib])
    assert not np.allclose(clean.densities, clean.fluid.rest_density)  # density did change


def test_divergence_raises_and_keeps_last_finite_state(monkeypatch):
    s = load_solver("dam_break_3d")
    before = state_by_id(s)
    monkeypatch.setattr(solver_module.integration, "motion_extremes", lambda v, a, n: (0.0, 0.0, 1))
    with pytest.raises(SimulationDiverged, match="non-finite"):
        s.step()
    assert s.retries == solver_module.MAX_RETRIES + 1
    np.testing.assert_array_equal(before[0], state_by_id(s)[0])


def test_far_too_large_fixed_step_stays_finite_and_inside():
    """k = 10⁶ at a fixed Δt = 0.01 s (300× the CFL limit): garbage physics, but the
    wall clamp and the checks keep every value finite and every particle inside."""
    s = load_solver("hydrostatic_3d", {"fluid": {"stiffness": 1e6},
                                             "time_step": {"mode": "fixed", "dt": 0.01}})
    for _ in range(100):
        s.step()
    assert np.isfinite(s.positions).all() and np.isfinite(s.velocities).all() and inside_tank(s)


def test_terms_are_skipped_when_unused():
    s = load_solver("hydrostatic_3d")  # scene disables surface tension
    assert not s.uses_surface_tension and s.uses_viscosity
    with pytest.raises(ValueError, match="disables surface tension"):
        s.set_parameters(surface_tension=0.07)
    s.set_parameters(viscosity=0.0)
    assert not s.uses_viscosity


def test_advance_lands_on_the_requested_time():
    s = load_solver("dam_break_2d")
    steps = s.advance(1 / 60)
    assert s.time == pytest.approx(1 / 60, abs=1e-15) and steps == s.last_substeps >= 1
    assert load_scene("dam_break_2d").dim == 2 and np.all(s.positions[:, 1] == 0.0)


def test_exactly_full_neighbour_list_keeps_every_neighbour():
    """A list with exactly as many slots as neighbours must not lose the last one to a later
    candidate (the branch-free append writes every candidate somewhere)."""
    wide = load_solver("dam_break_3d")
    entries = int(wide.neighbour_counts.max()) + 1  # the list holds the particle itself too
    tight = Solver(load_scene("dam_break_3d"), neighbour_slots=entries)
    np.testing.assert_array_equal(tight.densities, wide.densities)
    np.testing.assert_array_equal(tight.accelerations, wide.accelerations)
    assert tight.neighbour_slots > entries  # a full list counts as an overflow: it grew


def test_a_list_that_grows_mid_step_evolves_continuity_density_once():
    """When a list overflows, the search runs again; with continuity density each search also
    advances ρ, so the second must start from the same ρ as the first (it advanced it twice)."""
    scene = load_scene("dam_break_3d", CONTINUITY_30)
    wide, tight = Solver(scene), Solver(scene)
    for s in (wide, tight):
        s.advance(0.05)
    # the same lists in rows just long enough for the longest: the next search overflows one
    entries = int(wide.neighbour_counts.max()) + 1  # the list holds the particle itself too
    rows = tight._neighbour_list.reshape(tight._capacity, tight.neighbour_slots)[:, :entries]
    tight._neighbour_list = np.ascontiguousarray(rows).ravel()
    tight._least_slots = tight._stride = entries
    for s in (wide, tight):
        s.step(0.001)
    assert tight.neighbour_slots > entries
    np.testing.assert_allclose(tight.densities, wide.densities, rtol=1e-12)


def test_lists_grow_in_a_compressed_moment_and_shrink_after_it():
    """Neighbour lists start at 1.5 × the rest lattice's neighbours, grow when one is full and
    shrink once under half full, so a passing compression does not hold their memory."""
    s = load_solver("dam_break_3d")
    start = s.neighbour_slots
    assert start == int(1.5 * 19) + 2  # the thesis lattice: 19 neighbours within h = 1.68 spacings
    s._stride = 4 * start  # as after a compressed moment
    s._neighbour_list = np.zeros(s._capacity * s._stride, np.int32)
    s.step()
    assert s.neighbour_slots == max(int(s.neighbour_counts.max() * 1.25) + 2, start) < 2 * start


def fail_first_try(monkeypatch):
    """Make the first try of the next step report a bad state, as a blow-up would."""
    real = solver_module.integration.motion_extremes
    calls = []

    def bad_once(velocity, accel, n):
        calls.append(n)
        return (0.0, 0.0, 1) if len(calls) == 1 else real(velocity, accel, n)
    monkeypatch.setattr(solver_module.integration, "motion_extremes", bad_once)


@pytest.mark.parametrize("scene, overrides", [
    ("dam_break_2d", {"density": "continuity", "negative_pressure": False, "fluid": {"stiffness": 30.0}}),
    ("dam_break_2d", {"pressure_solver": "pcisph"}),
    ("dam_break_2d_water", {"pressure_solver": "pcisph"})], ids=["continuity", "pcisph", "pcisph on the spline"])
def test_redone_step_after_particles_changed_cells(monkeypatch, scene, overrides):
    """The failed try re-sorted the particles; the redone step must not read that try's
    neighbour lists against rows restored to the old order: it ends exactly where a clean
    step of Δt/4 ends."""
    clean, redone = (load_solver(scene, overrides) for _ in range(2))
    for s in (clean, redone):
        s.advance(0.4)  # the column is collapsing: particles cross cells every step
    ids_before = clean.particle_ids.copy()
    clean.step(0.001)
    assert not np.array_equal(ids_before, clean.particle_ids)  # the clean step re-sorted rows
    retries = redone.retries  # PCISPH redoes steps of its own in this collapse
    fail_first_try(monkeypatch)
    redone.step(0.004)
    assert redone.retries == retries + 1
    ia, ib = np.argsort(clean.particle_ids), np.argsort(redone.particle_ids)
    np.testing.assert_array_equal(clean.positions[ia], redone.positions[ib])
    np.testing.assert_array_equal(clean.densities[ia], redone.densities[ib])


@pytest.mark.parametrize("dt, words", [(-0.01, "positive"), (0.0, "positive"), (float("nan"), "finite"),
                                       (1.0, "largest")])
def test_bad_time_step_refused(dt, words):
    s = load_solver("dam_break_2d")
    before = state_by_id(s)
    with pytest.raises(ValueError, match=words):
        s.step(dt)
    assert s.time == 0.0 and s.steps == 0
    np.testing.assert_array_equal(before[0], state_by_id(s)[0])


@pytest.mark.parametrize("force", [
    lambda s: s.set_body_acceleration((1e12, 0.0, 0.0)),
    lambda s: s.set_body_acceleration((0.0, 0.0, 0.0), swirl=1e12),
    lambda s: s.set_vortex(0.6, 0.25, 0.1, 1e12)], ids=["linear", "swirl", "vortex"])
def test_forcing_is_bounded(force):
    s = load_solver("dam_break_3d")
    before = (s.forcing.body_acceleration, s.forcing.swirl, s.forcing.vortex_strength)
    with pytest.raises(ValueError, match="within"):
        force(s)
    assert (s.forcing.body_acceleration, s.forcing.swirl, s.forcing.vortex_strength) == before


def test_forcing_change_shortens_the_next_step():
    """The force limit 0.25 √(h/|a|max) must see a new push before the next step, not after."""
    s = load_solver("dam_break_3d")
    s.advance(0.02)
    calm = s.stable_time_step()
    s.set_body_acceleration((900.0, 0.0, 0.0))
    assert s.stable_time_step() <= 0.25 * np.sqrt(s.fluid.support_radius / 900.0) < calm


def test_a_droplet_touching_the_surface_joins_it():
    """A ball reaching into the water adds only its points a spacing or more from every particle
    (before: refused whole if it came within a spacing); one in the water is refused."""
    s = load_solver("hydrostatic_3d_water")
    water = s.positions.copy()
    top = water[:, 2].max()
    added = s.add_droplet((0.3, 0.15, top + 0.03), 0.07)  # its lower 4 cm reach into the water
    new = s.positions[s.particle_ids >= len(water)]
    assert added == len(new) > 0
    gap = np.sqrt(((new[:, None, :] - water[None, :, :]) ** 2).sum(2)).min()
    assert gap >= s.spacing * (1 - 1e-6)
    box = lattice_points(np.full(3, -0.07), np.full(3, 0.07), s.spacing, 3)
    whole = ((box ** 2).sum(1) <= 0.07 ** 2).sum()  # the ball's points in empty space
    assert added < 0.8 * whole  # the part inside the water was left out
    s.advance(0.5)
    assert np.isfinite(s.positions).all() and s.max_compression() < 0.05


@pytest.mark.parametrize("name", ["dam_break_mm_2d", "dam_break_mm_2d_water"])
def test_a_block_written_in_rest_spacings_fills_to_its_faces(name):
    """The lattice spacing, solved for ρ₀ from the kernel sum, lies 0.05 % off the rest
    spacing 0.02 m here; Martin & Moyce's 0.2 × 0.4 m column still fills 10 × 20, so H = 2a
    as the report compares (it filled 9 × 19 before: H/a = 2.11), none of it compressed
    and the lattice no more than 5 % of a spacing past the block's faces."""
    s = load_solver(name)
    x, z = s.positions[:, 0], s.positions[:, 2]
    a, H = x.max() - x.min() + s.spacing, z.max() - z.min() + s.spacing
    assert s.n == 200 and abs(H / a - 2.0) < 1e-9 and abs(a - 0.2) < 0.05 * s.spacing
    assert s.max_compression() < 1e-3
    assert len(lattice_points(np.zeros(3), np.full(3, 2.96 * s.spacing), s.spacing, 3)) == 27
    assert len(lattice_points(np.zeros(3), np.full(3, 2.94 * s.spacing), s.spacing, 3)) == 8


def test_a_droplet_reaching_past_the_lid_is_moved_under_it():
    """A ball poking out of the tank (a drop poured in at the lid, a click by a wall) lands
    where it fits, nearest to where it was asked for; one wholly outside is refused."""
    s = load_solver("dam_break_3d_water")
    lid, radius = s.scene.tank_size[2], 0.04
    asked = (0.9, 0.49, lid + 0.02)  # 2 cm above the lid, 1 cm inside the y = 0.5 m wall
    fitted = s.fit_droplet(asked, radius)
    np.testing.assert_allclose(fitted, (0.9, 0.5 - radius, lid - radius))
    n = s.n
    added = s.add_droplet(asked, radius)
    new = s.positions[s.particle_ids >= n]
    assert added == len(new) > 0 and inside_tank(s)
    # the same ball as one asked for where it fits: the lattice points of the fitted ball
    np.testing.assert_allclose(new.mean(0), fitted, atol=s.spacing)
    for outside in ((0.9, 0.25, lid + 0.05), (-0.05, 0.25, 0.3)):
        with pytest.raises(ValueError, match="outside the tank"):
            s.fit_droplet(outside, radius)
    with pytest.raises(ValueError, match="wider than the tank"):
        s.fit_droplet((0.6, 0.25, 0.3), 0.3)


@pytest.mark.parametrize("scene, centre, radius, words", [
    ("dam_break_3d", (0.8, 0.25, 0.4), 0.01, "smaller than the particle spacing"),
    ("dam_break_3d", (0.8, 0.25, 0.4), 0.0, "radius must be positive"),
    ("dam_break_3d", (0.2, 0.25, 0.25), 0.04, "is in the water"),
    ("dam_break_2d", (0.8, 0.3, 0.4), 0.04, "y = 0"),
    ("full_tank_2d", (0.3, 0.0, 0.3), 0.04, "holds at most")])
def test_droplet_refused_with_its_reason(scene, centre, radius, words):
    if scene == "full_tank_2d":
        s = load_solver("dam_break_2d", {"tank": {"size": [0.6, 0.6]},
                                               "fluid_blocks": [{"min": [0.0, 0.0], "max": [0.6, 0.6]}]})
    else:
        s = load_solver(scene)
    n = s.n
    with pytest.raises(ValueError, match=words):
        s.add_droplet(centre, radius)
    assert s.n == n


def test_finite_blow_up_is_caught():
    """A state that stays finite but is no longer a fluid (a particle at 10⁹ m/s) is not kept:
    the step is redone smaller and then reported, as a non-finite one is."""
    s = load_solver("dam_break_2d")
    s.velocities[0, 0] = 1e9
    with pytest.raises(SimulationDiverged, match="support radii"):
        s.step()


def test_finite_density_blow_up_is_caught():
    over = {"density": "continuity", "negative_pressure": False}
    s = load_solver("dam_break_2d", over)
    s.densities[0] = 100.0 * s.fluid.rest_density  # evolved density is state: it stays
    with pytest.raises(SimulationDiverged, match="density"):
        s.step()


def test_a_live_stiffness_rise_is_ramped():
    """Raising k on a compressed fluid at once releases the stored compression as a splash
    (measured on the settled default layer, k = 3 → 30: kinetic energy 0.35 → 35 J); the ramp
    lets it expand instead (measured: 2.2 J at most). Lowering k, and a reset, apply at once."""
    s = load_solver("dam_break_3d")
    s.advance(3.0)
    start = s.kinetic_energy()
    s.set_parameters(stiffness=30.0)
    s.set_parameters(viscosity=3.0)  # another parameter leaves the ramp going
    assert s.fluid.stiffness == 3.0 and s.stiffness_target == 30.0
    peak = 0.0
    while s.fluid.stiffness < 30.0:
        s.advance(0.05)
        peak = max(peak, s.kinetic_energy())
        assert s.time < 6.0, "the ramp must reach its target (ln 10 ramp times)"
    assert peak < 10 * max(start, 0.3)  # at once: 100× the energy at rest
    s.set_parameters(stiffness=1.0)  # lowering applies at once
    assert s.fluid.stiffness == 1.0 == s.stiffness_target
    s.reset(stiffness=1e6)  # a fresh state at rest stores nothing
    assert s.fluid.stiffness == 1e6 and s.time == 0.0
