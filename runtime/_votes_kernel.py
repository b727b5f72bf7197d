"""The numba kernel of :func:`runtime.votes.strongest_modes` (imported on first use: numba is imported with it).

The same rule as the numpy version it replaced: votes pooled into
``fine``-metre cells per group (weighted centroid, summed weight), those
cells pooled again into ``seed_cell`` cells whose heaviest ``n_seeds`` of
each group seed a Gaussian mean shift over the group's fine cells, every
seed of a group shifted until none moves ``converged`` metres in a step
(at most ``iterations`` steps), and the strongest converged seed taken.
The cells are the same, numbered in the same order (group, then the cell's
x, y, z index) and their sums taken in the votes' order, as ``np.unique``
and ``np.bincount`` had them; the shift runs in float64 where numpy ran a
batched float32 product, so modes agree to well under a millimetre.

One pass per group over its cells instead of some thirty whole-array numpy
steps, whose overhead was most of the aggregation's cost (a view has a few
thousand votes).
"""

from __future__ import annotations

import numba as nb
import numpy as np

AXIS_BITS = 16
"""Bits of a cell index per axis (+-1.6 km at 5 cm cells; the view frame is metres around the person)."""


def cell_keys(pos, group, cell):
    """One int64 key per (group, cell), groups first (numpy: its sort of the keys is several times numba's)."""
    half = 1 << (AXIS_BITS - 1)
    # truncation is the floor once shifted to positive (what stays negative is clipped to 0 either way)
    cells = np.clip((pos * (1.0 / cell) + half).astype(np.int64), 0, 2 * half - 1)
    return ((group.astype(np.int64) << (3 * AXIS_BITS)) | (cells[:, 0] << (2 * AXIS_BITS))
            | (cells[:, 1] << AXIS_BITS) | cells[:, 2])


@nb.njit(cache=True, nogil=True)
def pool_sorted(pos, weight, keys, order):
    """Cells of equal ``keys`` (``order`` sorts them): centroids (c, 3), mass (c,) and group (c,), in key order."""
    m = len(weight)
    slot = np.empty(m, np.int64)
    n = 0
    for j in range(m):
        i = order[j]
        if j == 0 or keys[i] != keys[order[j - 1]]:
            n += 1
        slot[i] = n - 1
    cells = np.zeros((n, 3))
    mass = np.zeros(n)
    cell_group = np.empty(n, np.int64)
    for i in range(m):  # in the votes' order, as bincount sums
        s = slot[i]
        mass[s] += weight[i]
        for a in range(3):
            cells[s, a] += weight[i] * pos[i, a]
        cell_group[s] = keys[i] >> (3 * AXIS_BITS)
    for s in range(n):
        d = max(mass[s], 1e-300)
        for a in range(3):
            cells[s, a] /= d
    return cells, mass, cell_group


KERNEL_CUTOFF_SIGMAS = 5.0
"""Cells farther than this many kernel widths from a seed are left out of its sums (their weight is below
exp(-12.5) = 4e-6 of a cell's at the seed; the exponential is most of the shift's cost)."""


@nb.njit(cache=True, nogil=True)
def _strength(seed, cells, mass, lo, hi, inv2):
    """Kernel-weighted mass of cells lo..hi around ``seed`` and the weighted centroid it shifts to (``inv2`` is
    -1 / (2 sigma^2))."""
    total, sx, sy, sz = 0.0, 0.0, 0.0, 0.0
    # the exponent at the cutoff: -(cutoff sigma)^2 / (2 sigma^2)
    floor = -0.5 * KERNEL_CUTOFF_SIGMAS * KERNEL_CUTOFF_SIGMAS
    for c in range(lo, hi):
        dx, dy, dz = cells[c, 0] - seed[0], cells[c, 1] - seed[1], cells[c, 2] - seed[2]
        e = (dx * dx + dy * dy + dz * dz) * inv2
        if e < floor:
            continue
        k = np.exp(e) * mass[c]
        total += k
        sx += k * cells[c, 0]
        sy += k * cells[c, 1]
        sz += k * cells[c, 2]
    return total, sx, sy, sz


@nb.njit(cache=True, nogil=True)
def shift_modes(total, cells, mass, cell_group, seed_cells, seed_mass, seed_group, bandwidth, n_seeds, iterations,  # noqa: C901
                converged):
    """modes (g, 3) float64 (NaN without votes) and share (g,) of :func:`runtime.votes.strongest_modes` from the
    pooled cells (:func:`pool_sorted`) of every group and of its seeds; ``total`` (g,) is each group's vote weight."""
    n_groups = len(total)
    modes = np.full((n_groups, 3), np.nan)
    share = np.zeros(n_groups)
    inv2 = -0.5 / bandwidth**2
    start = np.zeros(n_groups + 1, np.int64)
    for c in range(len(cell_group)):
        start[cell_group[c] + 1] += 1
    seed_start = np.zeros(n_groups + 1, np.int64)
    for c in range(len(seed_group)):
        seed_start[seed_group[c] + 1] += 1
    for g in range(n_groups):
        start[g + 1] += start[g]
        seed_start[g + 1] += seed_start[g]
    seeds = np.empty((n_seeds, 3))
    moved = np.empty((n_seeds, 3))
    for g in range(n_groups):
        lo, hi = start[g], start[g + 1]
        if hi == lo:
            continue
        # the group's heaviest seed cells, heaviest first (ties in cell order)
        s0, s1 = seed_start[g], seed_start[g + 1]
        order = s0 + np.argsort(-seed_mass[s0:s1], kind="mergesort")
        k = min(n_seeds, s1 - s0)
        for s in range(k):
            for a in range(3):
                seeds[s, a] = seed_cells[order[s], a]
        for _ in range(iterations):
            step = 0.0
            for s in range(k):
                t, sx, sy, sz = _strength(seeds[s], cells, mass, lo, hi, inv2)
                d = max(t, 1e-12)
                moved[s, 0], moved[s, 1], moved[s, 2] = sx / d, sy / d, sz / d
                for a in range(3):
                    step = max(step, abs(moved[s, a] - seeds[s, a]))
            for s in range(k):
                for a in range(3):
                    seeds[s, a] = moved[s, a]
            if step < converged:
                break
        best, best_strength = 0, -1.0
        for s in range(k):
            t = _strength(seeds[s], cells, mass, lo, hi, inv2)[0]
            if t > best_strength:
                best, best_strength = s, t
        for a in range(3):
            modes[g, a] = seeds[best, a]
        share[g] = best_strength / total[g]
    return modes, share
