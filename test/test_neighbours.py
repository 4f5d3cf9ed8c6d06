"""The grid neighbour search finds exactly the brute-force pairs."""
import numpy as np
import pytest

from sph_ros.solver.neighbours import Grid, brute_force_pairs, grid_neighbour_pairs

H = 0.0457
TANK = (0.5, 0.3, 0.4)


def check(position, size=TANK, reach=2):
    grid = Grid.over_tank(size, H, reach)
    assert grid_neighbour_pairs(position, grid, H) == brute_force_pairs(position, H)


@pytest.mark.parametrize("reach", [1, 2, 3])
def test_random_particles(reach):
    rng = np.random.default_rng(reach)
    check(rng.uniform(0, 1, (800, 3)) * TANK, reach=reach)


def test_particles_on_cell_borders():
    grid = Grid.over_tank(TANK, H)
    # a lattice exactly on the cell faces, plus points a hair either side of them
    axes = [np.arange(n + 1) * s for n, s in zip(grid.shape, grid.cell_size)]
    lattice = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    lattice = np.minimum(lattice, TANK)
    jitter = lattice + np.array([1e-12, -1e-12, 0.0])
    check(np.clip(np.concatenate([lattice, jitter]), 0, TANK))


def test_all_particles_in_one_cell():
    rng = np.random.default_rng(3)
    check(0.2 + rng.uniform(0, 0.5 * H / 2, (200, 3)))


def test_empty_and_single():
    check(np.zeros((0, 3)))
    check(np.array([[0.1, 0.1, 0.1]]))


def test_particles_at_the_walls():
    rng = np.random.default_rng(4)
    p = rng.uniform(0, 1, (600, 3)) * TANK
    p[:200, 0] = 0.0
    p[200:400, 2] = TANK[2]
    p[400:, :] = np.where(rng.uniform(size=(200, 3)) < 0.5, 0.0, TANK)
    check(p)


def test_two_dimensional_plane():
    rng = np.random.default_rng(5)
    p = rng.uniform(0, 1, (500, 3)) * (0.6, 0.0, 0.4)
    check(p, size=(0.6, 0.0, 0.4))
