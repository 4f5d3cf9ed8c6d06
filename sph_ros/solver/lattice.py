"""Square (2D, x–z plane) and cubic lattices: how blocks and droplets are filled."""
from __future__ import annotations

import numpy as np

from .cubic_spline import cubic, cubic_constant
from .kernels import kernel_constants
from .parameters import FluidParameters


def lattice_spacing(fluid: FluidParameters, dim: int, kernel: str = "mueller2003") -> float:
    """Spacing of a square/cubic lattice whose kernel-sum density equals ρ₀, m (Poly6 for
    ``mueller2003``, model.md 4.17; the M4 spline for ``cubic_spline``).

    The rest spacing (m/ρ₀)^(1/dim) gives a lattice density a few per cent off
    ρ₀ (3D defaults: 961 kg/m³); starting from this spacing instead keeps the
    initial block at rest rather than contracting."""
    h = fluid.support_radius
    d2 = (lattice_offsets(dim, int(h / fluid.rest_spacing(dim)) + 3) ** 2).sum(1)
    if kernel == "cubic_spline":
        sigma = cubic_constant(dim, h)
        distance = np.sqrt(d2)

        def density(s):
            near = distance[distance * s < h] * s
            return fluid.particle_mass * sum(cubic(r, h, sigma) for r in near)
    else:
        c = kernel_constants(dim, h).poly6

        def density(s):
            q = np.clip(h * h - d2 * s * s, 0.0, None)
            return fluid.particle_mass * c * (q ** 3).sum()

    lo, hi = 0.5 * fluid.rest_spacing(dim), 2.0 * fluid.rest_spacing(dim)
    for _ in range(60):  # density falls with spacing: bisect
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if density(mid) > fluid.rest_density else (lo, mid)
    return 0.5 * (lo + hi)


def lattice_offsets(dim, reach):
    """(m, 3) offsets, in lattice spacings, of a square (2D: x–z) or cubic lattice within
    ``reach`` spacings along each axis."""
    r = np.arange(-reach, reach + 1)
    grid = np.stack(np.meshgrid(*([r] * dim), indexing="ij"), -1).reshape(-1, dim).astype(float)
    out = np.zeros((len(grid), 3))
    out[:, [0, 2] if dim == 2 else [0, 1, 2]] = grid
    return out


def lattice_neighbours(dim, spacing, radius):
    """How many points of the lattice of ``spacing`` (m) lie closer than ``radius`` (m) to one of
    them, itself included."""
    offsets = lattice_offsets(dim, int(radius / spacing) + 1) * spacing
    return int((np.linalg.norm(offsets, axis=1) < radius).sum())


# A box this share of a spacing short of its last row still gets it. The lattice spacing is
# solved for ρ₀ from the kernel sum and lies a little off the rest spacing (m/ρ₀)^(1/dim)
# (2D water: 0.020009 m against 0.02), so a block written in rest spacings, as a user writes
# it, fell a hair short of each last row: Martin & Moyce's 0.2 × 0.4 m column filled 9 × 19
# (a = 0.18 m, H = 0.38 m, H/a 2.11 and 15 % of its water gone) instead of 10 × 20.
FILL_TOLERANCE = 0.05


def lattice_count(extent, spacing):
    """Rows of a lattice of ``spacing`` (m) that fit along ``extent`` (m), at least one; a lattice
    up to ``FILL_TOLERANCE`` spacings longer than the extent counts as fitting."""
    return max(1, int(extent / spacing + FILL_TOLERANCE))


def lattice_points(lo, hi, spacing, dim, anchored=False):
    """Points of a lattice of exactly ``spacing`` (m) filling the box [lo, hi] (3-vectors, m):
    as many as fit (``lattice_count``), so the fluid starts at rest density, never compressed
    (stretching the lattice to fill the box would start it up to 1/count compressed). Centred
    in the box, or ``anchored`` half a spacing from its low faces (where walls in the sums
    expect the first layer; the space left over is then on the high faces only)."""
    axes = []
    for k in range(3):
        if dim == 2 and k == 1:
            axes.append(np.zeros(1))
            continue
        extent = hi[k] - lo[k]
        count = lattice_count(extent, spacing)
        margin = 0.0 if anchored else 0.5 * (extent - count * spacing)
        axes.append(lo[k] + margin + (np.arange(count) + 0.5) * spacing)
    grid = np.meshgrid(*axes, indexing="ij")
    return np.stack([g.ravel() for g in grid], 1)
