"""PCISPH (Solenthaler & Pajarola 2009) beside the model's WCSPH."""
import numpy as np
import pytest

from sph_ros.scene import load_solver
from sph_ros.solver.pcisph import delta_coefficient
from conftest import assert_thread_count_changes_nothing, inside_tank

PCISPH = {"pressure_solver": "pcisph", "time_step": {"dt": 0.005}}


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
