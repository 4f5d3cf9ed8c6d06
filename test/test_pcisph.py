"""PCISPH (Solenthaler & Pajarola 2009) beside the model's WCSPH, and on the cubic spline
with the walls in the sums beside DFSPH."""
import numpy as np
import pytest

from sph_ros import metrics, simulate
from sph_ros.scene import SceneError, load_scene, load_solver
from sph_ros.solver.pcisph import delta_coefficient
from conftest import assert_thread_count_changes_nothing, inside_tank

PCISPH = {"pressure_solver": "pcisph", "time_step": {"dt": 0.005}}
WATER = {"pressure_solver": "pcisph"}  # the water scenes' pcisph settings (defaults_water.yaml)


@pytest.fixture(scope="module")
def settled():
    s = load_solver("hydrostatic_3d", PCISPH)
    s.advance(3.0)
    return s


def test_hydrostatic_compression_below_target(settled):
    """The largest compression max(ρ/ρ₀ − 1) stays under the 1 % target (+10 % margin, as the
    target is met on predicted, not final, positions); WCSPH's k = 3 compresses ~100×
    more. Surface particles stay below ρ₀ (no negative pressure)."""
    s = settled
    compression = s.densities / s.fluid.rest_density - 1.0
    target = s.scene.pcisph.density_error_target
    assert compression.max() < 1.1 * target
    assert s.last_compression < target and s.last_iterations <= s.scene.pcisph.max_iterations
    assert np.isfinite(s.positions).all() and inside_tank(s)


def test_pcisph_keeps_what_the_model_compresses(settled):
    """The trade-off the thesis describes: with its k = 3, WCSPH compresses the same tank
    by tens of per cent; PCISPH holds it to the target."""
    soft = load_solver("hydrostatic_3d", {"fluid": {"stiffness": 3.0}})
    soft.advance(1.0)
    assert (soft.densities / soft.fluid.rest_density - 1).max() > 10 * settled.scene.pcisph.density_error_target


def test_pressure_conserves_momentum():
    """The corrected pressure accelerations are pairwise antisymmetric: Σ m a_p = 0."""
    s = load_solver("dam_break_2d", PCISPH)
    s.advance(0.2)  # the column is falling: pressure holds it up
    a = s.pressure_accelerations
    assert s.last_iterations >= 3 and np.abs(a).max() > 1.0  # pressure did act
    assert np.abs(a.sum(0)).max() < 1e-12 * np.abs(a).sum()


def test_parallel_equals_serial():
    assert_thread_count_changes_nothing("dam_break_3d", PCISPH)


def test_delta_scales_as_rest_density_over_mass_squared():
    s = load_solver("hydrostatic_3d", PCISPH)
    d = delta_coefficient(s.fluid, 3, s.spacing)
    heavy = s.fluid.__class__(**{**s.fluid.__dict__, "rest_density": 2 * s.fluid.rest_density})
    assert d > 0 and delta_coefficient(heavy, 3, s.spacing) == pytest.approx(4 * d)


def test_switching_solvers_live():
    s = load_solver("hydrostatic_3d")  # k = 200: compressed ~1 %, which PCISPH takes over
    s.advance(0.5)
    s.set_pressure_solver("pcisph")
    s.advance(0.02)
    assert s.last_iterations >= 3 and np.isfinite(s.positions).all()
    with pytest.raises(ValueError, match="pressure solver"):
        s.set_pressure_solver("sph")


def test_a_live_switch_to_pcisph_is_refused_on_a_compressed_state():
    """PCISPH removes the compression it meets within one step: from WCSPH's settled
    k = 30 dam break (9.5 %) that threw particles at 10⁵ m/s, so above 5 × its 1 % target
    the switch is refused with the reason and nothing changes; a stiff layer (k = 200,
    1.2 %) is taken over and runs on."""
    soft = load_solver("hydrostatic_3d", {"fluid": {"stiffness": 30.0}})
    soft.advance(0.5)
    assert soft.max_compression() > 0.05
    with pytest.raises(ValueError, match="cannot take over this state live"):
        soft.set_pressure_solver("pcisph")
    assert soft.pressure_solver == "wcsph"
    stiff = load_solver("hydrostatic_3d")
    stiff.advance(1.0)
    stiff.set_pressure_solver("pcisph")
    stiff.advance(1.0)
    assert stiff.retries == 0 and np.isfinite(stiff.positions).all()


@pytest.fixture(scope="module")
def water_at_rest():
    """The water's hydrostatic tank under PCISPH from rest: (solver at 4 s, kinetic energy at 2 s)."""
    s = load_solver("hydrostatic_3d_water", WATER)
    s.advance(2.0)
    early = s.kinetic_energy()
    s.advance(2.0)
    return s, early


def test_on_the_spline_water_at_rest_stays_water(water_at_rest):
    """PCISPH on the cubic spline with the walls in the sums, from rest, at 4 s: mean
    |ρ/ρ₀ − 1| ≤ 0.1 % and the largest compression within its 0.2 % target (+10 %: the target
    is met on predicted positions), depth within 2 % of N m/(ρ₀ A), no step redone, and the
    tank settling (measured: 0.08 %, 0.18 %, 1.6 % short, kinetic energy 0.40 mJ against
    3.7 mJ at 2 s; with a 1 % target the floor still moved at 15–37 mm/s at 4 s)."""
    s, early = water_at_rest
    error = s.densities / s.fluid.rest_density - 1.0
    assert np.abs(error).mean() <= 0.001
    assert error.max() <= 1.1 * s.scene.pcisph.density_error_target
    assert abs(metrics.depth_error(s.positions, s.scene.tank_size, s.fluid.particle_mass,
                                   s.fluid.rest_density)) < 0.02
    assert s.retries == 0 and inside_tank(s)
    assert s.kinetic_energy() < 0.5 * early


def test_on_the_spline_pcisph_steps_stay_under_its_cap(water_at_rest):
    """At rest the velocity CFL would allow the scene's 1/60 s, at which its iterations
    diverged from rest; ``pcisph.max_dt`` (4 ms) caps PCISPH's steps, not DFSPH's."""
    s, _ = water_at_rest
    assert s.last_dt == pytest.approx(s.scene.pcisph.max_dt)
    s.set_pressure_solver("dfsph")
    assert s.step() > 2.0 * s.scene.pcisph.max_dt
    s.set_pressure_solver("pcisph")
    assert s.step() <= s.scene.pcisph.max_dt


def test_on_the_spline_parallel_equals_serial():
    assert_thread_count_changes_nothing("dam_break_3d_water", WATER)


def test_dfsph_and_pcisph_take_over_from_each_other_live_in_a_dam_break():
    """Live switches DFSPH → PCISPH → DFSPH in the middle of the water's 3D collapse (at 0.2
    and 0.6 s): at every step the energy stays at or below its start (μ and XSPH only take),
    no particle is compressed more than 1 % (``time_step.max_compression``, which PCISPH's
    steps keep too), none leaves the tank, each solver really runs, and PCISPH reports no
    divergence solve of DFSPH's."""
    s = load_solver("dam_break_3d_water")
    mass, g = s.fluid.particle_mass, -s.fluid.gravity[2]
    start = metrics.mechanical_energy(s.positions, s.velocities, mass, g)
    ran = set()
    for until, solver in ((0.2, "dfsph"), (0.6, "pcisph"), (1.0, "dfsph")):
        if s.pressure_solver != solver:
            s.set_pressure_solver(solver)
        while s.time < until - 1e-9:
            s.step()
            ran.add((s.pressure_solver, s.last_iterations > 0))
            # /diagnostics shows a divergence solve only while DFSPH runs one
            assert (s.last_divergence_iterations > 0) == (s.pressure_solver == "dfsph")
            assert metrics.mechanical_energy(s.positions, s.velocities, mass, g) <= start * (1 + 1e-6)
            assert s.max_compression() <= s.scene.time_step.max_compression + 1e-9
            assert np.isfinite(s.positions).all() and inside_tank(s)
    assert ran == {("dfsph", True), ("pcisph", True)}


@pytest.mark.parametrize("scene, overrides, words", [
    ("dam_break_2d", {"pcisph": {"xsph": 0.03}}, "pcisph.xsph smooths the cubic spline's PCISPH"),
    ("dam_break_2d_water", {"pcisph": {"xsph": 1.0}}, "0 ≤ max_dt < 1 s and 0 ≤ xsph < 1"),
    ("dam_break_2d_water", {"pcisph": {"max_dt": -0.001}}, "0 ≤ max_dt < 1 s and 0 ≤ xsph < 1"),
    ("dam_break_2d_water", {"pressure_solver": "pcisph", "density": "continuity", "negative_pressure": False},
     "the spline's solvers \\(DFSPH, PCISPH\\) sum density")])
def test_pcisph_settings_that_cannot_run_are_scene_errors(scene, overrides, words):
    with pytest.raises(SceneError, match=words):
        load_scene(scene, overrides)


def test_simulate_runs_a_scene_under_its_other_solver(capsys):
    """``simulate --pressure-solver`` (what ``make build`` warms the Numba cache with, so that
    the node's first live switch to PCISPH does not wait tens of seconds for its compile): the
    water's PCISPH runs, and a solver the kernel does not run is an argument error naming it."""
    assert simulate.main(["--pressure-solver", "pcisph", "--seconds", "0.01", "--report-every", "0.01"]) == 0
    out = capsys.readouterr().out
    assert "(3D, pcisph on cubic_spline)" in out and "retries 0" in out
    with pytest.raises(SystemExit) as exit_:
        simulate.main(["--pressure-solver", "wcsph", "--seconds", "0.01"])
    assert exit_.value.code == 2 and "does not run on kernel 'cubic_spline'" in capsys.readouterr().err
