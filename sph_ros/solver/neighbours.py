"""Uniform-grid neighbour search with a counting sort by cell.

The tank [0, L] is cut into cells no smaller than h/R (R = ``reach``), so all
neighbours of a particle lie within R cells of its own along each axis.
Each step the particles are counting-sorted by cell and every per-particle
array is permuted into that order (as CompactNSearch does): the particles of
one cell are then contiguous, and because the cell index runs fastest along x,
the cells of a row form one contiguous index range.

The neighbour lists are built by tiles of R × R × R cells (h wide): the candidates of all
the particles of a tile, the 3R cells per axis around it (3h), are copied once into
contiguous buffers, and each particle of the tile tests all of them in a loop LLVM
vectorises, into a hit mask whose set bits it then appends (``build_lists``). Searching each particle's own
(2R+1)³ cells instead, in (2R+1)² short row ranges, cost 1.3× as much (3D water dam
break, 4536 particles), though it tests fewer candidates ((5h/2)³ against (3h)³ at R = 2).
The tiled search tests (3h)³ whatever R, so R = 1 (tiles of one cell) is the default: it
sorts into 8× fewer cells and copies 9 row ranges a tile instead of 36 (list build 0.53
against 0.58 ms, water dam break at 0.5 s; 0.42–0.46 against 0.53 ms, thesis dam break).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit, prange
from numba.extending import overload
from numba.cpython.unsafe.numbers import trailing_zeros  # LLVM's cttz, as Numba's own integer code uses


@dataclass(frozen=True)
class Grid:
    """Cells over the tank box [0, size] (m): ``shape`` cells of ``cell_size`` (m) each,
    neighbours searched ``reach`` cells away."""

    shape: tuple
    cell_size: tuple
    reach: int

    @classmethod
    def over_tank(cls, size, support_radius, reach=1):
        """Cells at least h/reach wide along each axis; an axis of zero extent (2D) gets one cell."""
        shape, cell = [], []
        for extent in size:
            n = max(1, int(extent * reach // support_radius)) if extent > 0 else 1
            shape.append(n)
            cell.append(extent / n if extent > 0 else 1.0)
        return cls(tuple(shape), tuple(cell), reach)

    @property
    def n_cells(self):
        return self.shape[0] * self.shape[1] * self.shape[2]

    @property
    def tile_shape(self):
        """Tiles of ``reach`` cells per axis (``build_lists``) covering the grid."""
        return tuple(-(-c // self.reach) for c in self.shape)

    @property
    def n_tiles(self):
        tx, ty, tz = self.tile_shape
        return tx * ty * tz

    def args(self):
        """Scalars in the order the Numba functions take them."""
        (nx, ny, nz), (sx, sy, sz) = self.shape, self.cell_size
        return nx, ny, nz, 1.0 / sx, 1.0 / sy, 1.0 / sz, self.reach


@njit(inline="always", cache=True)
def cell_coordinate(x, inv_size, n):
    c = int(x * inv_size)
    if c < 0:
        return 0
    if c >= n:
        return n - 1
    return c


@njit(inline="always", cache=True)
def particle_cell(position, i, nx, ny, nz, ix, iy, iz):
    """Cell coordinates (cx, cy, cz) of particle i."""
    return (cell_coordinate(position[i, 0], ix, nx), cell_coordinate(position[i, 1], iy, ny),
            cell_coordinate(position[i, 2], iz, nz))


@njit(parallel=True, cache=True, nogil=True)
def _cell_indices(position, n, cell, nx, ny, nz, ix, iy, iz, reach):
    for i in prange(n):
        cx, cy, cz = particle_cell(position, i, nx, ny, nz, ix, iy, iz)
        cell[i] = cx + nx * (cy + ny * cz)


@njit(cache=True, nogil=True)
def _counting_sort(cell, n, n_cells, cell_start, order):
    """Stable counting sort: ``order`` lists particles cell by cell; cell c holds
    sorted indices cell_start[c] .. cell_start[c+1]-1.

    The particles come in the last sort's order, so consecutive ones mostly share a cell
    (4536 particles in 340–580 runs): a run is counted and placed at once, not one
    increment of the same counter after another, each waiting on the last (thesis and
    water dam breaks at 0.3 s: 30–34 µs a sort against 10–11)."""
    cell_start[:] = 0
    i = 0
    while i < n:
        c, j = cell[i], i + 1
        while j < n and cell[j] == c:
            j += 1
        cell_start[c + 1] += j - i
        i = j
    for c in range(n_cells):
        cell_start[c + 1] += cell_start[c]
    cursor = cell_start[:n_cells].copy()
    i = 0
    while i < n:  # the same runs, each placed from its cell's cursor
        c, first, j = cell[i], cursor[cell[i]], i
        while j < n and cell[j] == c:
            order[first + j - i] = j
            j += 1
        cursor[c] = first + j - i
        i = j


@njit(parallel=True, cache=True, nogil=True)
def permute_rows(source, order, n, target):
    """target[k] = source[order[k]] for the first n rows (a gather, race-free)."""
    for k in prange(n):
        _copy_row(source, order[k], target, k)


def _copy_row(source, j, target, k):
    """target[k] = source[j] (compiled by ``_copy_row_of``)."""
    raise NotImplementedError("compiled code only")


@overload(_copy_row, inline="always")
def _copy_row_of(source, j, target, k):
    """Element by element for a 2-D array: its rows assigned as slices cost 36 µs for 4536
    rows of 3, against 11 (2 threads)."""
    if source.ndim == 1:
        def copy(source, j, target, k):
            target[k] = source[j]
    else:
        def copy(source, j, target, k):
            for a in range(source.shape[1]):
                target[k, a] = source[j, a]
    return copy


def sort_by_cell(position, n, grid, cell, cell_start, order):
    """Fill ``order`` (the permutation into cell order) and ``cell_start`` (see _counting_sort)."""
    _cell_indices(position, n, cell, *grid.args())
    _counting_sort(cell, n, grid.n_cells, cell_start, order)


@njit(cache=True, nogil=True)
def _occupied_tiles(cell_start, nx, ny, nz, reach, tiles):
    """The tiles holding a particle, in index order, into the front of ``tiles`` (one slot
    per tile of the grid, used first as their marks), read off the sort's ``cell_start``;
    returns their number."""
    ntx, nty = -(-nx // reach), -(-ny // reach)
    tiles[:] = 0
    for cz in range(nz):
        for cy in range(ny):
            base = nx * (cy + ny * cz)
            for cx in range(nx):
                if cell_start[base + cx + 1] > cell_start[base + cx]:
                    tiles[cx // reach + ntx * (cy // reach + nty * (cz // reach))] = 1
    count = 0
    for t in range(len(tiles)):
        if tiles[t]:
            tiles[count] = t  # count ≤ t: a mark not yet read is never overwritten
            count += 1
    return count


@njit(inline="always", cache=True)
def _tile_window(t, nx, ny, nz, reach):
    """Tile t's first cell (cx, cy, cz) and the cells its particles search: x from x0 to x1
    (inclusive), y and z as range() bounds."""
    ntx, nty = -(-nx // reach), -(-ny // reach)
    cx, cy, cz = (t % ntx) * reach, ((t // ntx) % nty) * reach, (t // (ntx * nty)) * reach
    return (cx, cy, cz, max(cx - reach, 0), min(cx + 2 * reach - 1, nx - 1),
            max(cy - reach, 0), min(cy + 2 * reach, ny), max(cz - reach, 0), min(cz + 2 * reach, nz))


@njit(inline="always", cache=True)
def _window_size(cell_start, nx, ny, x0, x1, ylo, yhi, zlo, zhi):
    """Particles in the window's cells (see ``_tile_window``)."""
    m = 0
    for z in range(zlo, zhi):
        for y in range(ylo, yhi):
            base = nx * (y + ny * z)
            m += cell_start[base + x1 + 1] - cell_start[base + x0]
    return m


@njit(inline="always", cache=True)
def list_slots(array, i, stride, neighbour_count):
    """The slots of particle i's list in ``array`` (the neighbour list, or a per-pair array laid
    out like it), as a view indexed from 0. The pair loops index these views, not
    ``array[i * stride + c]``: Numba guards every signed index against wrapping round from the
    end, and on a computed index the guard kept LLVM from loading the slots as one vector
    (the DFSPH pressure kick, 4536 particles at rest: 360 µs a pass against 134 with views)."""
    first = i * stride
    return array[first:first + neighbour_count[i]]


TILE_CHUNKS = 64  # tiles are handed to the threads in this many runs of consecutive tiles
WORD = 64  # candidates tested per hit mask (the bits of a uint64)
FAR = 1e30  # a padding candidate's coordinates (m): never within h


@njit(parallel=True, cache=True, nogil=True)
def build_lists(position, n, cell_start, nx, ny, nz, ix, iy, iz, reach, h, neighbour_list, stride, neighbour_count,
                tiles):
    """Every particle's neighbour list: the particles closer than h (itself included), in
    cell order, into ``neighbour_list[i*stride:]`` and their number into ``neighbour_count``,
    tile by tile (module docstring); ``tiles`` is scratch, one int32 per tile of the grid.

    The candidates are tested WORD at a time into the bits of a hit mask (a loop LLVM
    vectorises), and the hits are appended by walking the mask's set bits, so the append's
    work goes with the hits (about a sixth of the candidates) rather than the candidates.
    Appending every candidate branch-free instead, with only a hit advancing the count (a
    branch per candidate mispredicts on most hits), cost 1.17-1.3× as much (list build, 3D
    water dam break at 0.4 s, 4536 particles: 0.50 against 0.43 ms; thesis dam break at 0.3 s,
    21 600 particles: 6.6 against 5.1 ms; 2026-12-22). All of a particle's masks are made
    before any is walked: each walk's exit is mispredicted, and walking each mask as soon as it
    was made left the next mask's compares waiting behind that (list build 5.27–5.35 against
    4.50–4.64 ms, thesis dam break at 0.3 s, 21 600 particles; 0.48–0.61 against 0.44–0.59 ms,
    the water dam break at 0.3 s and 12 s; the Zen 3 host, 2026-12-22). A hit past the list's last slot is
    written into that slot, so a count of ``stride`` or more means the list overflowed and
    must grow (the last slot is scratch)."""
    h2 = h * h
    occupied = _occupied_tiles(cell_start, nx, ny, nz, reach, tiles)
    chunks = min(occupied, TILE_CHUNKS)
    for chunk in prange(chunks):
        first, last = chunk * occupied // chunks, (chunk + 1) * occupied // chunks
        most = 0
        for k in range(first, last):
            _, _, _, x0, x1, ylo, yhi, zlo, zhi = _tile_window(tiles[k], nx, ny, nz, reach)
            most = max(most, _window_size(cell_start, nx, ny, x0, x1, ylo, yhi, zlo, zhi))
        most = -(-most // WORD) * WORD
        # the candidates, structure of arrays, once per run of tiles at its largest window
        cand_x, cand_y, cand_z = np.empty(most), np.empty(most), np.empty(most)
        cand_index = np.empty(most, np.int32)
        masks = np.empty(most // WORD, np.uint64)  # one particle's hit masks, a word each
        for k in range(first, last):
            cx, cy, cz, x0, x1, ylo, yhi, zlo, zhi = _tile_window(tiles[k], nx, ny, nz, reach)
            m = 0
            for z in range(zlo, zhi):
                for y in range(ylo, yhi):
                    base = nx * (y + ny * z)
                    for j in range(cell_start[base + x0], cell_start[base + x1 + 1]):
                        cand_x[m], cand_y[m], cand_z[m] = position[j, 0], position[j, 1], position[j, 2]
                        cand_index[m] = j
                        m += 1
            words = -(-m // WORD)
            for c in range(m, words * WORD):  # the last word's padding
                cand_x[c] = cand_y[c] = cand_z[c] = FAR
            for z in range(cz, min(cz + reach, nz)):
                for y in range(cy, min(cy + reach, ny)):
                    base = nx * (y + ny * z)
                    for i in range(cell_start[base + cx], cell_start[base + min(cx + reach, nx)]):
                        xi, yi, zi = position[i, 0], position[i, 1], position[i, 2]
                        # unsigned: no negative-index guard on each store (1194 against 964 µs a
                        # build, water dam break at 0.3 s, with the earlier append)
                        slots = neighbour_list[i * stride:(i + 1) * stride]
                        for w in range(words):
                            first_candidate = w * WORD
                            hits = np.uint64(0)
                            for c in range(WORD):  # vectorised
                                dx = xi - cand_x[first_candidate + c]
                                dy = yi - cand_y[first_candidate + c]
                                dz = zi - cand_z[first_candidate + c]
                                hits |= np.uint64(dx * dx + dy * dy + dz * dz < h2) << np.uint64(c)
                            masks[w] = hits
                        last_slot, count = np.uint64(stride - 1), np.uint64(0)
                        for w in range(words):
                            hits, first_candidate = masks[w], w * WORD
                            while hits:
                                slots[min(count, last_slot)] = cand_index[first_candidate + trailing_zeros(hits)]
                                count += np.uint64(1)
                                hits &= hits - np.uint64(1)  # the lowest set bit cleared
                        neighbour_count[i] = count


def grid_neighbour_pairs(position, grid, h):
    """Set of pairs (i, j), i < j, closer than h, from the solver's own sort and neighbour
    lists (for tests and tools). Indices refer to ``position`` as given (the sort is undone)."""
    n = len(position)
    position = np.ascontiguousarray(position, dtype=np.float64)
    cell = np.empty(n, np.int32)
    cell_start = np.empty(grid.n_cells + 1, np.int32)
    order = np.empty(n, np.int32)
    sort_by_cell(position, n, grid, cell, cell_start, order)
    stride = n + 1  # room for every particle and the scratch slot: no list can overflow
    neighbour_list = np.zeros(n * stride, np.int32)
    count = np.zeros(n, np.int32)
    build_lists(position[order], n, cell_start, *grid.args(), h, neighbour_list, stride, count,
                np.zeros(grid.n_tiles, np.int32))
    return {(min(order[a], order[b]), max(order[a], order[b]))
            for a in range(n) for b in neighbour_list[a * stride:a * stride + count[a]] if b > a}


def brute_force_pairs(position, h):
    """All pairs (i, j), i < j, closer than h, by testing every pair (the reference)."""
    d2 = ((position[:, None, :] - position[None, :, :]) ** 2).sum(-1)
    i, j = np.nonzero(np.triu(d2 < h * h, k=1))
    return set(zip(i.tolist(), j.tolist()))
