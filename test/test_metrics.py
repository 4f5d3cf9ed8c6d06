"""The error measures on synthetic data with known answers."""
import math

import numpy as np
import pytest

from sph_ros import metrics


def test_surge_front_ignores_lone_splashes():
    pos = np.array([[0.1, 0, 0], [0.5, 0, 0], [0.9, 0, 0]])
    assert metrics.surge_front(pos, np.array([5, 5, 0])) == 0.5
    assert metrics.surge_front(pos, np.array([0, 0, 0])) == 0.9  # nothing attached: plain max


def test_front_error_is_zero_on_the_data_and_known_offset():
    T = np.linspace(0, 4, 50)
    assert metrics.front_error(T, 1 + T, [1.0, 2.0, 3.0], [2.0, 3.0, 4.0]) == (0.0, 3)
    rms, n = metrics.front_error(T, 1.5 + T, [1.0, 2.0, 9.0], [2.0, 3.0, 10.0])
    assert rms == pytest.approx(0.5) and n == 2  # T = 9 lies outside the simulated range


def test_front_error_holds_an_early_front_at_the_wall():
    """A run that stopped at T = 2 when its front reached the wall is compared at T = 3 as
    still at the wall; the experiment's point beyond the wall (Z = 5 > 3.5) is left out."""
    T = np.linspace(0, 2, 21)
    rms, n = metrics.front_error(T, 1 + T, [1.0, 2.0, 3.0, 4.0], [2.0, 3.0, 3.4, 5.0], T_end=4.0, Z_wall=3.5)
    assert n == 3 and rms == pytest.approx(math.sqrt(0.4 ** 2 / 3))


def test_front_speed_ignores_an_early_offset():
    T = np.linspace(0.0, 6.0, 61)
    Z = 1.5 * T + np.where(T < 1.0, 0.0, 0.3)  # a lead of 0.3 gained before T = 1
    assert metrics.front_speed(T, Z) == pytest.approx(1.5)
    assert metrics.front_speed(T, Z, 0.5, 1.5) == pytest.approx(1.8)
    assert math.isnan(metrics.front_speed(T, Z, 2.0, 2.0))


def test_depth_error_reads_zero_on_whole_layers_and_twice_a_sag():
    """6 × 4 × 3 sites of s = 0.1 m³/1000 kg in a 0.6 × 0.4 m tank: 3 layers from s/2 stand
    exactly their rest depth 0.3 m; the whole lattice 1 cm lower reads 2 cm short."""
    s = 0.1
    grid = np.stack(np.meshgrid(*(np.arange(k) + 0.5 for k in (6, 4, 3)), indexing="ij"), -1).reshape(-1, 3) * s
    mass = 1000.0 * s ** 3
    assert metrics.depth_error(grid, (0.6, 0.4, 1.0), mass, 1000.0) == pytest.approx(0.0, abs=1e-12)
    sag = grid - [0.0, 0.0, 0.01]
    assert metrics.depth_error(sag, (0.6, 0.4, 1.0), mass, 1000.0) == pytest.approx(-0.02 / 0.3)


def test_dimensionless_front():
    T, Z = metrics.dimensionless_front([0.5], [0.4], a=0.2, g=9.82)
    assert T[0] == pytest.approx(0.5 * math.sqrt(2 * 9.82 / 0.2)) and Z[0] == pytest.approx(2.0)


def test_damped_oscillation_of_a_scattered_drifting_decaying_sine():
    """Scatter as large as half the swing, a drift, and a swing that decays e-fold in 2 s (its
    last periods smaller than the scatter): the fit still finds the 1.3 s period, the decay,
    the first amplitude and the swing's share of the variance."""
    t = np.arange(0, 8.0, 1 / 60)
    rng = np.random.default_rng(2)
    x = -140 + 60 * np.exp(-0.5 * t) * np.sin(2 * np.pi * t / 1.3 + 0.4) + 5 * t + rng.normal(0, 30, len(t))
    fit = metrics.damped_oscillation(t, x, 0.4, 4.0)
    assert fit.period == pytest.approx(1.3, rel=0.02)
    assert fit.decay_rate == pytest.approx(0.5, rel=0.25)
    assert fit.amplitude == pytest.approx(60, rel=0.15)
    # the swing's mean square, 60² (1 − e^(−8)) / (4 · 0.5 · 8) = 225, against the scatter's 900
    assert fit.explained == pytest.approx(225 / 1125, abs=0.05)


def test_damped_oscillation_of_scatter_explains_little():
    """White scatter on a line has no swing: the best sinusoid explains a few per cent of it."""
    t = np.arange(0, 8.0, 1 / 60)
    x = 2.0 * t + np.random.default_rng(3).normal(0, 1, len(t))
    assert metrics.damped_oscillation(t, x, 0.4, 4.0).explained < 0.1


def test_damped_oscillation_of_a_clean_sine():
    """An undamped sine offset from zero, with its record starting late: its period to 0.05 %,
    no decay and its amplitude."""
    t = np.linspace(3.0, 13.0, 4001)
    fit = metrics.damped_oscillation(t, 3 + 2 * np.sin(2 * np.pi * t / 1.3), 0.4, 4.0)
    assert fit.period == pytest.approx(1.3, rel=5e-4)
    assert fit.decay_rate == pytest.approx(0.0, abs=1e-3)
    assert fit.amplitude == pytest.approx(2.0, rel=1e-3)
    assert fit.explained > 0.9999


def test_standing_wave_period_limits():
    g = 9.82
    # deep water: T = √(2π L' / g) with wavelength 2L; shallow: T = 2L/√(g d)
    assert metrics.standing_wave_period(1.0, 50.0, g) == pytest.approx(math.sqrt(2 * math.pi * 2.0 / g), rel=1e-6)
    assert metrics.standing_wave_period(100.0, 0.1, g) == pytest.approx(200 / math.sqrt(g * 0.1), rel=1e-3)


def test_pareto_front():
    costs, errors = [1, 2, 3, 4, 5], [5, 3, 4, 1, 2]
    assert metrics.pareto_front(costs, errors) == [0, 1, 3]


def test_hydrostatic_profile_of_an_exact_column():
    # a lattice column whose pressures are exactly the weight above: zero error
    spacing, m, g = 0.02, 0.008, 9.82
    xs = np.arange(0.01, 0.4, spacing)
    zs = np.arange(0.01, 0.3, spacing)
    X, Y, Z = np.meshgrid(xs, xs, zs, indexing="ij")
    pos = np.stack([X.ravel(), Y.ravel(), Z.ravel()], 1)
    size = (0.4, 0.4, 0.5)
    middle = np.all(np.abs(pos[:, :2] - 0.2) < 0.1, axis=1)
    area = 0.2 * 0.2
    p = np.zeros(len(pos))
    z = pos[middle, 2]
    rank = np.empty(len(z))
    rank[np.argsort(-z)] = np.arange(len(z))
    p[middle] = g * m * (rank + 0.5) / area
    worst, mean, bottom = metrics.hydrostatic_profile(pos, p, size, m, g, spacing)
    assert worst == pytest.approx(0, abs=1e-12) and mean == pytest.approx(0, abs=1e-12)
    worst, mean, _ = metrics.hydrostatic_profile(pos, p * 1.1, size, m, g, spacing)
    assert 0.02 < mean < 0.1 and worst >= mean


def test_mechanical_energy():
    pos = np.array([[0, 0, 1.0], [0, 0, 2.0]])
    vel = np.array([[1.0, 0, 0], [0, 0, 0]])
    assert metrics.mechanical_energy(pos, vel, 2.0, 9.82) == pytest.approx(1.0 + 2 * 9.82 * 3)


def test_martin_moyce_data_is_read_whole():
    from sph_ros.report.cases import martin_moyce
    T, Z = martin_moyce()
    assert len(T) == 15 and (T[0], Z[0]) == (0.832, 1.217) and (T[-1], Z[-1]) == (9.237, 13.970)
    assert (np.diff(T) > 0).all() and (np.diff(Z) > 0).all()
