"""The tank on a robot, without ROS: a moving tank frame (as an IMU measures it) and the load
the water puts on the tank (``wall_wrench``), against Newton and linear sloshing theory."""
from pathlib import Path

import numpy as np
import pytest

from sph_ros import metrics
from sph_ros.scene import load_scene
from sph_ros.solver import Solver, forces
from sph_ros.solver.solver import FORCING_SIZE, wall_wrench

from conftest import inside_tank

SCENES = Path(__file__).parent / "scenes"
PERIOD = 1.0 / 60.0  # s: the node's publishing period


def load(name):
    return Solver(load_scene(str(SCENES / f"{name}.yaml")))


def balance(s):
    return (s.time, s.momenta(), s.external_impulse.copy())


def run(s, seconds, sample=lambda s: ()):
    """Advance in node periods; per period (t, the wrench on the tank (6), *sample(s))."""
    rows, before = [], balance(s)
    for _ in range(round(seconds / PERIOD)):
        s.advance(PERIOD)
        now = balance(s)
        rows.append((s.time, *wall_wrench(before, now), *sample(s)))
        before = now
    return np.array(rows)


def test_the_frame_terms_are_the_rotating_frame_accelerations():
    """−f − ω × (ω × r) − 2 ω × v with r = x − p, against numpy's cross products."""
    rng = np.random.default_rng(3)
    x, v = rng.uniform(0, 1, (50, 3)), rng.normal(0, 1, (50, 3))
    f, omega, p = rng.normal(0, 3, (3, 3))
    forcing = np.zeros(FORCING_SIZE)
    forcing[0:3], forcing[13:16], forcing[16:19] = -f, omega, p
    r = x - p
    expected = -f - np.cross(omega, np.cross(omega, r)) - 2 * np.cross(omega, v)
    got = np.array([forces.external_acceleration(i, x, v, forcing) for i in range(50)])
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)
    m = 0.02
    total = np.array(forces.external_wrench(x, v, m, 50, forcing))
    np.testing.assert_allclose(total[:3], m * expected.sum(0), rtol=1e-10)
    np.testing.assert_allclose(total[3:], m * np.cross(x, expected).sum(0), rtol=1e-10)


def test_frame_motion_refuses_what_no_imu_reports():
    s = load("spin_3d_water")
    for bad in (dict(specific_force=(np.nan, 0, 9.81)), dict(specific_force=(0, 0, 1001.0)),
                dict(specific_force=(0, 0, 9.81), angular_velocity=(0, 0, 101.0)),
                dict(specific_force=(0, 0, 9.81), imu_position=(0, np.inf, 0))):
        with pytest.raises(ValueError):
            s.set_frame_motion(**bad)
    assert s.forcing.specific_force is None
    s2 = load("slosh_2d_water")
    with pytest.raises(ValueError, match="2D"):
        s2.set_frame_motion((0, 1.0, 9.81))
    with pytest.raises(ValueError, match="2D"):
        s2.set_frame_motion((0, 0, 9.81), (0, 0, 1.0))


def test_a_change_of_angular_velocity_is_the_euler_kick():
    """−α × r over the time between readings is Δv = −Δω × r: the water still at rest in the
    room turns at −Δω in the tank; an external impulse, so the walls' load does not see it."""
    s = load("spin_3d_water")
    where = np.array(s.scene.tank_size) / 2
    v0, x0 = s.velocities.copy(), s.positions.copy()
    s.set_frame_motion((0, 0, 9.81), (0, 0, 2.0), tuple(where))
    np.testing.assert_allclose(s.velocities - v0, -np.cross((0, 0, 2.0), x0 - where), atol=1e-12)
    m = s.fluid.particle_mass
    np.testing.assert_allclose(s.external_impulse[:3], m * (s.velocities - v0).sum(0), atol=1e-12)
    s.clear_frame_motion()  # the tank stops: +Δω × r back, and the scene's gravity
    np.testing.assert_allclose(s.velocities, v0, atol=1e-12)
    assert s.forcing.angular_velocity == (0, 0, 0) and s.forcing.specific_force is None


@pytest.fixture(scope="module")
def sloshing_tank():
    """The 2D water tank settled for 1 s, then its load at rest over 1 s."""
    s = load("slosh_2d_water")
    s.advance(1.0)
    mass = s.n * s.fluid.particle_mass
    rest = run(s, 1.0, lambda s: mass * np.cross(s.positions.mean(0), s.fluid.gravity))
    return s, mass, rest


def test_the_load_at_rest_is_the_weight_and_its_torque(sloshing_tank):
    """At rest the tank carries the water's weight, (0, 0, −M g), and the weight's torque about
    the frame's origin, within 1 % (means over a second of node periods; a single period
    scatters by a few per cent with the particles' motion)."""
    s, mass, rest = sloshing_tank
    weight = mass * np.array(s.fluid.gravity)
    force, torque, weight_torque = rest[:, 1:4].mean(0), rest[:, 4:7].mean(0), rest[:, 7:10].mean(0)
    assert np.linalg.norm(force - weight) < 0.01 * np.linalg.norm(weight), force
    assert np.linalg.norm(torque - weight_torque) < 0.01 * np.linalg.norm(weight_torque), torque
    assert np.abs(rest[:, 3] - weight[2]).max() < 0.1 * np.linalg.norm(weight)


def test_a_step_in_acceleration_sloshes_at_the_first_mode_and_loads_the_tank(sloshing_tank):
    """An IMU that reads f = (a, 0, g): the tank accelerates along +x. The horizontal load
    swings about −M a at the first sloshing period of linear theory, 2π/√(g k tanh(k d)),
    k = π/L (within 5 %); with a = 3 m/s² the water leans towards −x and the mean load over
    two periods is −M·3 N within 5 %."""
    s, mass, _ = sloshing_tank
    g = -s.fluid.gravity[2]
    depth = s.n * s.fluid.particle_mass / (s.fluid.rest_density * s.scene.tank_size[0])
    theory = metrics.standing_wave_period(s.scene.tank_size[0], depth, g)
    s.set_frame_motion((0.5, 0.0, g))
    small = run(s, 3.2 * theory)
    # a decaying sinusoid fitted to the load: the particles' scatter (tens of N a period)
    # crosses the mean too often for mean crossings to time the 1.3 s swing
    period = metrics.damped_oscillation(small[:, 0], small[:, 1], 0.3 * theory, 3.0 * theory).period
    assert period == pytest.approx(theory, rel=0.05)
    assert small[:, 1].mean() == pytest.approx(-0.5 * mass, rel=0.1)

    x_before = s.positions[:, 0].mean()
    s.set_frame_motion((3.0, 0.0, g))
    large = run(s, 3 * theory, lambda s: (s.positions[:, 0].mean(),))
    assert large[-1, 7] < x_before - 0.02
    last_two = large[-round(2 * theory / PERIOD):]
    assert last_two[:, 1].mean() == pytest.approx(-3.0 * mass, rel=0.05)
    assert inside_tank(s)


def test_a_spinning_tank_spins_the_water_up():
    """A tank turned on to ω ẑ about its centre: just after the turn the water, still at rest
    in the room, turns at −ω in the tank frame (its relative angular momentum opposes ω); the
    walls and viscosity then take it along, so its angular momentum in the room, relative
    plus I ω, has ω's sign, grows, and stays below that of the water turning rigidly, I ω."""
    s = load("spin_3d_water")
    s.advance(0.3)
    centre = np.array(s.scene.tank_size) / 2
    omega = 2.0

    def room_spin(s):
        """(L_z relative to the tank about the axis, L_z in the room, I_z ω) per metre of axis."""
        r, m = s.positions - centre, s.fluid.particle_mass
        relative = m * (r[:, 0] * s.velocities[:, 1] - r[:, 1] * s.velocities[:, 0]).sum()
        rigid = m * (r[:, 0] ** 2 + r[:, 1] ** 2).sum() * omega
        return relative, relative + rigid, rigid

    s.set_frame_motion((0, 0, -s.fluid.gravity[2]), (0, 0, omega), tuple(centre))
    s.advance(PERIOD)
    relative, room, rigid = room_spin(s)
    assert relative < -0.2 * rigid and 0 < room < rigid
    s.advance(2.0)
    later = room_spin(s)
    assert room < later[1] < 1.05 * rigid
    assert inside_tank(s)
