"""Cell-linked-list neighbour search with periodic wrap per axis.

Cells are at least half a search radius wide, so the neighbours of a particle lie in the 5 x 5
cells around it (``CELLS_PER_RADIUS``). Particles are sorted by cell (``cell_order``) so that the pair loops read
memory in order; the neighbour list is stored as fixed-width rows ``nbr[i, :count[i]]``.
Periodic axes use the minimum-image convention, which needs the box to be wider than two
search radii along that axis (checked in ``Box``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, prange


@dataclass(frozen=True)
class Box:
    """Axis-aligned domain ``[lo, hi]`` with a periodic flag per axis. Non-periodic axes only
    bound the cell grid's origin; particles may leave them (walls are the boundary's job)."""

    lo: tuple
    hi: tuple
    periodic: tuple = (False, False)

    def __post_init__(self):
        import math
        import numbers

        try:
            sizes = (len(self.lo), len(self.hi), len(self.periodic))
        except TypeError:
            raise ValueError("box: lo, hi and periodic must be sequences of 2 entries (2D solver)") from None
        if sizes != (2, 2, 2):
            raise ValueError("box: lo, hi and periodic must have 2 entries (2D solver)")
        for name in ("lo", "hi"):
            for v in getattr(self, name):
                if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real) or not math.isfinite(v):
                    raise ValueError(f"box: {name} must be finite numbers, got {getattr(self, name)!r}")
        for v in self.periodic:
            if not isinstance(v, (bool, np.bool_)):
                raise ValueError(f"box: periodic must be two booleans (True/False), got {self.periodic!r}")
        for a in range(2):
            if not self.hi[a] > self.lo[a]:
                raise ValueError(f"box: hi[{a}] must exceed lo[{a}], got {self.lo[a]}..{self.hi[a]}")

    @property
    def length(self):
        return np.array([self.hi[0] - self.lo[0], self.hi[1] - self.lo[1]], dtype=np.float64)

    def periodic_lengths(self):
        """Length per axis, or 0.0 for a non-periodic axis (the pair loops' min-image input)."""
        L = self.length
        return np.array([L[a] if self.periodic[a] else 0.0 for a in range(2)], dtype=np.float64)

    def check_radius(self, radius):
        for a in range(2):
            if self.periodic[a] and self.length[a] <= 2.0 * radius:
                raise ValueError(
                    f"resolution/hdx: the kernel support ({radius:.4g}) must be below half the "
                    f"periodic length ({self.length[a]:.4g}) along axis {a}"
                )


@njit(cache=True, inline="always")
def minimum_image(d, length):
    """Wrap a displacement into ``[-L/2, L/2]``; ``length == 0`` means non-periodic."""
    if length > 0.0:
        if d > 0.5 * length:
            d -= length
        elif d < -0.5 * length:
            d += length
    return d


# cells per search radius: cells of width >= radius / CELLS_PER_RADIUS, a stencil of
# 2 CELLS_PER_RADIUS + 1 cells per axis. Two: the candidate area is (2.5 r)^2 instead of (3 r)^2
# (30 % fewer distance tests than radius-wide cells), and a stencil column of 5 cells is one
# contiguous range of the cell-sorted particles.
CELLS_PER_RADIUS = 2


@njit(cache=True)
def _grid_layout(pos, radius, lo, lengths):
    """Per axis: number of cells, origin, cell width, stencil half-width and whether the
    axis needs the minimum image (a periodic axis too short for the stencil: every cell of it
    is visited once and the displacement is wrapped). Periodic axes: cells spanning the box;
    open axes: cells spanning the particles' bounding box."""
    n = pos.shape[0]
    ncell = np.empty(2, np.int64)
    origin = np.empty(2)
    width = np.empty(2)
    half = np.empty(2, np.int64)
    wrap = np.zeros(2, np.bool_)
    for a in range(2):
        if lengths[a] > 0.0:
            origin[a] = lo[a]
            m = CELLS_PER_RADIUS
            while m > 1 and int(m * lengths[a] / radius) < 2 * m + 1:
                m -= 1
            nc = int(m * lengths[a] / radius)
            if nc < 2 * m + 1:  # the stencil would visit a cell twice
                wrap[a] = True
                nc = max(1, nc)
            ncell[a] = nc
            half[a] = m
            width[a] = lengths[a] / nc
        else:
            mn = pos[0, a]
            mx = pos[0, a]
            for i in range(n):
                mn = min(mn, pos[i, a])
                mx = max(mx, pos[i, a])
            origin[a] = mn
            width[a] = radius / CELLS_PER_RADIUS
            half[a] = CELLS_PER_RADIUS
            ncell[a] = max(1, int((mx - mn) / width[a]) + 1)
    return ncell, origin, width, half, wrap


@njit(cache=True)
def _cell_grid(pos, radius, lo, lengths):
    """Cell index ``k0 * ncell[1] + k1`` of every particle, and the grid (``_grid_layout``)."""
    n = pos.shape[0]
    ncell, origin, width, half, wrap = _grid_layout(pos, radius, lo, lengths)
    cell = np.empty(n, np.int64)
    for i in range(n):
        k0 = int(np.floor((pos[i, 0] - origin[0]) / width[0]))
        k1 = int(np.floor((pos[i, 1] - origin[1]) / width[1]))
        if lengths[0] > 0.0:
            k0 = k0 % ncell[0]
        else:
            k0 = min(max(k0, 0), ncell[0] - 1)
        if lengths[1] > 0.0:
            k1 = k1 % ncell[1]
        else:
            k1 = min(max(k1, 0), ncell[1] - 1)
        cell[i] = k0 * ncell[1] + k1
    return cell, ncell, half, wrap


@njit(cache=True)
def _counting_sort(cell, ncells):
    """Cell start offsets and the stable permutation sorting particles by cell, O(n + cells)."""
    n = cell.shape[0]
    starts = np.zeros(ncells + 1, np.int64)
    for i in range(n):
        starts[cell[i] + 1] += 1
    for c in range(ncells):
        starts[c + 1] += starts[c]
    fill = starts[:-1].copy()
    order = np.empty(n, np.int64)
    for i in range(n):
        c = cell[i]
        order[fill[c]] = i
        fill[c] += 1
    return starts, order


@njit(cache=True)
def cell_order(pos, radius, lo, lengths):
    """Permutation that sorts particles by cell (counting sort, stable)."""
    cell, ncell, _, _ = _cell_grid(pos, radius, lo, lengths)
    return _counting_sort(cell, ncell[0] * ncell[1])[1]


@njit(cache=True, inline="always")
def _periodic_coordinate(x, lo, length):
    """``x`` wrapped into ``[lo, lo + length)``; unchanged on an open axis (``length == 0``)."""
    if length > 0.0:
        return x - length * math.floor((x - lo) / length)
    return x


@njit(cache=True, parallel=True)
def build_neighbour_list(pos, radius, lo, lengths, max_neighbours):
    """Fixed-width neighbour rows of every particle within ``radius`` (self excluded).

    The particles' coordinates are copied in cell order (wrapped into the box on periodic
    axes), so a stencil column of cells is one contiguous range; a column that crosses a
    periodic edge is split in two ranges and the far one shifted by the box length, so the
    distance test needs no minimum-image branch (except on an axis too short for the stencil).
    Returns ``(nbr, count, overflow)``; ``overflow`` is one more than the largest count seen
    when a row filled up (the caller retries with wider rows), else 0.
    """
    n = pos.shape[0]
    cell, ncell, half, wrap = _cell_grid(pos, radius, lo, lengths)
    nx_cells = ncell[0]
    ny_cells = ncell[1]
    starts, order = _counting_sort(cell, nx_cells * ny_cells)
    slot = np.empty(n, np.int64)  # slot[i]: position of particle i in cell order
    for s in range(n):
        slot[order[s]] = s
    xs = np.empty(n)
    ys = np.empty(n)
    for s in range(n):
        xs[s] = _periodic_coordinate(pos[order[s], 0], lo[0], lengths[0])
        ys[s] = _periodic_coordinate(pos[order[s], 1], lo[1], lengths[1])
    nbr = np.empty((n, max_neighbours), np.int32)
    count = np.zeros(n, np.int32)
    r2max = radius * radius
    Lx = lengths[0]
    Ly = lengths[1]
    raw = np.zeros(n, np.int64)
    last = max_neighbours - 1
    for i in prange(n):
        ci = cell[i]
        si = slot[i]
        cx = ci // ny_cells
        cy = ci - cx * ny_cells
        xi = _periodic_coordinate(pos[i, 0], lo[0], Lx)
        yi = _periodic_coordinate(pos[i, 1], lo[1], Ly)
        # stencil columns along x
        if wrap[0]:
            ox_lo, ox_hi = -cx, nx_cells - 1 - cx
        else:
            ox_lo, ox_hi = -half[0], half[0]
        # up to two y ranges [y0, y1] with their shifts
        if wrap[1]:
            ya0, ya1, sa = 0, ny_cells - 1, 0.0
            yb0, yb1, sb = 0, -1, 0.0
        else:
            ya0 = cy - half[1]
            ya1 = cy + half[1]
            sa = 0.0
            yb0, yb1, sb = 0, -1, 0.0
            if Ly > 0.0:
                if ya0 < 0:
                    yb0, yb1, sb = ya0 + ny_cells, ny_cells - 1, -Ly
                    ya0 = 0
                elif ya1 >= ny_cells:
                    yb0, yb1, sb = 0, ya1 - ny_cells, Ly
                    ya1 = ny_cells - 1
            else:
                ya0 = max(ya0, 0)
                ya1 = min(ya1, ny_cells - 1)
        k = 0
        for ox in range(ox_lo, ox_hi + 1):
            kx = cx + ox
            sx = 0.0
            if Lx > 0.0:
                if kx < 0:
                    kx += nx_cells
                    sx = -Lx
                elif kx >= nx_cells:
                    kx -= nx_cells
                    sx = Lx
                if wrap[0]:
                    sx = 0.0
            elif kx < 0 or kx >= nx_cells:
                continue
            for part in range(2):
                if part == 0:
                    y0, y1, sy = ya0, ya1, sa
                else:
                    y0, y1, sy = yb0, yb1, sb
                if y1 < y0:
                    continue
                base = kx * ny_cells
                for s in range(starts[base + y0], starts[base + y1 + 1]):
                    dx = xi - (xs[s] + sx)
                    dy = yi - (ys[s] + sy)
                    if wrap[0]:
                        dx = minimum_image(dx, Lx)
                    if wrap[1]:
                        dy = minimum_image(dy, Ly)
                    # branch-free compaction: the candidate is written at the next free slot
                    # and kept only if it passes (a third do: a branch would mispredict often)
                    nbr[i, min(k, last)] = order[s]
                    k += np.int64(dx * dx + dy * dy < r2max) * np.int64(s != si)
        count[i] = min(k, max_neighbours)
        raw[i] = k
    # a full row counts as overflow: its last slot took the later (rejected) candidates' writes
    overflow = raw.max() + 1 if raw.max() >= max_neighbours else 0
    return nbr, count, overflow


@njit(cache=True)
def max_displacement(pos, ref, lengths):
    """``max_i |r_i - ref_i|`` (minimum image on periodic axes): how far any particle has moved
    since the neighbour list was built at ``ref``. A list built with search radius
    ``r + skin`` holds every pair closer than ``r`` while this stays below ``skin / 2``."""
    m2 = 0.0
    for i in range(pos.shape[0]):
        dx = minimum_image(pos[i, 0] - ref[i, 0], lengths[0])
        dy = minimum_image(pos[i, 1] - ref[i, 1], lengths[1])
        d2 = dx * dx + dy * dy
        if d2 > m2:
            m2 = d2
    return math.sqrt(m2)


def neighbour_list(pos, radius, box: Box, max_neighbours: int = 0):
    """Neighbour rows within ``radius``, widening the rows until every particle fits."""
    lengths = box.periodic_lengths()
    lo = np.array(box.lo, dtype=np.float64)
    if max_neighbours <= 0:
        max_neighbours = 32
    while True:
        nbr, count, overflow = build_neighbour_list(pos, float(radius), lo, lengths, max_neighbours)
        if overflow == 0:
            return nbr, count
        max_neighbours = int(overflow * 1.25) + 8


def brute_force_neighbours(pos, radius, box: Box):
    """Reference O(n^2) search (tests): list of sorted neighbour arrays per particle."""
    lengths = box.periodic_lengths()
    d = pos[:, None, :] - pos[None, :, :]
    for a in range(2):
        if lengths[a] > 0:
            d[..., a] -= lengths[a] * np.round(d[..., a] / lengths[a])
    r2 = (d**2).sum(-1)
    np.fill_diagonal(r2, np.inf)
    return [np.flatnonzero(row < radius * radius) for row in r2]
