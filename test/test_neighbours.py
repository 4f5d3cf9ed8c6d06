"""The grid neighbour search finds exactly the brute-force pairs."""
import numpy as np
import pytest

from sph_ros.solver.neighbours import Grid, _counting_sort, brute_force_pairs, grid_neighbour_pairs, permute_rows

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


@pytest.mark.parametrize("presorted", [False, True])
def test_the_cell_sort_is_numpys_stable_argsort(presorted):
    """The counting sort places runs of one cell at once (particles come nearly in cell order):
    the order and the cell starts are those of a stable sort, for cells in runs or shuffled,
    empty cells and a last cell included."""
    rng = np.random.default_rng(6)
    n_cells = 50
    cell = rng.integers(0, n_cells, 700).astype(np.int32)
    cell[-3:] = n_cells - 1
    if presorted:
        cell = np.repeat(np.sort(cell)[::7], 7)[:700]
    cell_start, order = np.zeros(n_cells + 1, np.int64), np.full(710, -1, np.int64)
    _counting_sort(cell, len(cell), n_cells, cell_start, order)
    assert np.array_equal(order[:len(cell)], np.argsort(cell, kind="stable"))
    assert np.array_equal(cell_start, np.searchsorted(np.sort(cell), np.arange(n_cells + 1)))
    assert np.all(order[len(cell):] == -1)


def test_permute_rows_gathers_1d_and_2d_rows():
    rng = np.random.default_rng(7)
    order = rng.permutation(90)
    for source in (rng.uniform(size=(100, 3)), rng.uniform(size=100), np.arange(100)):
        target = np.full_like(source, -1)
        permute_rows(source, order, 90, target)
        assert np.array_equal(target[:90], source[order]) and np.all(target[90:] == -1)
